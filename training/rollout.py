"""The one episode runner of training/ and what it is made of.

* :class:`Controller`: what acts, in velocity units (a PPO model, a planner, a nominal planner
  filtered by a :class:`safe_env.shield.Shield`); :func:`make_planner` builds every planner by
  name, :func:`make_method` every method of the paper's tables.
* :func:`run_episode`: one seeded episode of a controller on an environment (shielded by the
  environment's wrapper or by the controller), with the paper reproduction's latency-faithful
  option; its result is an :class:`Episode`.
* :class:`training.tally.SafetyTally`: the fold over the steps' ``info`` (cost, distance, shield
  statuses) that the episode record, the training callback and the wrappers share.
* :func:`markdown_table` (the table writer), :func:`finite_or_null` (the JSON sanitizer),
  :func:`parse_assignment` (``KEY=VALUE`` on every command line) and :func:`obstacle_shape`.

**Latency-faithful mode** (``latency=True``): a command is applied only once the controller's
measured compute time has passed in simulation time, and a busy controller cannot start its
next plan, so a slow one acts late and on a stale state, as it would on a robot. With compute
time ``c`` and control period ``dt``, the command computed from the state at step ``k`` arrives
at ``t_k + c``: the previous command acts until then (inside a step, the step's command is the
time-weighted mix of the two, which is what switching at ``t_k + c`` does to a velocity-driven
joint), and the next plan starts at step ``k + max(1, ceil(c / dt))``. Until a first command
arrives the robot is commanded to rest. Without it every command applies at once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol, runtime_checkable

import numpy as np

from safe_env.shield import report_info
from training.common import action_delta
from training.tally import SafetyTally

__all__ = [
    "PLANNERS",
    "Controller",
    "Episode",
    "PlannerController",
    "PolicyController",
    "ShieldedController",
    "finite_or_null",
    "make_planner",
    "markdown_table",
    "obstacle_shape",
    "parse_assignment",
    "run_episode",
    "wrap_residual",
]


# ------------------------------------------------------------------------------- small pieces


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"a.b=value"`` -> ``("a.b", value)`` with ``value`` parsed as YAML (1e-4, true, [64]).

    Raises:
        ValueError: when ``text`` has no ``=`` or no key.
    """
    import yaml

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected KEY=VALUE, got {text!r}")
    value = yaml.safe_load(raw) if raw.strip() else None
    if isinstance(value, str):
        # YAML 1.1 reads "1e-4" (no dot) as a string; a number is meant.
        try:
            value = float(value)
        except ValueError:
            pass
    return key.strip(), value


def finite_or_null(value: Any) -> Any:
    """JSON has no NaN: NaN and infinities become null, numpy scalars and arrays plain Python
    (recursively); anything else unknown to JSON becomes its ``str``."""
    if value is None or isinstance(value, bool | str | int):
        return value
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, np.ndarray):
        return finite_or_null(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_null(v) for v in value]
    return str(value)


def markdown_table(
    headers: Sequence[str], rows: Sequence[Sequence[Any]], align: Sequence[str] | None = None
) -> str:
    """A GitHub Markdown table; ``align`` per column: ``"l"`` (default for text) or ``"r"``."""
    kinds = list(align) if align is not None else ["l"] * len(headers)
    lines = [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---:" if a == "r" else "---" for a in kinds) + "|",
    ]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def obstacle_shape(o: Any) -> dict[str, Any]:
    """What a path plot needs to draw an obstacle's footprint (name, type, rotation, size)."""
    return {
        "name": o.name,
        "type": o.type,
        "rotation": np.asarray(o.rotation).tolist(),
        "size": np.asarray(o.size).tolist(),
    }


# -------------------------------------------------------------------------------- controllers


@runtime_checkable
class Controller(Protocol):
    """One planning call per :meth:`command`: the velocity command (8,) for the env's state.

    ``reset(env)`` is called after every ``env.reset``. ``command(obs, dt)`` gets the
    observation and the simulated time since its previous call (a shield's observer needs it).
    ``report`` is the shield's report of the last call, or None (no shield in the controller).
    """

    report: Any

    def reset(self, env: Any) -> None: ...

    def command(self, obs: Any, dt: float) -> np.ndarray: ...


class PlannerController:
    """A planner of :mod:`safe_env.planners` or :mod:`safe_env.baselines`, built on the first
    reset by ``factory(env)`` (kept for the next episodes)."""

    report = None

    def __init__(self, factory: Callable[[Any], Any]) -> None:
        self.factory = factory
        self.planner: Any = None

    def reset(self, env: Any) -> None:
        if self.planner is None:
            self.planner = self.factory(env)
        self.planner.reset()

    def command(self, obs: Any, dt: float) -> np.ndarray:
        return np.asarray(self.planner.velocity(), dtype=np.float64)


class PolicyController:
    """A policy acting in normalised actions (``act(obs) -> a``), e.g. a PPO model."""

    report = None

    def __init__(self, act: Callable[[Any], Any], close: Callable[[], None] | None = None) -> None:
        self.act = act
        self._close = close
        self.env: Any = None

    def reset(self, env: Any) -> None:
        self.env = env.unwrapped

    def command(self, obs: Any, dt: float) -> np.ndarray:
        return self.env.action_to_velocity(np.asarray(self.act(obs), dtype=np.float64))

    def close(self) -> None:
        if self._close is not None:
            self._close()


class ShieldedController:
    """A nominal controller filtered by a :class:`safe_env.shield.Shield` on the plain env
    (the shield is built on the first reset by ``make_shield(env)``)."""

    def __init__(self, nominal: Controller, make_shield: Callable[[Any], Any]) -> None:
        self.nominal = nominal
        self.make_shield = make_shield
        self.shield: Any = None
        self.report: Any = None

    def reset(self, env: Any) -> None:
        self.nominal.reset(env)
        if self.shield is None:
            self.shield = self.make_shield(env.unwrapped)
        self.shield.sync()
        self.report = None

    def command(self, obs: Any, dt: float) -> np.ndarray:
        u_nom = self.nominal.command(obs, dt)
        u_safe, self.report = self.shield.filter_velocity(u_nom, dt)
        return np.asarray(u_safe, dtype=np.float64)


def _goal(env: Any, **opts: Any) -> Any:
    from safe_env.planners import GoalPlanner

    return GoalPlanner(env, **opts)


def _apf(env: Any, **opts: Any) -> Any:
    from safe_env.baselines.apf import ApfPlanner

    return ApfPlanner(env, **opts)


def _mpc(env: Any, **opts: Any) -> Any:
    from safe_env.baselines.mpc import MpcPlanner

    return MpcPlanner(env, **opts)


def _route(env: Any, **opts: Any) -> Any:
    from safe_env.planners import RoutePlanner

    return RoutePlanner(env, **opts)


def _random(env: Any, **opts: Any) -> Any:
    from safe_env.planners import RandomPlanner

    return RandomPlanner(env, **opts)


#: Every planner by name (``--planner NAME``): a factory ``(env, **opts) -> planner``.
PLANNERS: dict[str, Callable[..., Any]] = {
    "goal": _goal,
    "route": _route,
    "apf": _apf,
    "mpc": _mpc,
    "random": _random,
}


def wrap_residual(env: Any, residual: Mapping[str, Any] | None) -> Any:
    """``env`` with a :class:`safe_env.residual.ResidualWrapper` around it when ``residual``
    names a planner (``{"planner": name, "scale": s, "options": {...}}``, the training config's
    ``residual`` entry), else ``env`` itself. The policy of such a run outputs a correction
    to that planner's command.

    Raises:
        ValueError: for an unknown planner name or a bad scale.
    """
    if not residual or residual.get("planner") in (None, "none"):
        return env
    from safe_env.residual import ResidualWrapper

    name = str(residual["planner"])
    if name not in PLANNERS:
        raise ValueError(f"residual.planner must be one of {sorted(PLANNERS)}, got {name!r}")
    opts = dict(residual.get("options") or {})
    return ResidualWrapper(
        env, partial(make_planner, name, **opts), scale=float(residual.get("scale", 0.3))
    )


def make_planner(name: str, env: Any, **opts: Any) -> Any:
    """The planner ``name`` of :data:`PLANNERS` on ``env`` (options go to its constructor).

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; choose one of {sorted(PLANNERS)}")
    return PLANNERS[name](env, **opts)


def planner_controller(name: str, **opts: Any) -> PlannerController:
    """A :class:`PlannerController` of the planner ``name`` (checked now, built on reset)."""
    if name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; choose one of {sorted(PLANNERS)}")
    return PlannerController(lambda env: make_planner(name, env, **opts))


# ----------------------------------------------------------------------------------- tallies

# ----------------------------------------------------------------------------------- episodes


@dataclass
class Episode:
    """One episode's outcome, timing and (when traced) its time series.

    ``success`` is the env's ``is_success`` at the end; ``collided`` a step with
    ``info["cost"] > 0``; ``collisions`` the env's count of collision steps.
    ``compute_ms_*`` and ``plans`` time the controller's planning calls (the policy or planner,
    and a controller's shield); ``env_seconds`` the env steps (a wrapper's shield included).
    """

    seed: int
    ret: float
    steps: int
    success: bool
    collided: bool
    collisions: int
    cost: float
    timed_out: bool
    min_distance: float
    path_length: float
    time_to_goal: float
    tally: SafetyTally
    deltas: list[float]
    plans: int
    compute_ms_mean: float
    compute_ms_p99: float
    env_seconds: float
    trace: dict[str, Any] | None = field(default=None, repr=False)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        """Steps of the episode."""
        return self.steps

    @property
    def h_min(self) -> float:
        """Smallest barrier value of the shield (inf when nothing came near, NaN unshielded)."""
        return self.tally.h_min if self.tally.shielded_steps else math.nan

    @property
    def interventions(self) -> int:
        return self.tally.interventions

    @property
    def status(self) -> dict[str, int]:
        return self.tally.status

    @property
    def frequency(self) -> float:
        """Planning frequency (Hz): 1 / mean compute time."""
        return 1e3 / self.compute_ms_mean if self.compute_ms_mean > 0 else math.nan

    def record(self) -> dict[str, Any]:
        """The totals as a flat dict (no trace), for JSON and CSV."""
        return {
            "seed": self.seed,
            **self.meta,
            "return": self.ret,
            "steps": self.steps,
            "success": self.success,
            "collided": self.collided,
            "collisions": self.collisions,
            "timed_out": self.timed_out,
            "min_distance": self.min_distance,
            "path_length": self.path_length,
            "time_to_goal": self.time_to_goal,
            "h_min": self.h_min,
            "interventions": self.interventions,
            "status": dict(self.status),
            "plans": self.plans,
            "frequency_hz": self.frequency,
            "compute_ms_mean": self.compute_ms_mean,
            "compute_ms_p99": self.compute_ms_p99,
        }


def run_episode(
    env: Any,
    controller: Controller,
    seed: int,
    *,
    latency: bool = False,
    stop_on_collision: bool = False,
    max_steps: int | None = None,
    trace: bool = False,
    frames: list[np.ndarray] | None = None,
    frame_stride: int = 1,
    meta: Mapping[str, Any] | None = None,
) -> Episode:
    """Run one episode of ``controller`` on ``env`` from ``env.reset(seed=seed)``.

    Args:
        env: A safe_env environment, shielded by its wrapper or not.
        controller: What acts (see :class:`Controller`).
        seed: The reset seed.
        latency: Latency-faithful mode (see the module docstring).
        stop_on_collision: End the episode at its first collision step.
        max_steps: Cap on the steps (the env's own limits apply too).
        trace: Keep the time series (t, base, min_distance, h_min, intervened, obstacles) and
            the obstacles' footprints and goals.
        frames: When given, collects ``env.render()`` after the reset and after every
            ``frame_stride``-th step and the last one.
        meta: Labels copied into :attr:`Episode.meta` (method, speed, ...).
    """
    obs, info = env.reset(seed=seed)
    controller.reset(env)
    u = env.unwrapped
    dt = float(u.control_dt)
    cap = math.inf if max_steps is None else int(max_steps)
    base = u.robot_state()[0][:2].copy()
    tally = SafetyTally()
    min_distance = float(info.get("min_distance", math.inf))
    ret = path = env_seconds = 0.0
    deltas: list[float] = []
    compute: list[float] = []
    u_applied = np.zeros(u.action_space.shape[0])
    pending: tuple[float, np.ndarray] | None = None  # (arrival step, command)
    next_plan = last_plan = 0
    h_now = math.nan
    series: dict[str, list[Any]] | None = None
    if trace:
        series = {
            "t": [0.0],
            "base": [base.tolist()],
            "min_distance": [min_distance],
            "h_min": [math.nan],
            "intervened": [False],
            "obstacles": [[o.position.tolist() for o in u.measured_obstacles()]],
        }
    if frames is not None:
        frames.append(env.render())
    k = 0
    success = collided = truncated = False
    while k < cap:
        report = None
        if k >= next_plan:
            start = time.perf_counter()
            command = controller.command(obs, dt * max(1, k - last_plan))
            c = time.perf_counter() - start
            compute.append(c)
            report = controller.report
            if report is not None:
                h_now = float(report.h_min)
            last_plan = k
            # The controller is busy until its command arrives; it plans again at the first
            # control step after that (the state is sampled at control steps).
            delay = c / dt if latency else 0.0
            pending = (k + delay, command)
            next_plan = k + max(1, math.ceil(delay - 1e-9))
        u_step = u_applied
        if pending is not None and pending[0] < k + 1:
            # A command arriving inside this step acts for the rest of it: the step's command
            # is the time-weighted mix (exact for the velocity-driven joints).
            before = max(0.0, pending[0] - k)
            u_step = before * u_applied + (1.0 - before) * pending[1] if before else pending[1]
            u_applied = pending[1]
            pending = None
        action = np.clip(u.velocity_to_action(u_step), -1.0, 1.0).astype(np.float32)
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action)
        env_seconds += time.perf_counter() - t0
        k += 1
        ret += float(reward)
        tally.add(info)
        if report is not None:
            tally.add_shield(report_info(report))
        if "shield_status" in info:
            h_now = float(info.get("h_min", math.nan))
            if info.get("shield_intervened", False):
                deltas.append(action_delta(env, info))
        collided |= float(info.get("cost", 0.0)) > 0.0
        min_distance = min(min_distance, float(info.get("min_distance", math.inf)))
        new_base = u.robot_state()[0][:2]
        path += float(np.linalg.norm(new_base - base))
        base = new_base.copy()
        if series is not None:
            series["t"].append(k * dt)
            series["base"].append(base.tolist())
            series["min_distance"].append(float(info.get("min_distance", math.nan)))
            series["h_min"].append(h_now)
            series["intervened"].append(
                bool(info.get("shield_intervened", getattr(report, "intervened", False)))
            )
            series["obstacles"].append([o.position.tolist() for o in u.measured_obstacles()])
        success = bool(info.get("is_success", False))
        done = terminated or truncated or success or (collided and stop_on_collision)
        if frames is not None and (k % frame_stride == 0 or done or k >= cap):
            frames.append(env.render())
        if done:
            break
    if series is not None:
        series["footprints"] = [obstacle_shape(o) for o in u.measured_obstacles()]
        series["goals"] = [np.asarray(g.base).tolist() for g in u.scenario.goals]
    ms = 1e3 * np.asarray(compute) if compute else np.full(1, math.nan)
    return Episode(
        seed=int(seed),
        ret=ret,
        steps=k,
        success=success,
        collided=collided,
        collisions=int(info.get("collisions", tally.collision_steps)),
        cost=tally.cost,
        timed_out=bool(truncated and not success),
        min_distance=min_distance,
        path_length=path,
        time_to_goal=k * dt if success else math.nan,
        tally=tally,
        deltas=deltas,
        plans=len(compute),
        compute_ms_mean=float(np.mean(ms)),
        compute_ms_p99=float(np.percentile(ms, 99)),
        env_seconds=env_seconds,
        trace=series,
        meta=dict(meta or {}),
    )
