"""How fast is the shield? Environment throughput with and without it, and the native (Rust)
filter step against the same RDCBF QP written the way a Python user would write it.

``python -m training.benchmark`` measures, in one run:

1. **env steps/s** of scenarios A and B, unshielded and with the ``rdcbf`` shield, the
   GoalPlanner driving (time spent in ``env.step`` only), and **env.step ÷ physics**: before
   every step, the same ``frame_skip`` ``mj_step`` calls are timed on a copy of the state, so
   the ratio of the two medians is measured in one run, interleaved (the shield's Python-side
   time ÷ its core step, from its own statistics, is reported with it);
2. **filter time per step** on states logged from both scenarios (the GoalPlanner under the
   shield): the native filter as the shield drives it (obstacle shapes set once per episode,
   ``Filter.update_obstacles`` then ``Filter.step`` every step) against
   :class:`training.reference_filter.PythonRDCBF`, the same constraints and QP in Python;
3. the agreement of the two (largest ``|u_python - u_rust|``), so the comparison is between two
   implementations of the same filter.

With ``--ppo-steps N`` it also measures **PPO training throughput** (environment steps per
wall-clock second of ``model.learn``, updates included) with the shipped hyperparameters and 2
envs, unshielded and shielded, alternating, best of ``--repeats``; and the ratio of the two.
Where that time goes is reported with it: the wall time per step spent collecting rollouts and
in the rest of ``learn`` (PPO's updates), and how much one env step slows down when two
processes step envs at once (:func:`measure_concurrency`), the floor of a 2-env rollout.

The result is printed as ratios, with the machine described, and optionally written as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from training.common import (
    APPROACH_ID,
    CLUTTER_ID,
    machine_info,
    make_env,
    shield_label,
    shield_summary,
)
from training.reference_filter import PythonRDCBF

__all__ = [
    "LoggedStep",
    "log_states",
    "main",
    "measure_concurrency",
    "measure_env_rate",
    "measure_ppo_rates",
    "run_benchmark",
]

FloatArray = NDArray[np.float64]
SCENARIOS = {
    "A": APPROACH_ID,
    "B": CLUTTER_ID,
}
# ------------------------------------------------------------------------------ env throughput


def measure_env_rate(
    env_id: str,
    shield: str | None,
    steps: int = 500,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Steps per second of ``env.step`` with the GoalPlanner driving (episodes restart as needed),
    and the step's time over its physics: before each step, ``frame_skip`` ``mj_step`` calls
    are timed on a copy of the state (``mj_copyData``), interleaved with the steps.

    Returns:
        ``{"shield", "steps", "steps_per_s", "env_step_p50_us", "physics_p50_us",
        "env_over_physics", "shield_stats"}`` (stats None unshielded); ``env_over_physics`` is
        the ratio of the two medians.
    """
    from safe_env.planners import GoalPlanner

    env = make_env(env_id, shield=shield, shield_params=shield_params if shield else None)
    try:
        obs, _ = env.reset(seed=seed)
        planner = GoalPlanner(env)
        base = env.unwrapped
        scratch = mujoco.MjData(base.model)
        step_s: list[float] = []
        physics_s: list[float] = []
        for _ in range(steps):
            action, _ = planner.predict(obs)
            model = base.model  # the random id rebuilds its model at reset
            if scratch.model is not model:
                scratch = mujoco.MjData(model)
            mujoco.mj_copyData(scratch, model, base.data)
            t0 = time.perf_counter()
            for _ in range(base.frame_skip):
                mujoco.mj_step(model, scratch)
            t1 = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(action)
            t2 = time.perf_counter()
            physics_s.append(t1 - t0)
            step_s.append(t2 - t1)
            if terminated or truncated:
                obs, _ = env.reset()
        stats = shield_summary(env)
    finally:
        env.close()
    elapsed = sum(step_s)
    step_p50 = float(np.median(step_s)) * 1e6
    physics_p50 = float(np.median(physics_s)) * 1e6
    return {
        "shield": shield_label(shield),
        "steps": steps,
        "steps_per_s": steps / elapsed if elapsed > 0 else math.nan,
        "env_step_p50_us": step_p50,
        "physics_p50_us": physics_p50,
        "env_over_physics": step_p50 / physics_p50 if physics_p50 > 0 else math.nan,
        "shield_stats": stats,
    }


def measure_ppo_rate(
    env_id: str, shield: str | None, timesteps: int, seed: int = 0
) -> dict[str, Any]:
    """PPO steps/s of one training run of ``timesteps`` steps (the shipped hyperparameters for
    ``env_id``, no checkpoints), in a temporary folder."""
    import tempfile

    from training.train import resolve_config, train

    config = resolve_config(env_id, seed=seed, shield=shield_label(shield), n_timesteps=timesteps)
    config["checkpoint_freq"] = 0
    with tempfile.TemporaryDirectory(prefix="ppo_rate_") as tmp:
        result = train(config, Path(tmp) / "run", progress_bar=False, command=["benchmark"])
    per_step = 1e6 / result.timesteps if result.timesteps > 0 else math.nan
    return {
        "shield": shield_label(shield),
        "n_envs": int(config["n_envs"]),
        "timesteps": result.timesteps,
        "wall_seconds": result.wall_seconds,
        "steps_per_s": result.steps_per_second,
        # µs of wall time per environment step: collecting the rollouts (the env processes'
        # steps, the pipes, the policy's forward pass) and the rest (PPO's updates, logging)
        "collect_us_per_step": result.collect_seconds * per_step,
        "update_us_per_step": (result.wall_seconds - result.collect_seconds) * per_step,
    }


def measure_concurrency(
    env_id: str, shield: str | None, steps: int = 1000, seed: int = 0
) -> dict[str, Any]:
    """:func:`measure_env_rate` in one process, then in two processes at once (what
    SubprocVecEnv's 2 envs do on 2 cores): how much one env step slows down when both cores
    step an env. ``slowdown`` is the mean of the two concurrent step medians over the lone one;
    the same for the physics alone (``physics_slowdown``)."""
    from training.executor import Job, run_jobs

    alone = measure_env_rate(env_id, shield, steps, seed)
    jobs = [Job(args=(env_id, shield, steps, seed + k)) for k in range(2)]
    batch = run_jobs(measure_env_rate, jobs, workers=2, desc="concurrent envs", progress=False)
    batch.raise_failures()
    both = batch.done
    step = float(np.mean([r["env_step_p50_us"] for r in both]))
    physics = float(np.mean([r["physics_p50_us"] for r in both]))
    return {
        "shield": shield_label(shield),
        "alone_step_p50_us": alone["env_step_p50_us"],
        "concurrent_step_p50_us": step,
        "slowdown": step / alone["env_step_p50_us"],
        "alone_physics_p50_us": alone["physics_p50_us"],
        "concurrent_physics_p50_us": physics,
        "physics_slowdown": physics / alone["physics_p50_us"],
    }


def measure_ppo_rates(
    env_id: str, timesteps: int, repeats: int = 1, seed: int = 0, env_steps: int = 1000
) -> dict[str, Any]:
    """:func:`measure_ppo_rate` unshielded and with ``rdcbf``, alternating, best of
    ``repeats``; ``shielded_over_unshielded`` is the ratio of the two bests; then
    :func:`measure_concurrency` of ``env_steps`` steps for each."""
    runs: dict[str, list[float]] = {"none": [], "rdcbf": []}
    fastest: dict[str, dict[str, Any]] = {}
    n_envs = 0
    for _ in range(repeats):
        for shield in (None, "rdcbf"):
            r = measure_ppo_rate(env_id, shield, timesteps, seed)
            runs[r["shield"]].append(r["steps_per_s"])
            if r["shield"] not in fastest or r["steps_per_s"] > fastest[r["shield"]]["steps_per_s"]:
                fastest[r["shield"]] = r
            n_envs = r["n_envs"]
    best = {k: r["steps_per_s"] for k, r in fastest.items()}
    return {
        "timesteps": timesteps,
        "n_envs": n_envs,
        "steps_per_s": best,
        "steps_per_s_all": runs,
        "shielded_over_unshielded": best["rdcbf"] / best["none"],
        # where the time of the fastest run of each went, µs per environment step
        "split_us_per_step": {
            k: {"collect": r["collect_us_per_step"], "update": r["update_us_per_step"]}
            for k, r in fastest.items()
        },
        "concurrency": {
            k: measure_concurrency(env_id, None if k == "none" else k, env_steps, seed)
            for k in runs
        },
    }


# --------------------------------------------------------------------------------- logging


@dataclass(frozen=True)
class LoggedStep:
    """What the shield receives at one step: measured state, nominal command, obstacles."""

    q: FloatArray
    qdot: FloatArray
    u_nom: FloatArray
    obstacles: list[Any]
    dt: float
    episode_start: bool


def log_states(
    env_id: str,
    steps: int,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
) -> list[LoggedStep]:
    """States seen by the ``rdcbf`` shield with the GoalPlanner driving, ``steps`` of them."""
    from safe_env.planners import GoalPlanner

    env = make_env(env_id, shield="rdcbf", shield_params=shield_params)
    log: list[LoggedStep] = []
    try:
        u = env.unwrapped
        dt = float(u.control_dt)
        obs, _ = env.reset(seed=seed)
        planner = GoalPlanner(env)
        start = True
        while len(log) < steps:
            action, _ = planner.predict(obs)
            q, qdot = u.robot_state()
            log.append(
                LoggedStep(q, qdot, u.action_to_velocity(action), u.measured_obstacles(), dt, start)
            )
            obs, _, terminated, truncated, _ = env.step(action)
            start = False
            if terminated or truncated:
                obs, _ = env.reset()
                start = True
    finally:
        env.close()
    return log


# ------------------------------------------------------------------------------- benchmark


def _percentiles(seconds: Sequence[float]) -> dict[str, float]:
    us = 1e6 * np.asarray(seconds, dtype=np.float64)
    return {
        "p50_us": float(np.percentile(us, 50)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
    }


def compare_filters(
    env_id: str,
    log: Sequence[LoggedStep],
    shield_params: Mapping[str, Any] | None = None,
    repeats: int = 3,
) -> dict[str, Any]:
    """Replay ``log`` through the native filter and :class:`PythonRDCBF`; time and compare.

    Both are the paper's filter (``feasibility="none"``): the reference implements the QP, not
    the backup check of safe_env's default shield."""
    from safe_env import filter as native

    paper = {**native.PAPER_FILTER, **(shield_params or {})}
    env = make_env(env_id, shield="rdcbf", shield_params=paper)
    try:
        wrapper = find_shield(env)
        # The shield's own filter: the parameters include the bounds it derived from the scenario.
        rust = wrapper.filter
        py = PythonRDCBF(env.unwrapped, rust.params.to_dict(), rust.self_pairs)
        exact = bool(wrapper.exact_cuboids)
        rust_step, rust_total, py_total, py_barrier, py_qp = [], [], [], [], []
        du: list[float] = []
        dh: list[float] = []
        rows_diff: list[float] = []
        row_count_mismatch = 0
        statuses: dict[str, int] = {}
        for _ in range(repeats):
            rust.reset()
            py.reset()
            for s in log:
                if s.episode_start:
                    rust.reset()
                    py.reset()
                    # The shield's path: shapes once per episode, positions every step.
                    rust.set_obstacles(native.obstacles_from_states(s.obstacles, exact))
                positions = np.array([o.position for o in s.obstacles], dtype=np.float64)
                velocities = np.array([o.velocity for o in s.obstacles], dtype=np.float64)
                t0 = time.perf_counter()
                rust.update_obstacles(positions, velocities)
                t1 = time.perf_counter()
                u_rust, report = rust.step(s.q, s.qdot, s.u_nom, s.dt)
                t2 = time.perf_counter()
                u_py, info = py.step(s.q, s.qdot, s.u_nom, s.obstacles, s.dt)
                t3 = time.perf_counter()
                # Both observers see the command that is applied (the native one), so that the
                # comparison isolates the barrier terms and the QP.
                py.observe_applied(np.asarray(u_rust))
                rust_step.append(t2 - t1)
                rust_total.append(t2 - t0)
                py_total.append(t3 - t2)
                py_barrier.append(info["barrier_s"])
                py_qp.append(info["qp_s"])
                du.append(float(np.max(np.abs(np.asarray(u_rust) - u_py))))
                a_rust, b_rust, _ = rust.last_constraints()
                a_py, b_py = py.last_constraints
                if a_rust.shape == a_py.shape:
                    rows_diff.append(
                        max(
                            float(np.max(np.abs(a_rust - a_py), initial=0.0)),
                            float(np.max(np.abs(b_rust - b_py), initial=0.0)),
                        )
                    )
                else:
                    row_count_mismatch += 1
                h_rust = float(_get(report, "h_min"))
                if math.isfinite(h_rust) and math.isfinite(info["h_min"]):
                    dh.append(abs(h_rust - info["h_min"]))
                statuses[info["status"]] = statuses.get(info["status"], 0) + 1
    finally:
        env.close()
    result = {
        "env_id": env_id,
        "steps": len(log),
        "repeats": repeats,
        "n_obstacles": len(log[0].obstacles) if log else 0,
        "rust_step": _percentiles(rust_step),
        "rust_with_update": _percentiles(rust_total),
        "python": _percentiles(py_total),
        "python_barrier_terms": _percentiles(py_barrier),
        "python_qp": _percentiles(py_qp),
        "max_abs_du": float(np.max(du)) if du else math.nan,
        "median_abs_du": float(np.median(du)) if du else math.nan,
        "max_abs_dh_min": float(np.max(dh)) if dh else math.nan,
        "max_abs_constraint_diff": float(np.max(rows_diff)) if rows_diff else math.nan,
        "row_count_mismatches": row_count_mismatch,
        "python_statuses": statuses,
        "shield_params": rust.params.to_dict(),
    }
    result["ratio_python_over_rust_p50"] = (
        result["python"]["p50_us"] / result["rust_step"]["p50_us"]
    )
    result["ratio_python_over_rust_with_update_p50"] = (
        result["python"]["p50_us"] / result["rust_with_update"]["p50_us"]
    )
    return result


def find_shield(env: Any) -> Any:
    """The ``safe_env.shield.ShieldWrapper`` inside a wrapper stack.

    Raises:
        ValueError: when the environment is not shielded.
    """
    from safe_env.shield import ShieldWrapper

    layer = env
    while layer is not None:
        if isinstance(layer, ShieldWrapper):
            return layer
        layer = getattr(layer, "env", None)
    raise ValueError("the environment has no ShieldWrapper")


def _get(report: Any, key: str) -> Any:
    return report[key] if isinstance(report, Mapping) else getattr(report, key)


def run_benchmark(
    scenarios: Sequence[str] = ("A", "B"),
    env_steps: int = 1000,
    filter_steps: int = 300,
    repeats: int = 3,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
    progress: bool = True,
    ppo_steps: int = 0,
) -> dict[str, Any]:
    """Everything of the module docstring; returns a JSON-serialisable dict (``ppo_steps > 0``
    adds the PPO throughput of each scenario)."""
    from tqdm.auto import tqdm

    out: dict[str, Any] = {"machine": machine_info(), "scenarios": {}}
    jobs = [(name, SCENARIOS[name]) for name in scenarios]
    for name, env_id in tqdm(jobs, desc="benchmark", disable=not progress):
        # Alternating measurements, best of `repeats`: robust to other load on the machine.
        rates: dict[str, list[float]] = {"none": [], "rdcbf": []}
        ratios: dict[str, list[float]] = {"none": [], "rdcbf": []}
        python_over_core: list[float] = []
        shielded: dict[str, Any] = {}
        for _ in range(repeats):
            plain = measure_env_rate(env_id, None, env_steps, seed)
            rates["none"].append(plain["steps_per_s"])
            ratios["none"].append(plain["env_over_physics"])
            shielded = measure_env_rate(env_id, "rdcbf", env_steps, seed, shield_params)
            rates["rdcbf"].append(shielded["steps_per_s"])
            ratios["rdcbf"].append(shielded["env_over_physics"])
            python_over_core.append(shielded["shield_stats"]["python_over_core"])
        log = log_states(env_id, filter_steps, seed, shield_params)
        out["scenarios"][name] = {
            "env_id": env_id,
            "env_steps_per_s": {k: max(v) for k, v in rates.items()},
            "env_steps_per_s_all": rates,
            # median over the repeats of each run's own ratio (both times measured in that run)
            "env_over_physics": {k: float(np.median(v)) for k, v in ratios.items()},
            "env_over_physics_all": ratios,
            "shield_python_over_core": float(np.median(python_over_core)),
            "shield_python_over_core_all": python_over_core,
            "shield_stats": shielded["shield_stats"],
            "filters": compare_filters(env_id, log, shield_params, repeats),
        }
        if ppo_steps > 0:
            out["scenarios"][name]["ppo"] = measure_ppo_rates(
                env_id, ppo_steps, repeats, seed, env_steps
            )
    return out


#: The notes printed under the benchmark table.
BENCHMARK_NOTES = (
    "env steps/s: GoalPlanner driving, time in env.step only, best of the repeats",
    "(the shielded env can be faster: fewer contacts to resolve).",
    "env.step / physics: median env.step time over the median time of the same frame_skip",
    "mj_step calls on a copy of the state, timed before every step in the same run (median",
    "over the repeats). shield Python / core: the shield's own statistics, the filter calls",
    "timed from Python (update_obstacles + step) over the core Filter::step timed inside the",
    "binding, medians, the same steps.",
    "Python / Rust: median time of the Python filter step over the native one, both from",
    "the same measured state and obstacles; the native step excludes update_obstacles,",
    "the per-step move of the obstacles that the shield also times, shown separately.",
    "max abs du: largest (median) difference of the two safe commands over the logged",
    "steps (clarabel's interior-point accuracy); max abs row diff: largest difference of",
    "the QP rows and right-hand sides of the two filters.",
)


def format_benchmark(result: Mapping[str, Any]) -> str:
    """The printed summary: machine, env throughput, filter times and their ratios."""
    m = result["machine"]
    v = m["versions"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), {m['platform']}",
        "versions: " + ", ".join(f"{k} {val}" for k, val in v.items()),
        "",
        "| scenario | obstacles | env steps/s (none) | env steps/s (rdcbf) | rdcbf / none |"
        " env.step / physics (none) | env.step / physics (rdcbf) | shield Python / core |"
        " Rust step p50/p99 [µs] | Rust update_obstacles + step p50 [µs] |"
        " Python p50/p99 [µs] | Python barrier / QP p50 [µs] | Python / Rust |"
        " max abs du (median) | max abs row diff |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, s in result["scenarios"].items():
        f = s["filters"]
        rates = s["env_steps_per_s"]
        lines.append(
            f"| {name} | {f['n_obstacles']} | {rates['none']:.0f} | {rates['rdcbf']:.0f} "
            f"| {rates['rdcbf'] / rates['none']:.2f} "
            f"| {s['env_over_physics']['none']:.2f} | {s['env_over_physics']['rdcbf']:.2f} "
            f"| {s['shield_python_over_core']:.2f} "
            f"| {f['rust_step']['p50_us']:.0f} / {f['rust_step']['p99_us']:.0f} "
            f"| {f['rust_with_update']['p50_us']:.0f} "
            f"| {f['python']['p50_us']:.0f} / {f['python']['p99_us']:.0f} "
            f"| {f['python_barrier_terms']['p50_us']:.0f} / {f['python_qp']['p50_us']:.0f} "
            f"| x{f['ratio_python_over_rust_p50']:.1f} "
            f"| {f['max_abs_du']:.1e} ({f['median_abs_du']:.0e}) "
            f"| {f['max_abs_constraint_diff']:.0e} |"
        )
    lines += [
        "",
        " ".join(BENCHMARK_NOTES),
    ]
    ppo = {name: s["ppo"] for name, s in result["scenarios"].items() if "ppo" in s}
    if ppo:
        lines += [
            "",
            "| scenario | PPO steps | envs | PPO steps/s (none) | PPO steps/s (rdcbf) "
            "| rdcbf / none | collect + update [µs/step] (none) "
            "| collect + update [µs/step] (rdcbf) | env step alone -> 2 at once [µs] (none) "
            "| env step alone -> 2 at once [µs] (rdcbf) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for name, p in ppo.items():
            r = p["steps_per_s"]
            sp, cc = p["split_us_per_step"], p["concurrency"]
            cells = [f"{sp[k]['collect']:.0f} + {sp[k]['update']:.0f}" for k in ("none", "rdcbf")]
            cells += [
                f"{cc[k]['alone_step_p50_us']:.0f} -> {cc[k]['concurrent_step_p50_us']:.0f} "
                f"(x{cc[k]['slowdown']:.2f})"
                for k in ("none", "rdcbf")
            ]
            lines.append(
                f"| {name} | {p['timesteps']} | {p['n_envs']} | {r['none']:.0f} | {r['rdcbf']:.0f} "
                f"| {p['shielded_over_unshielded']:.2f} | " + " | ".join(cells) + " |"
            )
        lines += [
            "",
            "PPO steps/s: environment steps over the wall time of model.learn (rollouts and "
            "updates), the shipped hyperparameters, best of the repeats. collect + update: "
            "that run's wall time per environment step collecting rollouts (env processes, "
            "pipes, the policy's forward pass) and in the rest of learn (PPO's updates, "
            "logging). env step alone -> 2 at once: the median env.step (GoalPlanner driving) "
            "in one process, then in each of two processes stepping at the same time.",
        ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog="python -m training.benchmark",
        description="Env throughput with and without the shield; Rust filter vs Python filter.",
    )
    p.add_argument("--scenarios", default="A,B", help="comma-separated: A, B")
    p.add_argument("--env-steps", type=int, default=1000, help="steps per throughput measurement")
    p.add_argument("--filter-steps", type=int, default=300, help="logged states per scenario")
    p.add_argument("--repeats", type=int, default=3, help="throughput measurements and log replays")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--ppo-steps",
        type=int,
        default=0,
        help="also time PPO training of this many steps per run, with and without the shield",
    )
    p.add_argument("--out", default=None, help="write the result as JSON here")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Parse the command line, run, print the table (and write the JSON)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    scenarios = [s.strip().upper() for s in args.scenarios.split(",") if s.strip()]
    unknown = [s for s in scenarios if s not in SCENARIOS]
    if unknown or not scenarios:
        parser.error(f"unknown scenarios {unknown}; choose from {sorted(SCENARIOS)}")
    for name in ("env_steps", "filter_steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.ppo_steps < 0:
        parser.error(f"--ppo-steps must be >= 0, got {args.ppo_steps}")
    result = run_benchmark(
        scenarios,
        args.env_steps,
        args.filter_steps,
        args.repeats,
        args.seed,
        progress=not args.no_progress,
        ppo_steps=args.ppo_steps,
    )
    print(format_benchmark(result))
    if args.out:
        path = Path(args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2, default=str), encoding="utf-8")
        print(f"\nwritten: {path}")
    return result


if __name__ == "__main__":
    main()
