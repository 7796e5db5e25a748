"""Rebuild the paper's Tables I and II: APF, CasADi MPC and the CBF family, side by side.

* **Table I** (scenario A, ``safe_env/MobileManipulatorApproach-v0``): for APF, MPC (N = 2, 3,
  4), CBF and RDCBF, the largest obstacle speed each handles with no collision on a fixed seed
  set (a scan over ``obstacle_speed`` refined by bisection), and at 0.4 m/s the planning
  frequency, the time to the goal and the base path length.
* **Table II** (scenario B, ``safe_env/MobileManipulatorClutter-v0``: sine disturbance, obstacle
  velocities measured at 60 %): the planning frequency and the success rate (every goal reached,
  no collision) of APF, MPC (N = 2), DCBF, R1CBF, R2CBF and RDCBF over ``--runs`` runs.

Every method drives the same environment from the same seeds. The CBF family filters the
nominal planner (``--nominal``: GoalPlanner, the paper's straight line, by default, or the
RoutePlanner) through the Rust shield; APF adds its repulsion to the same nominal and MPC tracks
it. Collisions are MuJoCo's (``info["cost"]``), never a planner's own model.

**Latency-faithful mode** (``--latency on``, the default for the tables): a command is applied
only once the planner's measured compute time has passed in simulation time, and a busy
planner cannot start its next plan, so a slow planner acts late and on a stale state, as it
would on a robot. With compute time ``c`` and control period ``dt``, the command computed from
the state at step ``k`` arrives at ``t_k + c``: the previous command acts until then (inside a
step, the step's command is the time-weighted mix of the two, which is what switching at
``t_k + c`` does to a velocity-driven joint), and the next plan starts at step
``k + max(1, ceil(c / dt))``. Until a first command arrives the robot is commanded to rest.
``--latency off`` applies every command at once (the paper's simulation); ``--latency both``
reports both.

Planning frequency is ``1 / mean compute time`` of a whole planning call (nominal planner,
reading the obstacles, the filter or the optimiser), measured on this machine in this run.

Run ``python -m training.reproduce_paper --help``; the README's table was made with
``python -m training.reproduce_paper --table both --latency both``.
Output (``--out``): ``tables.md`` (ours beside the paper's), ``table_i.csv``,
``table_ii.csv``, ``results.json`` and the redrawn figures ``base_paths_a.png``,
``h_min_a.png``, ``h_min_b.png``, ``base_paths_b.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import time
from collections.abc import Callable, Generator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import safe_env  # noqa: F401  (registers the environments)
from safe_env.filter import PAPER_FILTER
from safe_env.shield import Shield
from training import executor, plots, rollout
from training.common import APPROACH_ID, CLUTTER_ID, SHIELD_VARIANTS
from training.plots import Curve
from training.rollout import (
    Controller,
    Episode,
    PlannerController,
    ShieldedController,
    finite_or_null,
    make_planner,
    markdown_table,
    parse_assignment,
    planner_controller,
)

__all__ = [
    "METHODS",
    "PAPER_TABLE_I",
    "PAPER_TABLE_II",
    "main",
    "make_controller",
    "max_safe_speed",
    "plan_jobs",
    "run_episode",
    "run_job",
    "speed_limit",
    "table_i_rows",
    "table_ii_rows",
]

ENV_A = APPROACH_ID
ENV_B = CLUTTER_ID

#: Method name -> label in the tables (the paper's spelling).
METHODS: dict[str, str] = {
    "apf": "APF",
    "mpc2": "MPC(N=2)",
    "mpc3": "MPC(N=3)",
    "mpc4": "MPC(N=4)",
    **{v: v.upper() for v in SHIELD_VARIANTS},
}
TABLE_I_METHODS = ("apf", "mpc2", "mpc3", "mpc4", "cbf", "rdcbf")
TABLE_II_METHODS = ("apf", "mpc2", "dcbf", "r1cbf", "r2cbf", "rdcbf")
SHIELDED = SHIELD_VARIANTS
LATENCY_MODES = ("on", "off", "both")

#: The paper's Table I: max safe obstacle speed (m/s), frequency (Hz), time (s), length (m);
#: None where the paper says "failed".
PAPER_TABLE_I: dict[str, tuple[float, float, float | None, float | None]] = {
    "apf": (0.560, 335.57, 7.5794, 3.895),
    "mpc2": (0.500, 45.581, 2.3574, 2.016),
    "mpc3": (0.200, 16.611, None, None),
    "mpc4": (0.046, 5.9789, None, None),
    "cbf": (0.540, 261.92, 2.2486, 2.009),
    "rdcbf": (0.720, 189.76, 2.2376, 2.008),
}
#: The paper's Table II: frequency (Hz) and success rate (None = "failed").
PAPER_TABLE_II: dict[str, tuple[float, float | None]] = {
    "apf": (66.85, None),
    "mpc2": (1.883, None),
    "dcbf": (69.39, 0.26),
    "r1cbf": (56.40, 0.68),
    "r2cbf": (40.52, 0.76),
    "rdcbf": (35.12, 0.96),
}


# --------------------------------------------------------------------------------- controllers


class _PaperShielded(ShieldedController):
    """The nominal planner filtered by a shield variant, its command clipped to the
    velocity box first (as the shield wrapper's normalised actions are)."""

    def command(self, obs: Any, dt: float) -> np.ndarray:
        env = self.shield.env
        u_nom = self.nominal.command(obs, dt)
        u_nom = env.action_to_velocity(np.clip(env.velocity_to_action(u_nom), -1.0, 1.0))
        u_safe, self.report = self.shield.filter_velocity(u_nom, dt)
        return np.asarray(u_safe, dtype=np.float64)


#: The nominal planners ``--nominal`` selects: what the CBF family filters, APF adds its
#: repulsion to and MPC tracks (names of :data:`training.rollout.PLANNERS`).
NOMINALS: tuple[str, ...] = ("goal", "route")


def make_controller(
    method: str,
    env: gymnasium.Env | None = None,
    shield_params: Mapping[str, Any] | None = None,
    nominal: str = "goal",
) -> Controller:
    """The controller of a method name in :data:`METHODS`. The CBF family is the ``nominal``
    planner (a name of :data:`NOMINALS`; GoalPlanner, the paper's straight line, by default)
    filtered by :class:`safe_env.shield.Shield` with the scenario's uncertainty bounds and the
    paper's filter parameters (:data:`safe_env.filter.PAPER_FILTER`), with ``shield_params`` on
    top (``--shield-param feasibility=backup`` runs the table with safe_env's default shield
    instead); APF adds its repulsion to the same nominal and MPC tracks it."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    if nominal not in NOMINALS:
        raise ValueError(f"nominal must be one of {list(NOMINALS)}, got {nominal!r}")
    if method in SHIELDED:
        params = {**PAPER_FILTER, **(shield_params or {})}
        return _PaperShielded(
            planner_controller(nominal), lambda base: Shield(base, method, params)
        )
    opts = {} if method == "apf" else {"horizon": int(method[3:])}
    baseline = "apf" if method == "apf" else "mpc"
    return PlannerController(
        lambda e: make_planner(baseline, e, nominal=make_planner(nominal, e), **opts)
    )


# ------------------------------------------------------------------------------------ episodes


def run_episode(
    method: str,
    env_id: str,
    seed: int,
    *,
    latency: bool,
    obstacle_speed: float | None = None,
    stop_on_collision: bool = True,
    max_steps: int | None = None,
    trace: bool = False,
    shield_params: Mapping[str, Any] | None = None,
    nominal: str = "goal",
) -> Episode:
    """Run ``method`` for one episode of ``env_id`` from ``seed``
    (:func:`training.rollout.run_episode`); ``meta`` holds the method, speed and latency.

    Args:
        method: A key of :data:`METHODS`.
        env_id: A registered safe_env id.
        seed: The reset seed.
        latency: Latency-faithful mode (see the module docstring).
        obstacle_speed: Overrides the scenario's obstacle speed (scenario A's sweep).
        stop_on_collision: End the episode at the first collision (its outcome is known).
        max_steps: Cap on the steps (default: the registration's ``max_episode_steps``).
        trace: Keep the base path, h_min, true distance and obstacle positions per step.
        shield_params: Filter parameters of the CBF family (defaults: the paper's filter).
        nominal: The nominal planner of every method (a name of :data:`NOMINALS`).
    """
    kwargs: dict[str, Any] = {}
    if obstacle_speed is not None:
        kwargs["obstacle_speed"] = float(obstacle_speed)
    env = gymnasium.make(env_id, **kwargs)
    try:
        controller = make_controller(method, env, shield_params, nominal)
        return rollout.run_episode(
            env,
            controller,
            seed,
            latency=latency,
            stop_on_collision=stop_on_collision,
            max_steps=max_steps,
            trace=trace,
            meta={"method": method, "obstacle_speed": obstacle_speed, "latency": latency},
        )
    finally:
        env.close()


def reached(e: Episode) -> bool:
    """Every goal reached without a collision (the tables' success)."""
    return e.success and not e.collided


# -------------------------------------------------------------------------------------- tables


def speed_probes(
    high: float, tolerance: float, step: float = 0.2
) -> Generator[float, bool, tuple[float, bool, list[tuple[float, bool]]]]:
    """The search of :func:`max_safe_speed` as a generator: it yields each speed to probe,
    is sent whether that speed was safe, and returns ``(speed, saturated, probes)``.

    Raises:
        ValueError: (at the first ``next``) when ``high``, ``tolerance`` or ``step`` is not a
            positive number.
    """
    for name, value in (("high", high), ("tolerance", tolerance), ("step", step)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be > 0, got {value!r}")
    probes: list[tuple[float, bool]] = []

    def probe(v: float) -> Generator[float, bool, bool]:
        ok = bool((yield v))
        probes.append((v, ok))
        return ok

    lo = 0.0
    grid = [min(high, step * i) for i in range(1, math.ceil(high / step - 1e-9) + 1)]
    for v in grid:
        if not (yield from probe(v)):
            hi = v
            break
        lo = v
    else:
        return high, True, probes
    if lo == 0.0 and not (yield from probe(0.0)):
        return 0.0, False, probes
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if (yield from probe(mid)):
            lo = mid
        else:
            hi = mid
    return lo, False, probes


def max_safe_speed(
    safe: Callable[[float], bool], high: float, tolerance: float, step: float = 0.2
) -> tuple[float, bool, list[tuple[float, bool]]]:
    """The largest speed in [0, high] up to which ``safe`` accepts every probed speed.

    A scan upward in steps of ``step`` finds the first unsafe speed; a bisection between it and
    the last safe one then narrows the limit to ``tolerance``. (A bisection alone would assume
    that safety is monotone in the speed; the scan checks it on the grid.)

    Returns ``(speed, saturated, probes)``: ``saturated`` when every speed up to ``high`` was
    safe (the limit is at least ``high``), ``speed = 0`` when 0 is unsafe; ``probes`` lists
    every ``(speed, safe)`` evaluated, in order.

    Raises:
        ValueError: when ``high``, ``tolerance`` or ``step`` is not a positive number.
    """
    search = speed_probes(high, tolerance, step)
    try:
        v = next(search)
        while True:
            v = search.send(bool(safe(v)))
    except StopIteration as stop:
        return stop.value


def _frequency(runs: Sequence[Episode]) -> float:
    """Planning frequency (Hz) over several episodes: 1 / the mean time of all their plans."""
    plans = sum(r.plans for r in runs)
    total_ms = sum(r.compute_ms_mean * r.plans for r in runs)
    return 1e3 * plans / total_ms if total_ms > 0 else math.nan


def speed_limit(
    method: str,
    seeds: Sequence[int],
    latency: bool,
    *,
    high: float,
    tolerance: float,
    grid: float,
    max_steps: int | None = None,
    shield_params: Mapping[str, Any] | None = None,
    nominal: str = "goal",
) -> tuple[float, bool, list[tuple[float, bool]]]:
    """:func:`max_safe_speed` of ``method`` on scenario A: a speed is safe when no seed
    collides (the same filter parameters as the metrics at 0.4 m/s). This process runs
    :func:`speed_search`'s rounds, each in seed order up to its first collision; an episode's
    error propagates."""
    search = speed_search(
        method,
        seeds,
        latency,
        high=high,
        tolerance=tolerance,
        grid=grid,
        max_steps=max_steps,
        shield_params=shield_params,
        nominal=nominal,
    )
    try:
        round_ = next(search)
        while True:
            results: list[Any] = [None] * len(round_.jobs)
            decided, value = round_.verdict(results)  # decided already without seeds
            for k, job in enumerate(round_.jobs):
                if decided:
                    break
                results[k] = run_job(*job.args)
                decided, value = round_.verdict(results)
            round_ = search.send(value)
    except StopIteration as stop:
        return stop.value[0]


def _no_collision(results: list[Any]) -> tuple[bool, Any]:
    """A speed-search round's verdict: unsafe as soon as one episode collided, safe when all
    finished without; the value is ``(safe, seconds of the finished episodes)``."""
    done = [r for r in results if r is not None]
    seconds = sum(t for _, t in done)
    if any(e.collided for e, _ in done):
        return True, (False, seconds)
    if len(done) == len(results):
        return True, (True, seconds)
    return False, None


def speed_search(
    method: str,
    seeds: Sequence[int],
    latency: bool,
    *,
    high: float,
    tolerance: float,
    grid: float,
    max_steps: int | None = None,
    shield_params: Mapping[str, Any] | None = None,
    nominal: str = "goal",
) -> Generator[executor.Round, Any, tuple[tuple[float, bool, list[tuple[float, bool]]], float]]:
    """:func:`speed_limit` as an :class:`training.executor.Search`: one round per probed speed,
    one episode job per seed, decided at the first collision (the workers run a round's seeds
    side by side). Returns ``(speed_limit's result, seconds of the episodes it ran)``."""
    probes = speed_probes(high, tolerance, grid)
    seconds = 0.0
    try:
        v = next(probes)
        while True:
            jobs = []
            for s in seeds:
                kw = {
                    "method": method,
                    "env_id": ENV_A,
                    "seed": s,
                    "latency": latency,
                    "obstacle_speed": v,
                    "max_steps": max_steps,
                    "shield_params": shield_params,
                    "nominal": nominal,
                }
                replay = _replay("episode", kw)
                jobs.append(executor.Job(("episode", kw), seed=s, replay=replay, label=f"{v} m/s"))
            safe, t = yield executor.Round(jobs, _no_collision)
            seconds += t
            v = probes.send(safe)
    except StopIteration as stop:
        return stop.value, seconds


def run_job(kind: str, kwargs: Mapping[str, Any]) -> tuple[Any, float]:
    """One job of the reproduction (``"episode"``: :func:`run_episode`, ``"speed"``:
    :func:`speed_limit`) and its wall time; a job of :func:`training.executor.run_jobs`."""
    start = time.perf_counter()
    fn = run_episode if kind == "episode" else speed_limit
    return fn(**kwargs), time.perf_counter() - start


def _replay(kind: str, kwargs: Mapping[str, Any]) -> str:
    """The Python call that reruns one job (the tables' jobs are not separate commands)."""
    call = f"run_job({kind!r}, dict({', '.join(f'{k}={v!r}' for k, v in kwargs.items())}))"
    code = f"from training.reproduce_paper import run_job; print({call})"
    return shlex.join(["python", "-c", code])


@dataclass(frozen=True)
class _Planned:
    """A job and where its result goes: (table, method, latency, what)."""

    table: str
    method: str
    latency: bool
    what: str  # "metrics" (an episode of the table) or "speed" (Table I's speed search)
    job: executor.Job | executor.Search


def plan_jobs(args: argparse.Namespace, modes: Sequence[bool]) -> list[_Planned]:
    """Every job of the tables ``args`` asks for: Table I's speed searches (adaptive
    :class:`training.executor.Search` items, whose episodes the executor runs before the
    others), then the episodes, MPC's first."""
    planned: list[_Planned] = []

    def add(table: str, m: str, lat: bool, what: str, kind: str, at: Any, **kw: Any) -> None:
        label = f"Table {table} {METHODS[m]} latency {'on' if lat else 'off'} {what}"
        job: executor.Job | executor.Search
        if kind == "speed":
            job = executor.Search(partial(speed_search, **kw), label=label)
        else:
            job = executor.Job((kind, kw), seed=at, replay=_replay(kind, kw), label=label)
        planned.append(_Planned(table, m, lat, what, job))

    common = {
        "max_steps": args.max_steps,
        "shield_params": args.shield_params,
        "nominal": args.nominal,
    }
    if args.table in ("1", "both"):
        for lat in modes:
            for m in args.methods_i:
                add("I", m, lat, "speed", "speed", None, method=m, seeds=list(args.seeds),
                    latency=lat, high=args.max_speed, tolerance=args.tolerance, grid=args.grid,
                    **common)  # fmt: skip
    if args.table in ("1", "both"):
        for lat in modes:
            for m in args.methods_i:
                for i, s in enumerate(args.seeds):
                    add("I", m, lat, "metrics", "episode", s, method=m, env_id=ENV_A, seed=s,
                        latency=lat, obstacle_speed=args.speed, stop_on_collision=False,
                        trace=i == 0, **common)  # fmt: skip
    if args.table in ("2", "both"):
        for lat in modes:
            for m in args.methods_ii:
                n = args.runs
                if args.mpc_runs is not None and m.startswith("mpc"):
                    n = min(n, args.mpc_runs)
                for i in range(n):
                    add("II", m, lat, "metrics", "episode", i, method=m, env_id=ENV_B, seed=i,
                        latency=lat, trace=i == 0, **common)  # fmt: skip
    # The slowest episodes first (MPC's, then scenario B's), so that the last jobs to finish
    # on a pool are short ones; the order of the results does not depend on it.
    return sorted(
        planned, key=lambda p: (p.what != "speed", not p.method.startswith("mpc"), p.table != "II")
    )


def _of(
    planned: Sequence[_Planned],
    results: Sequence[Any],
    *key: Any,
) -> list[tuple[Any, float]]:
    """The finished results of the jobs whose (table, method, latency, what) is ``key``."""
    return [
        r
        for p, r in zip(planned, results, strict=True)
        if (p.table, p.method, p.latency, p.what) == key and r is not None
    ]


def table_i_rows(
    planned: Sequence[_Planned], results: Sequence[Any], methods: Sequence[str], latency: bool
) -> tuple[list[dict[str, Any]], list[Episode]]:
    """Table I rows (one per method with results) and the episodes at the metrics' speed."""
    rows: list[dict[str, Any]] = []
    episodes: list[Episode] = []
    for method in methods:
        done = _of(planned, results, "I", method, latency, "metrics")
        speed = _of(planned, results, "I", method, latency, "speed")
        if not done or not speed:
            continue
        runs = [e for e, _ in done]
        episodes.extend(runs)
        (v_max, saturated, probes), speed_s = speed[0]
        ok = [r for r in runs if reached(r)]
        all_ok = len(ok) == len(runs)
        rows.append(
            {
                "method": METHODS[method],
                "latency": "on" if latency else "off",
                "max_safe_speed": v_max,
                "max_safe_speed_saturated": saturated,
                "speed_probes": probes,
                "frequency_hz": _frequency(runs),
                "compute_ms_p99": float(max(r.compute_ms_p99 for r in runs)),
                "success_at_speed": f"{len(ok)}/{len(runs)}",
                "collisions_at_speed": sum(r.collided for r in runs),
                "time_s": float(np.mean([r.time_to_goal for r in ok])) if all_ok else math.nan,
                "length_m": float(np.mean([r.path_length for r in ok])) if all_ok else math.nan,
                "job_s": speed_s + sum(t for _, t in done),
            }
        )
    return rows, episodes


def table_ii_rows(
    planned: Sequence[_Planned], results: Sequence[Any], methods: Sequence[str], latency: bool
) -> tuple[list[dict[str, Any]], list[Episode]]:
    """Table II rows (one per method with results) and every episode."""
    rows: list[dict[str, Any]] = []
    episodes: list[Episode] = []
    for method in methods:
        done = _of(planned, results, "II", method, latency, "metrics")
        if not done:
            continue
        runs = [e for e, _ in done]
        episodes.extend(runs)
        rows.append(
            {
                "method": METHODS[method],
                "latency": "on" if latency else "off",
                "runs": len(runs),
                "frequency_hz": _frequency(runs),
                "compute_ms_p99": float(max(r.compute_ms_p99 for r in runs)),
                "success_rate": float(np.mean([reached(r) for r in runs])),
                "collision_rate": float(np.mean([r.collided for r in runs])),
                "timeout_rate": float(np.mean([not reached(r) and not r.collided for r in runs])),
                "job_s": sum(t for _, t in done),
            }
        )
    return rows, episodes


# ------------------------------------------------------------------------------------ markdown


def _num(value: Any, spec: str, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "failed"
    return f"{format(value, spec)}{unit}"


def _key(label: str) -> str:
    return next(k for k, v in METHODS.items() if v == label)


def markdown_table_i(rows: Sequence[dict[str, Any]]) -> str:
    """Table I, ours beside the paper's (``ours / paper`` in each cell)."""
    cells = []
    for r in rows:
        v, f, t, length = PAPER_TABLE_I[_key(r["method"])]
        speed = ("≥ " if r["max_safe_speed_saturated"] else "") + _num(
            r["max_safe_speed"], ".3f", " m/s"
        )
        cells.append(
            [
                r["method"],
                r["latency"],
                f"{speed} / {v:.3f} m/s",
                f"{_num(r['frequency_hz'], '.1f', ' Hz')} / {f:.2f} Hz",
                f"{_num(r['time_s'], '.2f', ' s')} / {_num(t, '.2f', ' s')}",
                f"{_num(r['length_m'], '.3f', ' m')} / {_num(length, '.3f', ' m')}",
                f"{r['success_at_speed']} reached, {r['collisions_at_speed']} collided",
            ]
        )
    headers = [
        "Method",
        "latency",
        "Max obs. V (ours / paper)",
        "Frequency (ours / paper)",
        "Time (ours / paper)",
        "Length (ours / paper)",
        "at 0.4 m/s",
    ]
    return markdown_table(headers, cells, ["l", "l", "r", "r", "r", "r", "r"])


def markdown_table_ii(rows: Sequence[dict[str, Any]]) -> str:
    """Table II, ours beside the paper's."""
    cells = []
    for r in rows:
        f, s = PAPER_TABLE_II[_key(r["method"])]
        paper_s = "failed" if s is None else f"{100 * s:.0f} %"
        cells.append(
            [
                r["method"],
                r["latency"],
                r["runs"],
                f"{_num(r['frequency_hz'], '.1f', ' Hz')} / {f:.2f} Hz",
                f"{100 * r['success_rate']:.0f} % / {paper_s}",
                f"{100 * r['collision_rate']:.0f} %",
                f"{100 * r['timeout_rate']:.0f} %",
            ]
        )
    headers = [
        "Method",
        "latency",
        "runs",
        "Frequency (ours / paper)",
        "Success (ours / paper)",
        "collided",
        "timed out",
    ]
    return markdown_table(headers, cells, ["l", "l", "r", "r", "r", "r", "r"])


# --------------------------------------------------------------------------------------- plots


def _color(method: str) -> Any:
    """One colour per method in every figure."""
    import matplotlib

    return matplotlib.colormaps["tab10"](list(METHODS).index(method) % 10)


def _curves(episodes: Sequence[Episode]) -> list[Curve]:
    curves = []
    for e in episodes:
        if e.trace is None:
            continue
        method = e.meta["method"]
        label = METHODS[method] + ("" if e.meta["latency"] else " (sync)")
        outcome = "goal" if reached(e) else ("collision" if e.collided else "timeout")
        marker = "x" if e.collided else "o"
        curves.append(Curve(f"{label}: {outcome}", e.trace, _color(method), marker))
    return curves


def plot_base_paths(episodes: Sequence[Episode], path: Path, title: str) -> Path | None:
    """Top-down base path of each method's traced episode over the obstacles' tracks."""
    return plots.plot_base_paths([(title, _curves(episodes))], path, "Base paths")


def plot_h_min(episodes: Sequence[Episode], path: Path, title: str) -> Path | None:
    """The shield's minimum barrier value h over time (CBF family) and the true minimum
    distance (every method) of each traced episode."""
    return plots.plot_h_min(_curves(episodes), path, title)


# ------------------------------------------------------------------------------------------ cli


def _figures(
    episodes: Sequence[Episode], modes: Sequence[bool], out: Path, scenario: str, title: str
) -> None:
    """``base_paths_<scenario>[_sync].png`` and ``h_min_<scenario>[_sync].png`` per mode."""
    for latency in modes:
        tag = "" if latency else "_sync"
        chosen = [e for e in episodes if e.meta["latency"] == latency]
        full = f"{title}, latency {'on' if latency else 'off'}"
        plot_base_paths(chosen, out / f"base_paths_{scenario}{tag}.png", full)
        plot_h_min(chosen, out / f"h_min_{scenario}{tag}.png", full)


def _assignment(text: str) -> tuple[str, Any]:
    try:
        return parse_assignment(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.reproduce_paper",
        description="Rebuild the paper's Tables I and II (APF, CasADi MPC, CBF family).",
    )
    p.add_argument("--table", choices=("1", "2", "both"), default="both")
    p.add_argument("--latency", choices=LATENCY_MODES, default="on")
    p.add_argument("--out", type=Path, default=Path("reports/paper"))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="Table I seed set")
    p.add_argument("--speed", type=float, default=0.4, help="Table I speed of the metrics")
    p.add_argument("--max-speed", type=float, default=1.5, help="Table I bisection upper end")
    p.add_argument("--tolerance", type=float, default=0.02, help="Table I bisection tolerance")
    p.add_argument("--grid", type=float, default=0.2, help="Table I scan step before bisecting")
    p.add_argument("--runs", type=int, default=50, help="Table II runs per method")
    p.add_argument("--mpc-runs", type=int, default=None, help="Table II runs for MPC (fewer)")
    p.add_argument("--methods-i", nargs="+", default=list(TABLE_I_METHODS), choices=list(METHODS))
    p.add_argument("--methods-ii", nargs="+", default=list(TABLE_II_METHODS), choices=list(METHODS))
    p.add_argument("--max-steps", type=int, default=None, help="cap on episode steps (tests)")
    p.add_argument(
        "--nominal",
        choices=sorted(NOMINALS),
        default="goal",
        help="the nominal planner every method uses (goal: the paper's straight line)",
    )
    p.add_argument(
        "--shield-param",
        type=_assignment,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a filter parameter of the CBF family, e.g. gamma=20 (repeatable)",
    )
    p.add_argument("--no-progress", action="store_true")
    executor.add_executor_arguments(p)
    return p


def _check_args(args: argparse.Namespace) -> None:
    if not args.seeds:
        raise SystemExit("--seeds needs at least one seed")
    for name in ("speed", "max_speed", "tolerance", "grid"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0.0):
            raise SystemExit(f"--{name.replace('_', '-')} must be > 0, got {value!r}")
    if args.runs < 1:
        raise SystemExit(f"--runs must be >= 1, got {args.runs!r}")
    if args.mpc_runs is not None and args.mpc_runs < 1:
        raise SystemExit(f"--mpc-runs must be >= 1, got {args.mpc_runs!r}")
    if args.max_steps is not None and args.max_steps < 1:
        raise SystemExit(f"--max-steps must be >= 1, got {args.max_steps!r}")
    try:
        executor.check_workers(args.workers)
    except ValueError as err:
        raise SystemExit(str(err)) from None


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the reproduction and write the report; returns what ``results.json`` holds."""
    import pandas as pd

    from training.common import machine_info

    args = build_parser().parse_args(argv)
    _check_args(args)
    if args.workers is None:
        args.workers = executor.default_workers()
    args.shield_params = dict(args.shield_param) or None
    if args.shield_params:
        from safe_env.filter import make_params

        try:  # fail now, not after an hour of baselines
            make_params("rdcbf", args.shield_params).validate()
        except (TypeError, ValueError) as err:
            raise SystemExit(f"--shield-param: {err}") from err
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    modes = {"on": [True], "off": [False], "both": [True, False]}[args.latency]
    started = time.perf_counter()
    result: dict[str, Any] = {
        "command": "python -m training.reproduce_paper "
        + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
        "machine": machine_info(),
        "shield_params": args.shield_params,
        "nominal": args.nominal,
    }
    planned = plan_jobs(args, modes)
    batch = executor.run_jobs(
        run_job,
        [p.job for p in planned],
        workers=args.workers,
        ray_address=args.ray_address,
        desc="paper tables",
        progress=not args.no_progress,
    )
    results = [None if isinstance(r, executor.JobFailure) else r for r in batch.results]
    result["workers"] = args.workers
    result["ray_address"] = args.ray_address
    result["status"] = "interrupted (Ctrl-C)" if batch.interrupted else "complete"
    result["failures"] = [f.describe() for f in batch.failures]
    md = ["# Paper reproduction: Tables I and II", ""]
    if batch.interrupted or batch.failures:
        md += [f"**Partial results** ({result['status']}; {len(batch.failures)} failed jobs).", ""]
        md += [f"- {line}" for line in result["failures"]] + [""]
    if args.table in ("1", "both"):
        rows_i: list[dict[str, Any]] = []
        eps_i: list[Episode] = []
        for lat in modes:
            rows, eps = table_i_rows(planned, results, args.methods_i, lat)
            rows_i += rows
            eps_i += eps
        pd.DataFrame([{k: v for k, v in r.items() if k != "speed_probes"} for r in rows_i]).to_csv(
            out / "table_i.csv", index=False
        )
        result["table_i"] = rows_i
        result["table_i_episodes"] = [e.record() for e in eps_i]
        md += [
            f"## Table I (scenario A; seeds {list(args.seeds)}; metrics at {args.speed} m/s)",
            "",
            markdown_table_i(rows_i),
            "",
        ]
        _figures(eps_i, modes, out, "a", f"Scenario A at {args.speed} m/s, seed {args.seeds[0]}")
    if args.table in ("2", "both"):
        rows_ii: list[dict[str, Any]] = []
        eps_ii: list[Episode] = []
        for lat in modes:
            rows, eps = table_ii_rows(planned, results, args.methods_ii, lat)
            rows_ii += rows
            eps_ii += eps
        pd.DataFrame(rows_ii).to_csv(out / "table_ii.csv", index=False)
        result["table_ii"] = rows_ii
        result["table_ii_episodes"] = [e.record() for e in eps_ii]
        md += [
            f"## Table II (scenario B; {args.runs} runs per method"
            + (f", {args.mpc_runs} for MPC" if args.mpc_runs else "")
            + ")",
            "",
            markdown_table_ii(rows_ii),
            "",
        ]
        _figures(eps_ii, modes, out, "b", "Scenario B, seed 0")
    result["wall_s"] = time.perf_counter() - started
    md += [
        f"Command: `{result['command']}`; wall time {result['wall_s']:.0f} s on "
        f"{result['machine']['cpu']} ({result['machine']['usable_cores']} cores, "
        f"{'Ray at ' + str(args.ray_address) if args.ray_address else args.workers} workers).",
        "",
    ]
    (out / "tables.md").write_text("\n".join(md), encoding="utf-8")
    with open(out / "results.json", "w", encoding="utf-8") as f:
        json.dump(finite_or_null(result), f, indent=2)
    print("\n".join(md))
    print(f"report written to {out}/")
    if batch.interrupted:
        raise SystemExit(130)
    return result


if __name__ == "__main__":
    main()
