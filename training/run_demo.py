"""The end-to-end job: PPO with and without the RDCBF shield on scenario A, evaluated both ways.

``python -m training.demo`` (``make demo``) runs :func:`run_demo`:

1. measures environment steps per second with and without the shield (the GoalPlanner driving);
2. trains PPO twice on ``safe_env/MobileManipulatorApproach-v0`` with the same seed and
   hyperparameters (``training/hyperparams/ppo.yml``): once with the RDCBF shield in the loop,
   once without (a short run that shows the loop);
3. evaluates the shipped policy ``pretrained/ppo_a_rdcbf`` (800k steps with the shield), both
   policies just trained and the GoalPlanner (the obstacle-blind nominal controller, as a
   reference) without and with the shield, on the same evaluation seeds;
4. prints the outcome table, then the timing table, and the path of the report
   (``reports/demo_<stamp>/report.md``, with plots and a video).

Training and evaluation are seeded and deterministic, so the outcome table is the same on every
run of the same command on one machine (``tests/test_demo.py`` runs it twice at a tiny budget
and compares); the timing table is measured and varies. The default budget (``--timesteps
75000`` per run, ``--episodes 20``) takes about 5 minutes on 2 CPU cores; larger budgets by
flag. Runs go to ``runs/``, reports to ``reports/``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from training.benchmark import measure_env_rate
from training.common import machine_info, shield_label

__all__ = ["DEFAULT_EPISODES", "DEFAULT_TIMESTEPS", "main", "measure_env_rate", "run_demo"]

ENV_ID = "safe_env/MobileManipulatorApproach-v0"
#: The shipped policy the demo evaluates beside the ones it trains.
PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "ppo_a_rdcbf"
#: PPO steps per training run of the default budget (two runs).
DEFAULT_TIMESTEPS = 75_000
#: Evaluation episodes per (policy, shield setting) of the default budget.
DEFAULT_EPISODES = 20
#: First evaluation seed: far from the training seeds (seed + env rank).
EVAL_SEED = 1000


def run_demo(
    timesteps: int = DEFAULT_TIMESTEPS,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    shield: str = "rdcbf",
    env_id: str = ENV_ID,
    runs_root: str | Path = "runs",
    reports_root: str | Path = "reports",
    video: bool = True,
    progress: bool = True,
    command: Sequence[str] | None = None,
    pretrained: str | Path | None = PRETRAINED,
    workers: int | None = None,
) -> tuple[Path, str]:
    """Train, evaluate, print the tables; returns the path of ``report.md`` and the outcome
    table (``pretrained=None`` leaves the shipped policy out)."""
    from training import report
    from training.evaluate import evaluate, load_run, planner_spec
    from training.train import resolve_config, train

    start = time.perf_counter()
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    machine = machine_info()
    print(f"machine: {machine['cpu']}, {machine['cores']} cores; {machine['versions']}")
    print(f"environment: {env_id}")
    for setting in (None, shield):
        rate = measure_env_rate(env_id, setting)
        extra = ""
        stats = rate["shield_stats"]
        if stats:
            extra = (
                f" (filter p50 {stats.get('filter_us_p50', float('nan')):.0f} µs, "
                f"p99 {stats.get('filter_us_p99', float('nan')):.0f} µs)"
            )
        print(f"  env steps/s, shield {rate['shield']}: {rate['steps_per_s']:.0f}{extra}")

    run_root = Path(runs_root) / f"demo_{stamp}"
    timings: dict[str, float] = {}
    run_dirs: dict[str, Path] = {}
    for setting in (shield, None):
        label = shield_label(setting)
        config = resolve_config(env_id, seed=seed, shield=label, n_timesteps=timesteps)
        print(f"\ntraining PPO, shield {label}: {timesteps} steps, {config['n_envs']} envs")
        t0 = time.perf_counter()
        result = train(
            config,
            run_root / f"ppo_{label}",
            progress_bar=progress,
            command=command,
        )
        timings[f"train_{label}"] = time.perf_counter() - t0
        run_dirs[label] = result.run_dir
        print(
            f"  {result.timesteps} steps in {result.wall_seconds:.0f} s "
            f"({result.steps_per_second:.0f} steps/s): {result.run_dir}"
        )

    specs = []
    if pretrained is not None:
        specs.append(load_run(pretrained, name=f"{Path(pretrained).name} (pretrained)"))
    specs += [
        load_run(run_dirs[shield], name=f"PPO trained with {shield}"),
        load_run(run_dirs["none"], name="PPO trained without shield"),
        planner_spec("goal", env_id, name="GoalPlanner"),
    ]
    print(f"\nevaluating {len(specs)} policies x 2 shield settings x {episodes} episodes")
    t0 = time.perf_counter()
    results, report_path = evaluate(
        specs,
        (None, shield),
        episodes=episodes,
        seed=EVAL_SEED,
        out_dir=Path(reports_root) / f"demo_{stamp}",
        video=video,
        progress=progress,
        command=command,
        workers=workers,
    )
    timings["evaluate"] = time.perf_counter() - t0
    total = time.perf_counter() - start
    rows = [r.metrics() for r in results]
    outcome = report.markdown_table(rows, report.OUTCOME_COLUMNS)
    print(
        f"\noutcomes ({episodes} episodes per row, seeds {EVAL_SEED}-{EVAL_SEED + episodes - 1}):\n"
    )
    print(outcome)
    print("\ntiming (measured in this run):\n")
    print(report.markdown_table(rows, report.TIMING_COLUMNS))
    print(
        "\ntime: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items())
        + f"; total {total / 60:.1f} min"
    )
    print(f"report: {report_path}")
    return report_path, outcome


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog="python -m training.demo",
        description="Train PPO with and without the RDCBF shield on scenario A and compare.",
    )
    p.add_argument(
        "--timesteps", type=int, default=DEFAULT_TIMESTEPS, help="PPO steps per training run"
    )
    p.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help="evaluation episodes per row"
    )
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--shield", default="rdcbf", help="shield variant to compare against none")
    p.add_argument("--runs-root", default="runs")
    p.add_argument("--reports-root", default="reports")
    p.add_argument(
        "--pretrained",
        default=str(PRETRAINED),
        help="a run folder evaluated beside the new runs ('none' to leave it out)",
    )
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> Path:
    """Parse the command line and run :func:`run_demo`."""
    import sys

    from training.common import check_shield

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.timesteps < 1 or args.episodes < 1:
        parser.error("--timesteps and --episodes must be >= 1")
    try:
        variant = check_shield(args.shield)
    except ValueError as err:
        parser.error(str(err))
    if variant is None:
        parser.error("--shield must name a shield variant to compare against no shield")
    pretrained = None if args.pretrained.lower() == "none" else Path(args.pretrained)
    if pretrained is not None and not (pretrained / "model.zip").is_file():
        parser.error(f"--pretrained {args.pretrained!r} is not a run folder (no model.zip)")
    command = [sys.executable, "-m", "training.demo", *(argv if argv is not None else sys.argv[1:])]
    return run_demo(
        timesteps=args.timesteps,
        episodes=args.episodes,
        seed=args.seed,
        shield=variant,
        runs_root=args.runs_root,
        reports_root=args.reports_root,
        video=not args.no_video,
        progress=not args.no_progress,
        command=command,
        pretrained=pretrained,
    )[0]


if __name__ == "__main__":
    main()
