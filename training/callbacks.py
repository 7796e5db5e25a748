"""Safety metrics for TensorBoard during PPO training.

:class:`SafetyMetricsCallback` reads ``self.locals["infos"]`` (the per-env ``info`` dicts of the
vectorised step) and, at the end of every rollout, writes through the SB3 logger (TensorBoard,
stdout, CSV: whatever the logger is configured with):

==============================  =================================================================
``safety/cost_rate``            mean ``info["cost"]`` over the rollout's steps (collision steps)
``safety/episode_cost``         mean cost of the episodes that ended in the rollout
``safety/collisions``           mean ``info["collisions"]`` at episode end (collision steps)
``safety/collision_episodes``   share of the ended episodes with at least one collision
``safety/min_distance``         smallest true robot-obstacle distance seen in the rollout (m)
``safety/intervention_rate``    share of steps where the shield changed the command (0 unshielded)
``safety/fallbacks``            steps whose ``shield_status`` was not ``solved`` (0 unshielded)
``safety/status_<s>``           steps per non-solved status (``fallback``, ``relaxed``, ``braking``)
``safety/h_min``                smallest ``info["h_min"]`` in the rollout (only with a shield)
``safety/h_min_mean``           mean per-step ``h_min`` (only with a shield)
``safety/filter_us_p50|p99``    the shield's own wall-clock statistics, from ``shield_summary()``
==============================  =================================================================

Episode-level keys are written only for rollouts in which at least one episode ended.
"""

from __future__ import annotations

import math
import time

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from training.tally import SafetyTally

__all__ = ["PhaseTimer", "SafetyMetricsCallback"]


class PhaseTimer(BaseCallback):
    """Wall-clock seconds PPO spends collecting rollouts (``collect_seconds``, from each
    rollout's start to its end); the rest of ``learn`` is the update, logging and callbacks.
    Over several ``learn`` calls the time adds up."""

    def __init__(self) -> None:
        super().__init__(0)
        self.collect_seconds = 0.0
        self._start: float | None = None

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        if self._start is not None:
            self.collect_seconds += time.perf_counter() - self._start
            self._start = None

    def _on_step(self) -> bool:
        return True


class SafetyMetricsCallback(BaseCallback):
    """Aggregates the safety keys of ``info`` over each rollout and records them as ``safety/*``.

    Args:
        shield_stats: Also query the environments' ``shield_summary()`` (one call per rollout)
            for the filter's wall-clock times; ignored when the envs have no shield.
        verbose: SB3 verbosity.
    """

    def __init__(self, shield_stats: bool = True, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.shield_stats = shield_stats
        self._episode_cost: np.ndarray = np.zeros(0)
        self._reset_rollout()

    def _reset_rollout(self) -> None:
        self._tally = SafetyTally()
        self._ended_cost: list[float] = []
        self._ended_collisions: list[float] = []

    def _on_training_start(self) -> None:
        self._episode_cost = np.zeros(self.training_env.num_envs)

    def _on_rollout_start(self) -> None:
        self._reset_rollout()

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        dones = self.locals["dones"]
        for k, info in enumerate(infos):
            self._tally.add(info)
            self._episode_cost[k] += float(info.get("cost", 0.0))
            if dones[k]:
                self._ended_cost.append(float(self._episode_cost[k]))
                self._ended_collisions.append(float(info.get("collisions", self._episode_cost[k])))
                self._episode_cost[k] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        record = self.logger.record
        t = self._tally
        if t.steps:
            record("safety/cost_rate", t.cost / t.steps)
        if math.isfinite(t.min_distance):
            record("safety/min_distance", t.min_distance)
        if self._ended_cost:
            record("safety/episode_cost", float(np.mean(self._ended_cost)))
            record("safety/collisions", float(np.mean(self._ended_collisions)))
            record(
                "safety/collision_episodes",
                float(np.mean([c > 0.0 for c in self._ended_collisions])),
            )
        shielded = t.shielded_steps > 0
        record("safety/intervention_rate", t.interventions / t.shielded_steps if shielded else 0.0)
        fallbacks = sum(n for s, n in t.status.items() if s not in ("solved", "backup"))
        record("safety/fallbacks", fallbacks)
        if shielded:
            for status, n in t.status.items():
                if status != "solved":
                    record(f"safety/status_{status}", n)
        if t.h_count:
            record("safety/h_min", t.h_min)
            record("safety/h_min_mean", t.h_sum / t.h_count)
        if shielded and self.shield_stats:
            self._record_filter_times()

    def _record_filter_times(self) -> None:
        try:
            summaries = self.training_env.env_method("shield_summary")
        except AttributeError:
            return
        for key in ("filter_us_p50", "filter_us_p99"):
            values = [float(s[key]) for s in summaries if s and key in s]
            if values:
                self.logger.record(f"safety/{key}", float(np.mean(values)))
