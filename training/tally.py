"""The one fold over the steps' ``info``: cost, collisions, distance and the shield's statuses.

:class:`SafetyTally` is what the episode record (:mod:`training.rollout`), the training
callback (:mod:`training.callbacks`) and the episode-total wrapper
(:class:`training.common.EpisodeSafetyInfo`) count with.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from safe_env._rdcbf import BACKUP_USES

__all__ = [
    "INFEASIBLE_STATUSES",
    "SHIELD_STATUSES",
    "UNVERIFIED_BACKUPS",
    "SafetyTally",
    "is_infeasible",
]

#: Values of ``info["shield_status"]``; everything but ``solved`` is a fallback of some kind.
SHIELD_STATUSES: tuple[str, ...] = ("solved", "fallback", "relaxed", "braking", "backup")
#: Statuses that mean "the CBF-QP was infeasible" when the shield does not say it directly.
INFEASIBLE_STATUSES = ("relaxed", "braking")
#: Values of ``info["shield_backup"]`` for a step whose command no escape was verified for (the
#: gatekeeper found none from now nor from where the QP's answer leads): the shield's
#: guarantee does not cover those steps. Taken from the filter's own list by their names.
UNVERIFIED_BACKUPS: tuple[str, ...] = tuple(u for u in BACKUP_USES if u.endswith("_unverified"))


def is_infeasible(info: Mapping[str, Any]) -> bool:
    """The step's CBF-QP was infeasible: the shield's own flag when it reports one, else a
    relaxed or braking answer."""
    if "shield_qp_infeasible" in info:
        return bool(info["shield_qp_infeasible"])
    return info.get("shield_status") in INFEASIBLE_STATUSES


@dataclass
class SafetyTally:
    """The safety fold over a sequence of steps' ``info`` (see :meth:`add`)."""

    steps: int = 0
    cost: float = 0.0
    collision_steps: int = 0
    min_distance: float = math.inf
    shielded_steps: int = 0
    interventions: int = 0
    infeasible_steps: int = 0
    unverified_steps: int = 0
    dogleg_steps: int = 0
    n_active_sum: int = 0
    h_min: float = math.inf
    h_sum: float = 0.0
    h_count: int = 0
    status: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SHIELD_STATUSES, 0))

    def add(self, info: Mapping[str, Any]) -> None:
        """One step: ``cost``, ``min_distance`` and, when shielded, ``shield_status``,
        ``shield_intervened``, ``shield_qp_infeasible`` (else status relaxed or braking),
        ``shield_backup`` (:data:`UNVERIFIED_BACKUPS`, ``dogleg``), ``n_active`` and
        ``h_min``."""
        cost = float(info.get("cost", 0.0))
        self.steps += 1
        self.cost += cost
        self.collision_steps += int(cost > 0.0)
        if "min_distance" in info:
            self.min_distance = min(self.min_distance, float(info["min_distance"]))
        if "shield_status" in info:
            self.add_shield(info)

    def add_shield(self, info: Mapping[str, Any]) -> None:
        """The shield's part of :meth:`add` alone (a step filtered by a controller's shield)."""
        self.shielded_steps += 1
        self.interventions += int(bool(info.get("shield_intervened", False)))
        status = str(info["shield_status"])
        self.status[status] = self.status.get(status, 0) + 1
        self.infeasible_steps += int(is_infeasible(info))
        self.unverified_steps += int(info.get("shield_backup") in UNVERIFIED_BACKUPS)
        self.dogleg_steps += int(info.get("shield_backup") == "dogleg")
        self.n_active_sum += int(info.get("n_active", 0))
        h = info.get("h_min")
        if h is not None and math.isfinite(float(h)):
            self.h_min = min(self.h_min, float(h))
            self.h_sum += float(h)
            self.h_count += 1
