"""Evaluate trained runs and planners with and without the safety shield, on the same seeds.

A thin CLI over importable functions (:func:`load_run`, :func:`evaluate_setting`,
:func:`evaluate`)::

    python -m training.evaluate runs/Approach_rdcbf_s0 runs/Approach_none_s0 --planner goal \\
        --episodes 100 --shields none,rdcbf --out reports/approach

Every policy runs ``--episodes`` episodes under each shield setting; episode ``k`` is reset with
seed ``seed + k`` for every policy and setting, so the rows of the table see the same obstacle
jitter. PPO runs are loaded with their VecNormalize statistics (``training=False``,
``norm_reward=False``) and act deterministically. The report folder gets ``report.md``,
``metrics.csv``, ``metrics.json``, the plots of :mod:`training.report` and a video of one
unshielded and one shielded episode side by side.

Metrics per (policy, shield):

* ``success_rate``, ``return_mean`` / ``return_std``, ``length_mean``, ``time_to_goal_s`` (mean
  over successful episodes), ``path_length_m`` (base path, mean);
* ``collision_episodes`` (episodes with at least one collision step), ``collisions`` (collision
  steps in total, the env's ``info["collisions"]``, measured by MuJoCo), ``cost_rate`` (cost per
  step);
* ``min_distance`` (smallest true robot-obstacle distance of all episodes, m, capped at the
  env's ``distance_max``) and ``min_distance_mean`` (mean of the per-episode minima);
* with a shield: ``h_min`` (smallest barrier value), ``intervention_rate``, ``fallbacks`` /
  ``relaxed`` / ``braking`` (steps per non-solved status), ``n_active_mean``,
  ``filter_us_p50`` / ``filter_us_p99`` (the shield's wall-clock statistics);
* ``env_steps_per_s``: steps per second of wall-clock time spent in ``env.step`` (shield
  included, policy excluded), and ``policy_us`` per step.
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import math
import shlex
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from safe_env.shield import ShieldStats
from training.common import (
    APPROACH_ID,
    NO_SHIELD,
    SHIELD_STATUSES,
    check_env_id,
    check_shield,
    machine_info,
    make_env,
    shield_label,
    shield_stats,
)
from training.executor import (
    Batch,
    Job,
    JobFailure,
    add_executor_arguments,
    check_workers,
    default_workers,
    run_jobs,
)
from training.rollout import (
    PLANNERS,
    Controller,
    Episode,
    PolicyController,
    parse_assignment,
    planner_controller,
    run_episode,
    wrap_residual,
)

__all__ = [
    "PolicySpec",
    "SettingResult",
    "evaluate",
    "evaluate_setting",
    "load_run",
    "main",
    "make_controller",
    "planner_spec",
    "record_video",
    "run_setting_episode",
    "run_settings",
    "setting_jobs",
]

DEFAULT_ENV = APPROACH_ID
DEFAULT_EPISODES = 100


# ------------------------------------------------------------------------------------ policies


@dataclass
class PolicySpec:
    """Something that acts: a trained PPO run or a planner.

    Attributes:
        name: Row label in the report.
        kind: ``"ppo"`` or ``"planner"``.
        env_id: The environment it is evaluated on.
        run_dir: The run folder (PPO), else None.
        config: The run's resolved config (PPO), else {}.
        planner: The planner's name in :data:`training.rollout.PLANNERS` (planner), else None.
    """

    name: str
    kind: str
    env_id: str
    run_dir: Path | None = None
    config: dict[str, Any] = field(default_factory=dict)
    planner: str | None = None

    @property
    def trained_with(self) -> str:
        """The shield the policy was trained with (``"-"`` for a planner)."""
        return str(self.config.get("shield", NO_SHIELD)) if self.kind == "ppo" else "-"


def load_run(run_dir: str | Path, name: str | None = None) -> PolicySpec:
    """A run folder written by :func:`training.train.train` as a :class:`PolicySpec`.

    Raises:
        FileNotFoundError: when the folder lacks ``config.yaml``, ``model.zip`` or
            ``vecnormalize.pkl``.
    """
    run = Path(run_dir)
    for fname in ("config.yaml", "model.zip", "vecnormalize.pkl"):
        if not (run / fname).is_file():
            raise FileNotFoundError(f"{run} is not a training run folder: {fname} is missing")
    with open(run / "config.yaml", encoding="utf-8") as f:
        config = yaml.safe_load(f)
    label = name or f"ppo[{config.get('shield', NO_SHIELD)}]:{run.name}"
    return PolicySpec(label, "ppo", str(config["env_id"]), run, config)


def planner_spec(planner: str, env_id: str, name: str | None = None) -> PolicySpec:
    """A planner of :data:`training.rollout.PLANNERS` as a :class:`PolicySpec`."""
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; choose one of {sorted(PLANNERS)}")
    check_env_id(env_id)
    return PolicySpec(name or f"planner:{planner}", "planner", env_id, planner=planner)


def _ppo_controller(spec: PolicySpec) -> PolicyController:
    """A PPO model and its observation normalisation (frozen), acting deterministically."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    assert spec.run_dir is not None
    # One observation at a time: threads only add synchronisation (ms per call when the
    # cores are busy).
    torch.set_num_threads(1)
    model = PPO.load(spec.run_dir / "model.zip", device="cpu")
    config = spec.config
    residual = config.get("residual")
    dummy = DummyVecEnv(
        [
            lambda: wrap_residual(
                make_env(spec.env_id, env_kwargs=config.get("env_kwargs") or {}), residual
            )
        ]
    )
    vecnorm = VecNormalize.load(str(spec.run_dir / "vecnormalize.pkl"), dummy)
    vecnorm.training = False
    vecnorm.norm_reward = False

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(vecnorm.normalize_obs(obs), deterministic=True)
        return np.asarray(action)

    return PolicyController(act, vecnorm.venv.close)


def make_controller(spec: PolicySpec) -> Controller:
    """What acts for ``spec`` (see :class:`training.rollout.Controller`)."""
    if spec.kind == "ppo":
        return _ppo_controller(spec)
    assert spec.planner is not None
    return planner_controller(spec.planner)


def _close(controller: Any) -> None:
    close = getattr(controller, "close", None)
    if close is not None:
        close()


# ----------------------------------------------------------------------------------- episodes

#: The env and controller of the last setting a process ran (episodes of one setting reuse
#: them, in this process or in a worker).
_CACHE: dict[str, Any] = {}


def _setting_key(spec: PolicySpec, variant: str | None, params: Mapping[str, Any]) -> str:
    return json.dumps([spec.name, str(spec.run_dir), variant, dict(params)], default=str)


def release_cached() -> None:
    """Close the env and controller this process keeps for the last setting."""
    if _CACHE:
        _CACHE.pop("env").close()
        _close(_CACHE.pop("controller"))
        _CACHE.clear()


def _setting_env(spec: PolicySpec, variant: str | None, params: Mapping[str, Any]) -> Any:
    key = _setting_key(spec, variant, params)
    if _CACHE.get("key") != key:
        release_cached()
        env_kwargs = spec.config.get("env_kwargs") or {}
        env = make_env(spec.env_id, shield=variant, shield_params=params, env_kwargs=env_kwargs)
        env = wrap_residual(env, spec.config.get("residual"))
        _CACHE.update(key=key, env=env, controller=make_controller(spec))
    return _CACHE["env"], _CACHE["controller"]


def run_setting_episode(
    spec: PolicySpec, variant: str | None, params: Mapping[str, Any], seed: int, trace: bool
) -> tuple[Episode, Any]:
    """One episode of ``spec`` under one shield setting: the episode and the shield's
    statistics over it (None unshielded). A job of :func:`training.executor.run_jobs`."""
    env, controller = _setting_env(spec, variant, params)
    stats = shield_stats(env)
    if stats is not None:
        stats.reset()
    episode = run_episode(env, controller, seed, trace=trace)
    return episode, copy.deepcopy(stats)


def replay_command(
    spec: PolicySpec, variant: str | None, params: Mapping[str, Any], seed: int
) -> str:
    """The command line that reruns one episode of one setting."""
    parts = ["python", "-m", "training.evaluate", "--episodes", "1", "--seed", str(seed)]
    if spec.kind == "ppo":
        parts.append(str(spec.run_dir))
    else:
        parts += ["--planner", str(spec.planner), "--env", spec.env_id]
    parts += ["--shields", shield_label(variant), "--no-video"]
    for k, v in params.items():
        parts += ["--shield-param", f"{k}={v}"]
    return shlex.join(parts)


# ------------------------------------------------------------------------------------ settings


@dataclass
class SettingResult:
    """All episodes of one (policy, shield setting) and the metrics over them."""

    policy: str
    kind: str
    env_id: str
    trained_with: str
    shield: str
    shield_params: dict[str, Any]
    episodes: list[Episode]
    shield_stats: dict[str, Any] | None
    dt: float
    #: Per episode seed, the command line that reruns that episode.
    replays: dict[int, str] = field(default_factory=dict)

    def collided(self) -> list[tuple[Episode, str]]:
        """The episodes with a collision step, most collision steps first, each with the
        command that replays it."""
        hit = sorted((e for e in self.episodes if e.collisions > 0), key=lambda e: -e.collisions)
        return [(e, self.replays.get(e.seed, "")) for e in hit]

    def metrics(self) -> dict[str, Any]:
        """The row of the report (plain floats and ints; NaN where a metric does not apply)."""
        eps = self.episodes
        n = len(eps)
        steps = sum(e.length for e in eps)
        successes = [e for e in eps if e.success]
        shielded = self.shield != NO_SHIELD
        env_seconds = sum(e.env_seconds for e in eps)
        status = {s: sum(e.status.get(s, 0) for e in eps) for s in SHIELD_STATUSES}
        policy_ms = sum(e.compute_ms_mean * e.plans for e in eps)
        stats = self.shield_stats or {}
        nan = math.nan
        return {
            "policy": self.policy,
            "kind": self.kind,
            "env_id": self.env_id,
            "trained_with": self.trained_with,
            "shield": self.shield,
            "episodes": n,
            "steps": steps,
            "success_rate": len(successes) / n if n else nan,
            "return_mean": float(np.mean([e.ret for e in eps])) if n else nan,
            "return_std": float(np.std([e.ret for e in eps])) if n else nan,
            "length_mean": steps / n if n else nan,
            "time_to_goal_s": (
                float(np.mean([e.length for e in successes])) * self.dt if successes else nan
            ),
            "path_length_m": float(np.mean([e.path_length for e in eps])) if n else nan,
            "collision_episodes": sum(e.collisions > 0 for e in eps),
            "collisions": sum(e.collisions for e in eps),
            "cost_rate": sum(e.cost for e in eps) / steps if steps else nan,
            "min_distance": min(e.min_distance for e in eps) if n else nan,
            "min_distance_mean": float(np.mean([e.min_distance for e in eps])) if n else nan,
            "h_min": (min(e.h_min for e in eps) if shielded and n else nan),
            "intervention_rate": (
                sum(e.interventions for e in eps) / steps if shielded and steps else nan
            ),
            "fallbacks": status["fallback"] if shielded else nan,
            "relaxed": status["relaxed"] if shielded else nan,
            "braking": status["braking"] if shielded else nan,
            "backup": status["backup"] if shielded else nan,
            "unverified_steps": (sum(e.tally.unverified_steps for e in eps) if shielded else nan),
            "unverified_episodes": (
                sum(e.tally.unverified_steps > 0 for e in eps) if shielded else nan
            ),
            "n_active_mean": (
                sum(e.tally.n_active_sum for e in eps) / steps if shielded and steps else nan
            ),
            "filter_us_p50": float(stats.get("filter_us_p50", nan)),
            "filter_us_p99": float(stats.get("filter_us_p99", nan)),
            "env_steps_per_s": steps / env_seconds if env_seconds > 0 else nan,
            "policy_us": 1e3 * policy_ms / steps if steps else nan,
        }


def setting_jobs(
    spec: PolicySpec,
    shield: str | None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
    trace_episodes: int = 1,
) -> list[Job]:
    """The episodes of one setting as jobs of :func:`run_setting_episode`, seeds
    ``seed .. seed + episodes - 1``.

    Raises:
        ValueError: for ``episodes < 1`` or an unknown shield name.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    variant = check_shield(shield)
    params = dict(shield_params or {}) if variant is not None else {}
    return [
        Job(
            (spec, variant, params, seed + k, k < trace_episodes),
            seed=seed + k,
            replay=replay_command(spec, variant, params, seed + k),
            label=f"{spec.name} | shield {shield_label(variant)}",
        )
        for k in range(episodes)
    ]


def _setting_result(spec: PolicySpec, jobs: Sequence[Job], done: Sequence[Any]) -> SettingResult:
    _, variant, params, _, _ = jobs[0].args
    episodes = [episode for episode, _ in done]
    parts = [stats for _, stats in done if stats is not None]
    return SettingResult(
        policy=spec.name,
        kind=spec.kind,
        env_id=spec.env_id,
        trained_with=spec.trained_with,
        shield=shield_label(variant),
        shield_params=dict(params),
        episodes=episodes,
        shield_stats=dict(ShieldStats.combine(parts).summary()) if parts else None,
        dt=float(control_dt(spec.env_id)),
        replays={job.seed: job.replay for job in jobs},
    )


def _postfix(done: Sequence[Any]) -> dict[str, int]:
    return {
        "success": sum(e.success for e, _ in done),
        "collided": sum(e.collisions > 0 for e, _ in done),
    }


def run_settings(
    settings: Sequence[tuple[PolicySpec, list[Job]]],
    *,
    workers: int | None = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> tuple[list[SettingResult], Batch]:
    """Every setting's jobs in one batch (one progress bar); the results per setting, from the
    episodes that finished (a failure is reported, not counted; none are lost on Ctrl-C)."""
    jobs = [job for _, js in settings for job in js]
    try:
        batch = run_jobs(
            run_setting_episode,
            jobs,
            workers=workers,
            ray_address=ray_address,
            desc="evaluation",
            progress=progress,
            postfix=_postfix,
        )
    finally:
        release_cached()
    results = []
    start = 0
    for spec, js in settings:
        chunk = batch.results[start : start + len(js)]
        start += len(js)
        done = [r for r in chunk if r is not None and not isinstance(r, JobFailure)]
        if done:
            results.append(_setting_result(spec, js, done))
    return results, batch


def evaluate_setting(
    spec: PolicySpec,
    shield: str | None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
    trace_episodes: int = 1,
    progress: bool = True,
    workers: int | None = 1,
    ray_address: str | None = None,
) -> SettingResult:
    """Run ``episodes`` episodes of ``spec`` with seeds ``seed, seed + 1, ...``.

    Args:
        spec: The policy.
        shield: None / ``"none"`` or a shield variant.
        episodes: Number of episodes (>= 1).
        seed: Seed of the first episode.
        shield_params: Shield parameters (only with a shield).
        trace_episodes: Keep the time series of this many first episodes (for the plots).
        progress: Show a progress bar.
        workers, ray_address: Where the episodes run (:func:`training.executor.run_jobs`).

    Returns:
        The episodes and the shield's statistics over all of them.

    Raises:
        RuntimeError: when an episode failed (naming its seed and replay command).
        KeyboardInterrupt: on Ctrl-C.
    """
    jobs = setting_jobs(spec, shield, episodes, seed, shield_params, trace_episodes)
    results, batch = run_settings(
        [(spec, jobs)], workers=workers, ray_address=ray_address, progress=progress
    )
    if batch.interrupted:
        raise KeyboardInterrupt
    batch.raise_failures()
    return results[0]


# --------------------------------------------------------------------------------------- video


def record_video(
    spec: PolicySpec,
    shields: Sequence[str | None],
    path: str | Path,
    seed: int = 0,
    shield_params: Mapping[str, Any] | None = None,
    width: int = 320,
    height: int = 320,
    camera: str = "track",
    stride: int = 2,
) -> Path:
    """One episode per shield setting, rendered side by side (labelled), as mp4 (gif fallback).

    Returns:
        The path written (``.mp4``, or ``.gif`` when the mp4 writer is unavailable).
    """
    import imageio.v2 as imageio

    columns: list[list[np.ndarray]] = []
    labels = []
    for shield in shields:
        variant = check_shield(shield)
        env = make_env(
            spec.env_id,
            shield=variant,
            shield_params=dict(shield_params or {}) if variant else None,
            env_kwargs={
                **(spec.config.get("env_kwargs") or {}),
                "width": width,
                "height": height,
                "camera_name": camera,
            },
            render_mode="rgb_array",
        )
        env = wrap_residual(env, spec.config.get("residual"))
        controller = make_controller(spec)
        frames: list[np.ndarray] = []
        try:
            result = run_episode(env, controller, seed, frames=frames, frame_stride=stride)
        finally:
            _close(controller)
            env.close()
        columns.append(frames)
        outcome = "goal" if result.success else "no goal"
        labels.append(
            f"shield {shield_label(variant)}: {outcome}, {result.collisions} collision steps"
        )
    n = max(len(c) for c in columns)
    video = []
    for k in range(n):
        tiles = [
            _label(c[min(k, len(c) - 1)], text) for c, text in zip(columns, labels, strict=True)
        ]
        video.append(np.concatenate(tiles, axis=1))
    fps = max(1, round(1.0 / (stride * control_dt(spec.env_id))))
    out = Path(path).with_suffix(".mp4")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        imageio.mimwrite(out, video, fps=fps, codec="libx264", quality=7, macro_block_size=16)
        return out
    except Exception:  # any writer failure falls back to a gif
        gif = out.with_suffix(".gif")
        imageio.mimwrite(gif, video, duration=1.0 / fps, loop=0)
        return gif


@functools.cache
def control_dt(env_id: str) -> float:
    """The control period of a registered id (s)."""
    env = make_env(env_id)
    try:
        return float(env.unwrapped.control_dt)
    finally:
        env.close()


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    """The frame with ``text`` written on a dark band at the top."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, image.width, 16), fill=(20, 20, 20))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


# ------------------------------------------------------------------------------------ evaluate


def evaluate(
    specs: Sequence[PolicySpec],
    shields: Sequence[str | None] = (None, "rdcbf"),
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    out_dir: str | Path = "reports/eval",
    shield_params: Mapping[str, Any] | None = None,
    video: bool = True,
    video_policy: int = 0,
    progress: bool = True,
    command: Sequence[str] | None = None,
    camera: str = "track",
    workers: int | None = 1,
    ray_address: str | None = None,
) -> tuple[list[SettingResult], Path]:
    """Evaluate every policy under every shield setting and write the report folder.

    Args:
        specs: Policies (runs and planners).
        shields: Shield settings (``None``/``"none"`` and variants).
        episodes: Episodes per (policy, setting), seeds ``seed .. seed + episodes - 1``.
        seed: First seed.
        out_dir: Report folder.
        shield_params: Shield parameters; a PPO run trained with a shield uses its own
            ``shield_params`` updated with these.
        video: Record the video of ``specs[video_policy]`` (first and last shield setting).
        video_policy: Index of the policy in the video.
        camera: The video's camera (``track`` follows the base, ``overview`` is fixed).
        progress: Progress bars.
        command: The command line, for the report.
        workers, ray_address: Where the episodes run (:func:`training.executor.run_jobs`).

    Returns:
        The results and the path of ``report.md`` (written also after Ctrl-C, with the
        episodes finished by then; the KeyboardInterrupt is raised after it).
    """
    from training import report

    if not specs:
        raise ValueError("nothing to evaluate: give at least one run folder or --planner")
    variants = [check_shield(s) for s in shields]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    settings = []
    for spec in specs:
        params = {**(spec.config.get("shield_params") or {}), **(shield_params or {})}
        for variant in variants:
            settings.append((spec, setting_jobs(spec, variant, episodes, seed, params)))
    results, batch = run_settings(
        settings, workers=workers, ray_address=ray_address, progress=progress
    )
    if batch.interrupted or batch.failures:
        video = False
    video_path = None
    video_spec = specs[min(video_policy, len(specs) - 1)]
    chosen = [variants[0], variants[-1]] if len(variants) > 1 else list(variants)
    if video:
        params = {**(video_spec.config.get("shield_params") or {}), **(shield_params or {})}
        video_path = record_video(
            video_spec, chosen, out / "episodes", seed=seed, shield_params=params, camera=camera
        )
    wall = time.perf_counter() - start
    meta = {
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "shields": [shield_label(v) for v in variants],
        "shield_params": dict(shield_params or {}),
        "runs": [str(s.run_dir) for s in specs if s.run_dir is not None],
        "video": video_path.name if video_path else None,
        "video_policy": video_spec.name,
        "video_shields": [shield_label(v) for v in chosen],
        "wall_seconds": wall,
        "machine": machine_info(),
        "command": list(command) if command else None,
        "workers": workers,
        "ray_address": ray_address,
        "status": "interrupted (Ctrl-C)" if batch.interrupted else "complete",
        "failures": [f.describe() for f in batch.failures],
    }
    report_path = report.write_report(results, specs, out, meta)
    if batch.interrupted:
        print(f"\ninterrupted; partial results of {len(batch.done)} episodes in {out}/")
        raise KeyboardInterrupt
    return results, report_path


# ----------------------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog="python -m training.evaluate",
        description="Evaluate runs and planners with and without the safety shield.",
    )
    p.add_argument("runs", nargs="*", help="training run folders")
    p.add_argument(
        "--planner", action="append", default=[], choices=sorted(PLANNERS), help="add a planner"
    )
    p.add_argument("--env", default=None, help=f"env id of the planners (default {DEFAULT_ENV})")
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES)
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument(
        "--shields",
        default="none,rdcbf",
        help="comma-separated shield settings (none, cbf, dcbf, r1cbf, r2cbf, rdcbf)",
    )
    p.add_argument("--shield-param", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default="reports/eval", help="report folder")
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--camera", default="track", help="video camera: track (follows) or overview")
    p.add_argument("--no-progress", action="store_true")
    add_executor_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> Path:
    """Parse the command line, evaluate, print the table and the report's path."""
    import sys

    from training import report

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        shields = [s.strip() for s in args.shields.split(",") if s.strip()]
        for s in shields:
            check_shield(s)
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        check_workers(args.workers)
        specs = [load_run(r) for r in args.runs]
        planner_env = args.env or (specs[0].env_id if specs else DEFAULT_ENV)
        specs += [planner_spec(p, planner_env) for p in args.planner]
        if not specs:
            raise ValueError("nothing to evaluate: give run folders and/or --planner goal")
        params = dict(parse_assignment(a) for a in args.shield_param)
        for spec in specs:  # bad shield parameters fail here, with the shield's message
            for s in shields:
                variant = check_shield(s)
                if variant is not None:
                    merged = {**(spec.config.get("shield_params") or {}), **params}
                    make_env(spec.env_id, variant, merged, spec.config.get("env_kwargs")).close()
    except (ValueError, FileNotFoundError) as err:
        parser.error(str(err))
    command = [
        sys.executable,
        "-m",
        "training.evaluate",
        *(argv if argv is not None else sys.argv[1:]),
    ]
    try:
        results, path = _run(args, specs, shields, params, command)
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    print(report.markdown_table([r.metrics() for r in results]))
    print(f"\nreport: {path}")
    return path


def _run(args: argparse.Namespace, specs, shields, params, command):
    return evaluate(
        specs,
        shields,
        args.episodes,
        args.seed,
        args.out,
        params,
        video=not args.no_video,
        progress=not args.no_progress,
        command=command,
        camera=args.camera,
        workers=default_workers() if args.workers is None else args.workers,
        ray_address=args.ray_address,
    )


if __name__ == "__main__":
    main()
