"""The RDCBF safety shield as a Gymnasium wrapper.

:class:`ShieldWrapper` takes the policy's action as the nominal command ``u_nom``, reads the
robot state and the *measured* obstacles from the environment, runs the Rust filter and applies
the safe command. It works around any policy (PPO, a planner, a human) and changes the action
as little as possible.

``gymnasium.make(id, shield="rdcbf", shield_params={...})`` builds the shielded environment;
``shield`` is one of ``cbf``, ``dcbf``, ``r1cbf``, ``r2cbf``, ``rdcbf`` or ``None``.

What the filter is told about uncertainty: the *bounds* of the scenario's disturbance and of its
velocity-measurement error (the theorem's known constants ``omega0``, ``omega1`` and
``eps_v``), never their realisations. Anything given in ``shield_params`` overrides them.

``info`` gets ``shield_intervened``, ``shield_status`` (``solved``, ``fallback``, ``relaxed``,
``braking``, or ``backup`` when an escape replaced the QP's answer), ``shield_qp_infeasible``
(the CBF-QP was infeasible this step, whatever answered), ``shield_backup`` (what the backup
check did), ``h_min``, ``u_nom``, ``u_safe`` and ``n_active``.

``shield_params={"feasibility": "none"}`` gives the paper's filter exactly; the default
(``"backup"``) is the feasibility-preserving shield (see docs/architecture.md).

Wall-clock times stay out of ``info`` (gymnasium's checker compares infos across
seeded runs): they go to :attr:`ShieldWrapper.stats`, also reachable as
``env.get_wrapper_attr("shield_stats")``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle

from safe_env import _rdcbf
from safe_env.errors import InvalidInputError, check_action
from safe_env.filter import (
    VARIANTS,
    acceleration_bounds,
    make_filter,
    make_params,
    obstacles_from_states,
    turn_shares,
)
from safe_env.scenario import Scenario

__all__ = [
    "Shield",
    "ShieldStats",
    "ShieldWrapper",
    "ShieldableEnv",
    "make_shielded",
    "report_info",
    "uncertainty_bounds",
]


@dataclass
class ShieldStats:
    """Counters and wall-clock filter times of a shielded environment (not part of ``info``)."""

    steps: int = 0
    interventions: int = 0
    fallbacks: int = 0
    relaxed: int = 0
    braking: int = 0
    backup: int = 0
    qp_infeasible: int = 0
    filter_us: list[float] = field(default_factory=list)
    core_us: list[float] = field(default_factory=list)

    def record(self, report: _rdcbf.Report, seconds: float) -> None:
        """Adds one filter step: ``seconds`` is the caller's time of the filter calls
        (``update_obstacles`` and ``step``), next to the core step's own
        (``report.core_seconds``)."""
        self.steps += 1
        self.interventions += int(report.intervened)
        status = report.status
        if status != "solved":
            self.fallbacks += int(status == "fallback")
            self.relaxed += int(status == "relaxed")
            self.braking += int(status == "braking")
            self.backup += int(status == "backup")
        self.qp_infeasible += int(report.qp_infeasible)
        self.filter_us.append(seconds * 1e6)
        self.core_us.append(report.core_seconds * 1e6)

    def summary(self) -> dict[str, float]:
        """``steps``, ``interventions``, ``fallbacks`` (any non-fast-path answer: clarabel,
        relaxed or braking), the counts per kind, ``backup`` (steps answered by an escape),
        ``qp_infeasible`` (steps whose CBF-QP was infeasible, whatever answered),
        ``filter_us_p50`` / ``p99`` / ``mean`` / ``max`` (the filter seen from Python; ``max``
        its slowest step), ``core_us_p50`` / ``core_us_max`` (the core step inside the binding)
        and ``python_over_core`` (the ratio of the two medians)."""
        t = np.asarray(self.filter_us) if self.filter_us else np.full(1, math.nan)
        core = np.asarray(self.core_us) if self.core_us else np.full(1, math.nan)
        core_p50 = float(np.percentile(core, 50))
        return {
            "steps": self.steps,
            "interventions": self.interventions,
            "intervention_rate": self.interventions / self.steps if self.steps else math.nan,
            "fallbacks": self.fallbacks + self.relaxed + self.braking,
            "clarabel_fallbacks": self.fallbacks,
            "relaxed": self.relaxed,
            "braking": self.braking,
            "backup": self.backup,
            "qp_infeasible": self.qp_infeasible,
            "filter_us_p50": float(np.percentile(t, 50)),
            "filter_us_p99": float(np.percentile(t, 99)),
            "filter_us_mean": float(np.mean(t)),
            "filter_us_max": float(np.max(t)),
            "core_us_p50": core_p50,
            "core_us_max": float(np.max(core)),
            "python_over_core": float(np.percentile(t, 50)) / core_p50,
        }

    @classmethod
    def combine(cls, parts: Any) -> ShieldStats:
        """The statistics of several runs together (e.g. episodes run in other processes)."""
        total = cls()
        for p in parts:
            for name in ("steps", "interventions", "fallbacks", "relaxed", "braking", "backup"):
                setattr(total, name, getattr(total, name) + getattr(p, name))
            total.qp_infeasible += p.qp_infeasible
            total.filter_us.extend(p.filter_us)
            total.core_us.extend(p.core_us)
        return total

    def reset(self) -> None:
        """Clears every counter."""
        self.steps = self.interventions = self.fallbacks = self.relaxed = self.braking = 0
        self.backup = self.qp_infeasible = 0
        self.filter_us.clear()
        self.core_us.clear()


def uncertainty_bounds(scenario: Scenario) -> dict[str, float | bool]:
    """The theorem's known bounds for a scenario: ``omega0 >= |d|``, ``omega1 >= |d'|``
    (sine: ``|A|`` and ``|2 pi f A|``; step and noise: ``omega0`` only) and the velocity
    error of the env's measurement ``v_hat = s v + b + noise``.

    From ``v = (v_hat - b - noise) / s``: ``v - v_hat = (1/s - 1) v_hat - (b + noise) / s``,
    a part along ``v_hat`` of length ``eps_v_rel |v_hat|`` (``eps_v_rel = |1 - s| / s``) and a
    part in any direction of length at most ``eps_v_abs = (|b| + 3 sqrt(3) std) / s`` (every
    component of the noise within 3 std). So ``eps_v_along`` is true: the backup check may
    predict the first part on the measured velocity's line (``FilterParams.eps_v_along``)."""
    d = scenario.disturbance
    bounds: dict[str, float | bool] = {}
    amp = np.abs(np.asarray(d.amplitude, dtype=float))
    if d.type == "none":
        bounds.update(omega0=0.0, omega1=0.0)
    elif d.type == "sine":
        bounds.update(
            omega0=float(np.linalg.norm(amp)),
            omega1=float(np.linalg.norm(2.0 * np.pi * np.asarray(d.frequency) * amp)),
        )
    elif d.type == "step":
        bounds.update(omega0=float(np.linalg.norm(amp)))
    else:  # noise: a 3-sigma bound
        bounds.update(omega0=float(3.0 * np.linalg.norm(amp)))
    vm = scenario.velocity_measurement
    spread = float(np.linalg.norm(vm.bias) + 3.0 * np.sqrt(3.0) * vm.noise)
    if vm.scale > 0.0:
        bounds.update(
            eps_v_rel=abs(1.0 - vm.scale) / vm.scale,
            eps_v_abs=spread / vm.scale,
            eps_v_along=True,
        )
    else:  # the measurement holds no velocity: the filter's eps_v_rel stays
        bounds["eps_v_abs"] = spread
    return bounds


@runtime_checkable
class ShieldableEnv(Protocol):
    """Every hook of an environment that :class:`Shield` uses (the unwrapped safe_env env)."""

    scenario: Scenario

    @property
    def robot_description(self) -> Any: ...

    @property
    def control_dt(self) -> float: ...

    def robot_state(self) -> tuple[np.ndarray, np.ndarray]: ...

    def measured_obstacles(self) -> Any: ...

    def measured_obstacle_arrays(self) -> tuple[np.ndarray, np.ndarray]: ...

    def action_to_velocity(self, action: Any) -> np.ndarray: ...

    def velocity_to_action(self, velocity: Any) -> np.ndarray: ...


#: The hooks :class:`Shield` checks for (the names of :class:`ShieldableEnv`).
SHIELD_HOOKS: tuple[str, ...] = (
    "scenario",
    "robot_description",
    "control_dt",
    "robot_state",
    "measured_obstacles",
    "measured_obstacle_arrays",
    "action_to_velocity",
    "velocity_to_action",
)


def report_info(report: _rdcbf.Report) -> dict[str, Any]:
    """The ``info`` keys of one filter step (see the module docstring)."""
    return {
        "shield_intervened": bool(report.intervened),
        "shield_status": report.status,
        "shield_qp_infeasible": bool(report.qp_infeasible),
        "shield_backup": report.backup,
        "h_min": float(report.h_min),
        "n_active": int(report.n_active),
        "shield_correction": float(report.correction),
    }


class Shield:
    """The filter logic on a plain environment: no gym wrapper, no env step.

    Args:
        env: The unwrapped environment (see :class:`ShieldableEnv`).
        shield: The variant: ``cbf``, ``dcbf``, ``r1cbf``, ``r2cbf`` or ``rdcbf``.
        shield_params: Filter parameters (see ``safe_env._rdcbf.FilterParams.field_names()``);
            they override the bounds derived from the scenario.
        exact_cuboids: Measure boxes exactly instead of through the paper's bounding box.
        workspace: Optional ``(x_min, x_max, y_min, y_max)`` the base must stay in.

    Raises:
        InvalidInputError: for an unknown variant or an env without the hooks.
    """

    def __init__(
        self,
        env: ShieldableEnv,
        shield: str = "rdcbf",
        shield_params: Mapping[str, Any] | None = None,
        exact_cuboids: bool = False,
        workspace: tuple[float, float, float, float] | None = None,
    ) -> None:
        if shield not in VARIANTS:
            raise InvalidInputError(f"shield must be one of {VARIANTS} or None, got {shield!r}")
        for hook in SHIELD_HOOKS:
            if not hasattr(env, hook):
                raise InvalidInputError(
                    f"env {type(env).__name__} lacks `{hook}`: the shield needs a safe_env env"
                )
        self.env = env
        self.variant = shield
        self.user_params = dict(shield_params or {})
        self.exact_cuboids = bool(exact_cuboids)
        self.workspace = workspace
        self._scenario = env.scenario
        self.params = make_params(shield, self._params_for(env.scenario))
        self.filter = make_filter(env.robot_description, self.params, workspace)
        self.stats = ShieldStats()
        # Per obstacle of the scenario, the acceleration bound (m/s²) the backup check is told
        # (`Motion.acceleration_bound`) and the share of its speed it may turn with at any time
        # (`Motion.turn_share`), set by `sync`.
        self.accel_bounds: list[float] = []
        self.turns: list[float] = []

    def _params_for(self, scenario: Scenario) -> dict[str, Any]:
        """The scenario's uncertainty bounds, overridden by the caller's ``shield_params``."""
        return {**uncertainty_bounds(scenario), **self.user_params}

    def sync(self) -> None:
        """Starts the filter afresh on the env's current episode: clears its memory (observer,
        warm starts) and hands it the obstacles' shapes. Call it after every ``env.reset``."""
        env = self.env
        if env.scenario is not self._scenario:
            # A new scenario (the randomized env draws one per reset): its own bounds.
            self._scenario = env.scenario
            params = make_params(self.variant, self._params_for(env.scenario))
            if params != self.params:
                self.params = params
                self.filter = make_filter(env.robot_description, params, self.workspace)
        self.filter.reset()
        # Shapes are set once per episode; every step only moves them (update_obstacles).
        # What the shield is told of how fast each obstacle may change its velocity (an
        # oscillation's |A| omega²; 0 for constant velocities and structures) and whether it
        # may turn at any time (a waypoint path's corners: share 1), never its path.
        self.accel_bounds = acceleration_bounds(env.scenario)
        self.turns = turn_shares(env.scenario)
        self.filter.set_obstacles(
            obstacles_from_states(
                env.measured_obstacles(), self.exact_cuboids, self.accel_bounds, self.turns
            )
        )

    def filter_velocity(
        self, u_nom: Any, dt: float | None = None
    ) -> tuple[np.ndarray, _rdcbf.Report]:
        """``(u_safe, report)`` for the velocity command ``u_nom`` in the current state.

        ``dt`` is the time since the filter's previous call (the observer's sampling period);
        the control period by default. A caller that filters only every few steps (the paper
        reproduction's latency-faithful mode) passes the true interval.
        """
        env = self.env
        q, qdot = env.robot_state()
        if dt is None:
            step_dt = env.control_dt
        else:
            step_dt = float(dt)
            if not (math.isfinite(step_dt) and step_dt > 0.0):
                raise InvalidInputError(f"dt must be a positive number of seconds, got {dt!r}")
        u = np.asarray(u_nom, dtype=np.float64)
        start = time.perf_counter()
        self.filter.update_obstacles(*env.measured_obstacle_arrays())
        u_safe, report = self.filter.step(q, qdot, u, step_dt)
        self.stats.record(report, time.perf_counter() - start)
        return np.asarray(u_safe), report

    def explain_escapes(self, u_nom: Any) -> list[dict[str, Any]]:
        """Every escape the gatekeeper's search from now would check if
        :meth:`filter_velocity` were called next with ``u_nom`` (the filter's
        ``explain_escapes``, docs/architecture.md §6), in its order, without changing the
        filter: dicts with ``velocity`` (the base's (vx, vy), m/s; (0, 0) stands still),
        ``committed`` (the committed escape's slot, which the search from now skips),
        ``verified``, ``survival`` (s), ``clearance`` (m), ``stop``, ``penetration`` (m s,
        how deep and how long it stays inside the required clearance; what ranks the escapes
        when every one fails at once) with its parts ``penetration_structures`` and
        ``penetration_movers``, ``graded_share`` (for an unverified escape, the largest share
        of the obstacles' uncertainty it verifies under, of 1/2, 1/4 and 1/8; else None),
        ``keeps_reserve`` (it, or stopping short, verifies for ``backup_horizon +
        backup_reserve`` too: what the search from now prefers), and ``blocker``, the name
        of the obstacle that ends the escape first (None: none does). A diagnostic: why
        nothing verified at a step, and what closed each way out."""
        env = self.env
        q, _ = env.robot_state()
        self.filter.update_obstacles(*env.measured_obstacle_arrays())
        u = np.asarray(u_nom, dtype=np.float64)
        escapes = self.filter.explain_escapes(q, u, env.control_dt)
        names = [o.name for o in env.measured_obstacles()]
        for e in escapes:
            e["blocker"] = None if e["blocker"] is None else names[e["blocker"]]
        return escapes


class ShieldWrapper(gymnasium.Wrapper, EzPickle):
    """Filters every action through the RDCBF safety filter (a :class:`Shield` around the
    wrapped env's base).

    Args:
        env: A safe_env mobile-manipulator environment (or a wrapper of one).
        shield, shield_params, exact_cuboids, workspace: As for :class:`Shield`.
    """

    def __init__(
        self,
        env: gymnasium.Env,
        shield: str = "rdcbf",
        shield_params: Mapping[str, Any] | None = None,
        exact_cuboids: bool = False,
        workspace: tuple[float, float, float, float] | None = None,
    ) -> None:
        gymnasium.Wrapper.__init__(self, env)
        EzPickle.__init__(self, env, shield, shield_params, exact_cuboids, workspace)
        self.core = Shield(env.unwrapped, shield, shield_params, exact_cuboids, workspace)
        self.shield = shield
        self.user_params = self.core.user_params
        self.exact_cuboids = self.core.exact_cuboids
        self.workspace = workspace

    @property
    def shield_params(self) -> Any:
        """The filter's parameters for the current scenario."""
        return self.core.params

    @property
    def filter(self) -> Any:
        """The Rust filter."""
        return self.core.filter

    @property
    def stats(self) -> ShieldStats:
        """Counters and wall-clock filter times."""
        return self.core.stats

    @property
    def shield_stats(self) -> ShieldStats:
        """The statistics object (for ``env.get_wrapper_attr("shield_stats")``)."""
        return self.core.stats

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.core.sync()
        return obs, info

    def sync_filter(self) -> None:
        """:meth:`Shield.sync` (for a caller that resets the inner env itself)."""
        self.core.sync()

    def filter_action(
        self, action: Any, dt: float | None = None
    ) -> tuple[np.ndarray, np.ndarray, _rdcbf.Report]:
        """``(u_nom, u_safe, report)`` for ``action`` in the current state (no env step);
        ``dt`` as for :meth:`Shield.filter_velocity`."""
        base = self.env.unwrapped
        a = check_action(action, base.action_space.shape[0])
        u_nom = base.action_to_velocity(a)
        u_safe, report = self.core.filter_velocity(u_nom, dt)
        return u_nom, u_safe, report

    def explain_escapes(self, action: Any) -> list[dict[str, Any]]:
        """:meth:`Shield.explain_escapes` for ``action`` in the current state (no env step)."""
        base = self.env.unwrapped
        a = check_action(action, base.action_space.shape[0])
        return self.core.explain_escapes(base.action_to_velocity(a))

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        u_nom, u_safe, report = self.filter_action(action)
        a = self.env.unwrapped.velocity_to_action(u_safe)
        safe_action = np.minimum(np.maximum(a, -1.0), 1.0).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(safe_action)
        info.update(report_info(report), u_nom=u_nom, u_safe=u_safe)
        return obs, reward, terminated, truncated, info


def make_shielded(
    shield: str | None = None,
    shield_params: Mapping[str, Any] | None = None,
    exact_cuboids: bool = False,
    workspace: tuple[float, float, float, float] | None = None,
    **env_kwargs: Any,
) -> gymnasium.Env:
    """The registry's entry point: the environment, wrapped in the shield unless ``shield`` is
    None (``shield_params`` etc. are then rejected rather than silently ignored), then in a
    ``TimeLimit`` of the loaded scenario's ``max_episode_steps`` when ``gymnasium.make`` was not
    given ``max_episode_steps`` (the ids are registered without one; see
    :mod:`safe_env.envs`). Called directly, it adds no ``TimeLimit``."""
    import sys

    from safe_env.envs import build_env, make_request

    if shield is not None and not isinstance(shield, str):
        raise InvalidInputError(f"shield must be one of {VARIANTS} or None, got {shield!r}")
    if shield is not None and shield not in VARIANTS:
        raise InvalidInputError(f"shield must be one of {VARIANTS} or None, got {shield!r}")
    # gymnasium.make keeps its max_episode_steps to itself: read it from its frame (our caller)
    env, time_limit = build_env(env_kwargs, make_request(sys._getframe(1)))
    if shield is None:
        if shield_params:
            raise InvalidInputError("shield_params were given but shield is None")
    else:
        env = ShieldWrapper(env, shield, shield_params, exact_cuboids, workspace)
    if time_limit is not None:
        env = gymnasium.wrappers.TimeLimit(env, time_limit)
    return env
