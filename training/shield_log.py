"""The shield's step from Python against criterion on the same states.

``python -m training.shield_log --scenario B --out reports/shield_log_b.json`` drives the
shielded env with the GoalPlanner and writes, as JSON, everything the native filter received
at each step: the filter's configuration (the robot model built from the MJCF, the velocity and
position limits, the self-collision pairs, every parameter by name), each episode's obstacle
shapes, and per step ``q``, ``qdot``, ``u_nom``, ``dt``, the obstacles' measured positions and
velocities, and the safe command the filter answered (the Rust reader replays the steps and
checks that it answers the same). The same command and seed run twice: once untouched, for
the shield's own timing of the step seen from Python (``update_obstacles`` + ``step``, what
:class:`safe_env.shield.Shield` times), and once with a recorder around the filter (the env is
deterministic, so both runs see the same states; the file says whether the safe commands
agree).

The criterion bench ``env_log`` (``rust/rdcbf/benches/filter.rs``) replays the file through the
same ``update_obstacles`` + ``step`` path in Rust:
``RDCBF_SHIELD_LOG=reports/shield_log_b.json cargo bench -p rdcbf --bench filter -- env_log``.
With ``--criterion`` this module runs that bench itself (wall clock, like Python's timer) and
prints the ratio of the Python mean to criterion's per-step time (a criterion sample averages
consecutive logged steps), with the p50 ratio beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.common import APPROACH_ID, CLUTTER_ID, make_env
from training.rollout import finite_or_null

__all__ = ["FORMAT", "criterion_median_us", "main", "record_log"]

#: The file's format tag (the Rust reader checks it).
FORMAT = "rdcbf-shield-log/1"
SCENARIOS = {"A": APPROACH_ID, "B": CLUTTER_ID}
REPO = Path(__file__).resolve().parent.parent
#: The criterion benchmark that replays a log: group ``env_log``, the shield's path.
BENCH_ID = "env_log/update_step"


def _obstacle(o: Any) -> dict[str, Any]:
    """One native ``Obstacle`` as its constructor's arguments (``kind`` + ``args``)."""
    return {"kind": o.kind, "args": finite_or_null(list(o.__reduce__()[1]))}


def _config(native: Any) -> dict[str, Any]:
    """A native ``Filter``'s configuration (its pickled constructor arguments)."""
    model, lo, hi, params, position, workspace, pairs = native.__reduce__()[1]
    bodies, capsules = model.__reduce__()[1]
    return {
        "model": {"bodies": finite_or_null(bodies), "capsules": finite_or_null(capsules)},
        "velocity_lo": finite_or_null(lo),
        "velocity_hi": finite_or_null(hi),
        "position_limits": finite_or_null(position),
        "workspace": finite_or_null(workspace),
        "self_pairs": finite_or_null(pairs),
        "params": finite_or_null(params.to_dict()),
    }


class _Recorder:
    """Stands in for the shield's native filter: forwards every call, keeps what it is given."""

    def __init__(self, native: Any) -> None:
        self._native = native
        self.episodes: list[dict[str, Any]] = []
        self.u_safe: list[np.ndarray] = []
        self._moved: tuple[Any, Any] | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._native, name)

    def set_obstacles(self, obstacles: Sequence[Any]) -> None:
        self._native.set_obstacles(obstacles)
        self.episodes.append({"obstacles": [_obstacle(o) for o in obstacles], "steps": []})

    def update_obstacles(self, positions: Any, velocities: Any) -> None:
        self._native.update_obstacles(positions, velocities)
        self._moved = (np.array(positions, dtype=float), np.array(velocities, dtype=float))

    def step(self, q: Any, qdot: Any, u_nom: Any, dt: float) -> Any:
        u, report = self._native.step(q, qdot, u_nom, dt)
        positions, velocities = self._moved if self._moved is not None else ([], [])
        self._moved = None
        self.episodes[-1]["steps"].append(
            {
                "q": finite_or_null(np.asarray(q)),
                "qdot": finite_or_null(np.asarray(qdot)),
                "u_nom": finite_or_null(np.asarray(u_nom)),
                "dt": float(dt),
                "positions": finite_or_null(positions),
                "velocities": finite_or_null(velocities),
                "u_safe": finite_or_null(np.asarray(u)),
            }
        )
        self.u_safe.append(np.asarray(u).copy())
        return u, report


def _drive(env_id: str, steps: int, seed: int, record: bool) -> tuple[Any, list[np.ndarray], Any]:
    """``steps`` GoalPlanner steps of the shielded env; ``(shield stats, u_safe, recorder)``."""
    from safe_env.planners import GoalPlanner
    from training.benchmark import find_shield

    env = make_env(env_id, shield="rdcbf")
    try:
        shield = find_shield(env).core
        recorder = None
        if record:
            recorder = _Recorder(shield.filter)
            shield.filter = recorder
        obs, _ = env.reset(seed=seed)
        planner = GoalPlanner(env)
        shield.stats.reset()
        u_safe: list[np.ndarray] = []
        for _ in range(steps):
            action, _ = planner.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            u_safe.append(np.asarray(info["u_safe"], dtype=float))
            if terminated or truncated:
                obs, _ = env.reset()
        stats = shield.stats.summary()
        config = _config(recorder._native if recorder is not None else shield.filter)
    finally:
        env.close()
    return stats, u_safe, (recorder, config)


def record_log(env_id: str, steps: int = 1000, seed: int = 0) -> dict[str, Any]:
    """The log of the module docstring as a JSON-ready dict."""
    stats, u_plain, _ = _drive(env_id, steps, seed, record=False)
    _, u_rec, (recorder, config) = _drive(env_id, steps, seed, record=True)
    agree = len(u_plain) == len(u_rec) and all(
        np.allclose(a, b, atol=1e-12) for a, b in zip(u_plain, u_rec, strict=True)
    )
    return {
        "format": FORMAT,
        "env_id": env_id,
        "seed": seed,
        "steps": steps,
        "python": {
            "filter_us_p50": stats["filter_us_p50"],
            "filter_us_p99": stats["filter_us_p99"],
            "filter_us_mean": stats["filter_us_mean"],
            "core_us_p50": stats["core_us_p50"],
            "python_over_core": stats["python_over_core"],
        },
        "runs_agree": bool(agree),
        **config,
        "episodes": recorder.episodes,
    }


def criterion_median_us(bench_id: str = BENCH_ID, target: Path | None = None) -> float:
    """Criterion's median (µs) of ``bench_id`` from its last run's ``estimates.json``.

    Raises:
        FileNotFoundError: when the bench has not been run (the message names the file).
    """
    root = target or Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    path = root / "criterion" / bench_id / "new" / "estimates.json"
    if not path.exists():
        raise FileNotFoundError(f"no criterion result at {path}: run the env_log bench first")
    data = json.loads(path.read_text(encoding="utf-8"))
    return float(data["median"]["point_estimate"]) / 1e3


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog="python -m training.shield_log",
        description="Log the shield's inputs in A or B; compare the Python step with criterion.",
    )
    p.add_argument("--scenario", default="B", choices=sorted(SCENARIOS))
    p.add_argument("--steps", type=int, default=1000, help="control steps to log")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="reports/shield_log_b.json", help="the JSON log")
    p.add_argument(
        "--criterion",
        action="store_true",
        help="then run the env_log criterion bench on the log and print the ratio",
    )
    return p


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Write the log; with ``--criterion`` run the bench and report Python ÷ criterion."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    log = record_log(SCENARIOS[args.scenario], args.steps, args.seed)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(log), encoding="utf-8")
    py = log["python"]
    print(
        f"{args.scenario}: {args.steps} steps, shield step from Python p50 "
        f"{py['filter_us_p50']:.1f} µs (core inside the binding {py['core_us_p50']:.1f} µs); "
        f"runs agree: {log['runs_agree']}\nwritten: {out}"
    )
    result: dict[str, Any] = {"log": str(out), "python": py}
    if args.criterion:
        # Wall clock, as the Python side's perf_counter (criterion's default here is thread CPU).
        env = {**os.environ, "RDCBF_SHIELD_LOG": str(out.resolve()), "RDCBF_BENCH_WALL_CLOCK": "1"}
        cmd = ["cargo", "bench", "-p", "rdcbf", "--bench", "filter", "--", "env_log"]
        print(
            f"running: RDCBF_SHIELD_LOG={out} RDCBF_BENCH_WALL_CLOCK=1 {' '.join(cmd)}", flush=True
        )
        subprocess.run(cmd, cwd=REPO, env=env, check=True, stdout=sys.stderr)
        crit = criterion_median_us()
        # A criterion sample is a mean over consecutive logged steps: the like-for-like Python
        # figure is the mean; the per-step median is shown too.
        ratio = py["filter_us_mean"] / crit
        print(
            f"criterion {BENCH_ID}: {crit:.1f} µs per step (median of the sample means); "
            f"shield step from Python: mean {py['filter_us_mean']:.1f} µs, "
            f"p50 {py['filter_us_p50']:.1f} µs; Python / criterion = {ratio:.2f} "
            f"(p50: {py['filter_us_p50'] / crit:.2f})"
        )
        result |= {"criterion_us": crit, "python_over_criterion": ratio}
    return result


if __name__ == "__main__":
    main()
