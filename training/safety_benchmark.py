"""Safety benchmark: generated scenarios per difficulty tier × shield variants × nominal planner.

::

    python -m training.safety_benchmark --tiers easy hard --scenarios 100 \\
        --variants none rdcbf:feasibility=none rdcbf --workers 2 --out reports/safety

Scenario ``seed`` of tier ``T`` is ``safe_env.generator.generate_scenario(seed, T, family)``
for ``seed`` in ``--seed-offset .. --seed-offset + --scenarios - 1`` (with ``--families``, every
listed family for every seed; else the generator picks the family). Every variant drives the
same scenarios, reset with the same seed, the nominal planner (``--planner``, a name of
:data:`training.evaluate.PLANNERS`) proposing the commands; episodes run through
:func:`training.evaluate.run_episode`.

**Variant labels**: ``none`` (no shield) or a shield name (``cbf``, ``dcbf``, ``r1cbf``,
``r2cbf``, ``rdcbf``) optionally followed by ``:key=value,key=value`` shield parameters (keys
of ``safe_env._rdcbf.FilterParams.field_names()``; values read as bool, int, float or str):
``rdcbf:gamma=20``, ``rdcbf:feasibility=none`` (the paper's filter), ``rdcbf`` (the default).

**Episode record** (``episodes.csv``, one row per (tier, seed, family, variant, planner), in
that order): ``tier``, ``family``, ``seed`` (scenario and reset seed), ``variant``,
``planner``, ``scenario`` (its name), ``shielded``, ``success`` (``info["is_success"]``),
``collided`` (a step with ``info["cost"] > 0``), ``collision_steps``, ``timed_out``
(truncated without success), ``steps``, ``min_distance`` (smallest ``info["min_distance"]``,
m), ``h_min`` (smallest ``info["h_min"]``; NaN unshielded), ``infeasible_steps``
(``info["shield_qp_infeasible"]`` when the shield reports it, else status ``relaxed`` or
``braking``), ``backup_steps`` (status ``backup``), ``unverified_steps`` (steps whose command
no escape was verified for, ``training.tally.UNVERIFIED_BACKUPS``), ``dogleg_steps`` (steps
whose command was a verified two-leg escape, ``info["shield_backup"]`` ``dogleg``),
``status_<name>`` (steps per
``shield_status``), ``filter_us_p50`` / ``filter_us_p99`` / ``filter_us_max`` (the shield's
wall-clock statistics of the episode, seen from Python: the median, the 99th percentile and the
slowest step, which may include a pause of the interpreter's) and ``core_us_max`` (the slowest
core step, timed inside the binding), ``error`` (empty, or the exception of a failed episode)
and ``replay`` (the command that reruns the episode). Everything but the four timing fields is
deterministic: any ``--workers`` gives the same records.

**Cell** (``cells.csv``, one row per tier × variant × planner): ``episodes``, ``failed``,
``collided`` with ``collided_rate`` and its Wilson 95 % interval ``collided_lo`` /
``collided_hi``, ``collision_steps``, ``success`` / ``success_rate``, ``safe_success`` /
``safe_success_rate`` (every goal reached and no collision), ``timeouts`` /
``timeout_rate``, ``steps``, ``shielded_steps``, ``infeasible_steps`` / ``infeasible_rate``
and ``backup_steps`` / ``backup_rate`` (per shielded step), ``unverified_steps`` /
``unverified_rate`` (per shielded step) with ``unverified_episodes`` (episodes with such a
step; NaN when a merged run predates the field), ``dogleg_steps`` (NaN likewise),
``status_<name>`` totals,
``min_distance`` (smallest of all episodes) and ``min_distance_median``, ``h_min`` and
``h_min_median``, ``filter_us_p50`` / ``filter_us_p99`` (medians of the episodes' values) and
``filter_us_max`` and ``core_us_max`` (the slowest step of any episode that recorded it: the
rare steps where no escape verifies search the most; runs from before the fields have none).

**Paired** (``paired.csv``, one row per tier × planner × variant other than the first one
listed, the reference): the same scenarios' success and collision compared pair by pair
(:func:`paired_comparison`): counts, the discordant pairs each way, the difference of rates with
a 95 % interval, and the exact McNemar p-value. Two variants differing by an episode or two in
500 are told apart from chance by it.

Output folder (``--out``, default ``reports/safety_<stamp>``): ``report.md`` (command, machine,
one table per tier, the paired comparison, the worst episodes with their replay commands,
failures), ``episodes.csv``, ``cells.csv``, ``paired.csv``, ``results.json`` (NaN/inf as null),
``collision_rate.png`` and ``episodes.jsonl`` (appended as episodes finish). Ctrl-C or a
crash writes every file from the episodes already finished.

``python -m training.safety_benchmark --replay TIER SEED VARIANT [--family F] [--video x.mp4]
[--detail FIRST:LAST]``
reruns one episode, prints its per-step summary (shield statuses and what the backup check did,
collisions), with ``--detail`` every step of a window (the closest pair, the base's position
and commands), and optionally renders it (``MUJOCO_GL=osmesa`` unless set).

``python -m training.safety_benchmark --merge DIR [DIR ...] --out OUT`` writes one report from
finished report folders (:func:`merge_runs`): a rerun of one variant after a change replaces
that variant's episodes of the earlier run, the other variants' kept, and the paired
comparison is made against them.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import os
import re
import shlex
import sys
import time
import traceback
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from tqdm.auto import tqdm

from training.common import (
    APPROACH_ID,
    NO_SHIELD,
    SHIELD_STATUSES,
    check_shield,
    machine_info,
    make_env,
    shield_summary,
)
from training.evaluate import planner_spec, record_video
from training.executor import (
    Job,
    JobFailure,
    add_executor_arguments,
    check_workers,
    default_workers,
    iter_jobs,
)
from training.report import format_value
from training.rollout import (
    PLANNERS,
    finite_or_null,
    markdown_table,
    planner_controller,
    run_episode,
)
from training.tally import is_infeasible

__all__ = [
    "DEFAULT_VARIANTS",
    "EpisodeTask",
    "StepRecorder",
    "Variant",
    "aggregate",
    "build_tasks",
    "load_generator",
    "main",
    "mcnemar_p",
    "paired_comparison",
    "paired_difference",
    "parse_value",
    "parse_variant",
    "replay_command",
    "run_benchmark",
    "run_task",
    "wilson_interval",
    "worst_episodes",
]

ENV_ID = APPROACH_ID
DEFAULT_TIERS = ("easy", "hard")
DEFAULT_SCENARIOS = 20
DEFAULT_VARIANTS = ("none", "rdcbf:feasibility=none", "rdcbf")
#: Statuses with a column of their own (others seen get one too).
STATUS_NAMES: tuple[str, ...] = SHIELD_STATUSES
WORST_EPISODES = 10
#: Fields whose values are wall-clock measurements (not reproducible across runs).
TIMING_FIELDS = ("filter_us_p50", "filter_us_p99", "filter_us_max", "core_us_max")
EPISODE_FIELDS: tuple[str, ...] = (
    "tier",
    "family",
    "seed",
    "variant",
    "planner",
    "scenario",
    "shielded",
    "success",
    "collided",
    "collision_steps",
    "timed_out",
    "steps",
    "min_distance",
    "h_min",
    "infeasible_steps",
    "backup_steps",
    "unverified_steps",
    "dogleg_steps",
    *(f"status_{s}" for s in STATUS_NAMES),
    *TIMING_FIELDS,
    "error",
    "replay",
)
MODULE = "training.safety_benchmark"


# ------------------------------------------------------------------------------------ variants


@dataclass(frozen=True)
class Variant:
    """A shield variant label, parsed: ``shield`` None means no shield."""

    label: str
    shield: str | None
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def shield_params(self) -> dict[str, Any]:
        return dict(self.params)


def parse_value(text: str) -> bool | int | float | str:
    """``"true"``/``"false"`` -> bool, then int, then float, else the stripped string."""
    s = text.strip()
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    for kind in (int, float):
        try:
            return kind(s)
        except ValueError:
            continue
    return s


def filter_param_names() -> list[str]:
    """The shield parameters a label may set (FilterParams' fields but ``variant``)."""
    from safe_env import _rdcbf

    return [n for n in _rdcbf.FilterParams.field_names() if n != "variant"]


def parse_variant(label: str) -> Variant:
    """Parse a variant label (see the module docstring).

    Raises:
        ValueError: naming the label, for an unknown shield, a malformed ``key=value``, an
            unknown or repeated key, or a value the filter rejects.
    """
    from safe_env.filter import make_params

    text = str(label).strip()
    name, sep, rest = text.partition(":")
    try:
        shield = check_shield(name.strip())
    except ValueError as err:
        raise ValueError(f"variant {label!r}: {err}") from None
    if shield is None:
        if sep:
            raise ValueError(f"variant {label!r}: {NO_SHIELD!r} (no shield) takes no parameters")
        return Variant(NO_SHIELD, None)
    if not sep:
        return Variant(shield, shield)
    if not rest.strip():
        raise ValueError(f"variant {label!r}: no parameters after ':' (e.g. {shield}:gamma=20)")
    valid = filter_param_names()
    params: dict[str, Any] = {}
    raw_items = []
    for item in rest.split(","):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or not key or not raw.strip():
            raise ValueError(f"variant {label!r}: expected key=value, got {item.strip()!r}")
        if key not in valid:
            raise ValueError(
                f"variant {label!r}: unknown shield parameter {key!r}; valid: " + ", ".join(valid)
            )
        if key in params:
            raise ValueError(f"variant {label!r}: parameter {key!r} given twice")
        params[key] = parse_value(raw)
        raw_items.append(f"{key}={raw.strip()}")
    try:
        make_params(shield, params).validate()
    except (TypeError, ValueError) as err:
        raise ValueError(f"variant {label!r}: {err}") from None
    return Variant(f"{shield}:{','.join(raw_items)}", shield, tuple(params.items()))


def parse_variants(labels: Sequence[str]) -> list[Variant]:
    """Every label parsed (errors name the bad one); duplicates are rejected."""
    variants = [parse_variant(label) for label in labels]
    seen: set[str] = set()
    for v in variants:
        if v.label in seen:
            raise ValueError(f"variant {v.label!r} is listed twice")
        seen.add(v.label)
    if not variants:
        raise ValueError("no variants given")
    return variants


# -------------------------------------------------------------------------------- generator


def load_generator() -> tuple[Callable[..., dict[str, Any]], tuple[str, ...], tuple[str, ...]]:
    """``(generate_scenario, DIFFICULTIES, FAMILIES)`` of :mod:`safe_env.generator` (the one
    place the benchmark takes them from, so a test can stand in for the generator)."""
    from safe_env import generator

    return (
        generator.generate_scenario,
        tuple(generator.DIFFICULTIES),
        tuple(generator.FAMILIES),
    )


# ------------------------------------------------------------------------------------ episodes


@dataclass(frozen=True)
class EpisodeTask:
    """One episode: scenario ``(tier, seed, family)`` under ``variant`` with ``planner``."""

    index: int
    tier: str
    seed: int
    variant: Variant
    planner: str = "goal"
    family: str | None = None
    max_steps: int | None = None
    #: The scenarios' ``obstacle_speed`` (``generate_scenario``'s stress test; 1: the tiers).
    obstacle_speed: float = 1.0


def scenario_of(
    task: EpisodeTask, generate: Callable[..., dict[str, Any]] | None = None
) -> dict[str, Any]:
    """``task``'s generated scenario (``generate`` defaults to the generator's)."""
    gen = generate if generate is not None else load_generator()[0]
    extra = {} if task.obstacle_speed == 1.0 else {"obstacle_speed": task.obstacle_speed}
    return gen(task.seed, difficulty=task.tier, family=task.family, **extra)


def parse_scenario_set(text: str) -> tuple[tuple[str, ...], bool | int | float | str]:
    """``"a.b=VALUE"`` (``--scenario-set``) -> ``(("a", "b"), value)``, the value read by
    :func:`parse_value`."""
    key, sep, value = text.partition("=")
    path = tuple(part.strip() for part in key.split("."))
    if not sep or not value.strip() or not all(path):
        raise ValueError(f"--scenario-set takes KEY.SUBKEY=VALUE, got {text!r}")
    return path, parse_value(value)


def apply_scenario_sets(
    scenario: Mapping[str, Any], sets: Sequence[tuple[tuple[str, ...], Any]]
) -> dict[str, Any]:
    """A copy of ``scenario`` with each ``(path, value)`` of ``sets`` written at its nested
    key, which must exist (a what-if replay: the velocities told exactly with
    ``velocity_measurement.scale=1``, no disturbance with ``disturbance.amplitude=0``). A number
    given for a list of numbers sets every entry. The result is checked by the scenario schema
    (``safe_env.scenario.parse_scenario``), whose errors name the field and what it takes."""
    from safe_env.scenario import parse_scenario

    def number(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool)

    out = copy.deepcopy(dict(scenario))
    for path, value in sets:
        node: Any = out
        for depth, key in enumerate(path):
            if not isinstance(node, dict) or key not in node:
                where = ".".join(path[:depth]) or "the scenario"
                keys = sorted(node) if isinstance(node, dict) else []
                raise ValueError(
                    f"--scenario-set {'.'.join(path)}: {where} has no key {key!r}"
                    + (f" (its keys: {keys})" if keys else "")
                )
            if depth < len(path) - 1:
                node = node[key]
        old = node[path[-1]]
        if isinstance(old, list) and number(value) and all(number(x) for x in old):
            node[path[-1]] = [float(value)] * len(old)
        else:
            node[path[-1]] = value
    try:
        parse_scenario(out)
    except ValueError as err:
        raise ValueError(f"--scenario-set: {err}") from None
    return out


def _with_scenario_sets(
    generate: Callable[..., dict[str, Any]], sets: Sequence[tuple[tuple[str, ...], Any]]
) -> Callable[..., dict[str, Any]]:
    """``generate`` followed by :func:`apply_scenario_sets` (the replay and its video then see
    the same changed scenario)."""

    def changed(*args: Any, **kwargs: Any) -> dict[str, Any]:
        return apply_scenario_sets(generate(*args, **kwargs), sets)

    return changed


def replay_command(task: EpisodeTask, video: str | None = None) -> str:
    """The command line that reruns ``task`` alone."""
    parts = ["python", "-m", MODULE, "--replay", task.tier, str(task.seed), task.variant.label]
    if task.family is not None:
        parts += ["--family", task.family]
    if task.planner != "goal":
        parts += ["--planner", task.planner]
    if task.max_steps is not None:
        parts += ["--max-steps", str(task.max_steps)]
    if task.obstacle_speed != 1.0:
        parts += ["--obstacle-speed", f"{task.obstacle_speed:g}"]
    if video is not None:
        parts += ["--video", video]
    return shlex.join(parts)


class StepRecorder(gymnasium.Wrapper):
    """Logs every step for :func:`replay` (``status``, ``backup``, ``collided``,
    ``infeasible``, ``h_min``, ``min_distance``, ``pair``: the closest robot-obstacle pair
    MuJoCo found, ``base``: the base's x, y after the step, ``u_nom`` / ``u_safe``: the base
    part of the commands); the episode's totals come from
    :func:`training.rollout.run_episode`. At the step numbers (from 1) in ``explain`` it also
    keeps ``escapes``: the shield's ``explain_escapes`` of the action, before the step."""

    def __init__(self, env: gymnasium.Env, explain: Collection[int] = ()) -> None:
        super().__init__(env)
        self.steps: list[dict[str, Any]] = []
        self.explain = frozenset(explain)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self.steps = []
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        escapes = None
        if len(self.steps) + 1 in self.explain:
            escapes = self.env.get_wrapper_attr("explain_escapes")(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        pair = info.get("closest_pair")
        q, _ = self.env.unwrapped.robot_state()
        self.steps.append(
            {
                "status": str(info.get("shield_status", "-")),
                "backup": str(info.get("shield_backup", "-")),
                "collided": float(info.get("cost", 0.0)) > 0.0,
                "infeasible": is_infeasible(info),
                "h_min": float(info.get("h_min", math.nan)),
                "min_distance": float(info.get("min_distance", math.nan)),
                "pair": "/".join(str(p) for p in pair) if pair else "",
                "base": (float(q[0]), float(q[1])),
                "u_nom": _base_part(info.get("u_nom")),
                "u_safe": _base_part(info.get("u_safe")),
            }
        )
        if escapes is not None:
            self.steps[-1]["escapes"] = escapes
        return obs, reward, terminated, truncated, info


def _base_part(u: Any) -> tuple[float, float] | None:
    """The base's (x, y) part of a velocity command, None without one (unshielded)."""
    return None if u is None else (float(u[0]), float(u[1]))


def _base_record(task: EpisodeTask) -> dict[str, Any]:
    return {
        "tier": task.tier,
        "family": task.family or "",
        "seed": task.seed,
        "variant": task.variant.label,
        "planner": task.planner,
        "scenario": "",
        "error": "",
        "replay": replay_command(task),
    }


def run_scenario(
    task: EpisodeTask,
    scenario: Mapping[str, Any],
    keep_steps: bool = False,
    explain: Collection[int] = (),
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Run ``task`` on its generated ``scenario``; returns its record and (``keep_steps``) the
    per-step log, with the shield's escapes at the step numbers in ``explain``
    (:class:`StepRecorder`)."""
    steps_cap = int(scenario["max_episode_steps"])
    if task.max_steps is not None:
        steps_cap = min(steps_cap, int(task.max_steps))
    env_kwargs = {"scenario": dict(scenario), "max_episode_steps": steps_cap}
    variant = task.variant
    env = make_env(ENV_ID, variant.shield, variant.shield_params or None, env_kwargs)
    if keep_steps:
        env = StepRecorder(env, explain)
    try:
        result = run_episode(env, planner_controller(task.planner), task.seed)
        stats = shield_summary(env) or {}
    finally:
        env.close()
    shielded = variant.shield is not None
    record = _base_record(task)
    record.update(
        family=str(scenario.get("family") or task.family or _family_of(task, scenario)),
        scenario=str(scenario.get("name", "")),
        shielded=shielded,
        success=bool(result.success),
        collided=result.collided,
        collision_steps=int(result.tally.collision_steps),
        timed_out=result.timed_out,
        steps=int(result.length),
        min_distance=float(result.min_distance),
        h_min=float(result.h_min) if shielded else math.nan,
        infeasible_steps=int(result.tally.infeasible_steps),
        backup_steps=int(result.status.get("backup", 0)),
        unverified_steps=int(result.tally.unverified_steps),
        dogleg_steps=int(result.tally.dogleg_steps),
    )
    for name in (*STATUS_NAMES, *sorted(set(result.status) - set(STATUS_NAMES))):
        record[f"status_{name}"] = int(result.status.get(name, 0))
    # The timing fields are the shield statistics' keys of the same names.
    for key in TIMING_FIELDS:
        record[key] = float(stats.get(key, math.nan))
    return record, env.steps if keep_steps else []


def _family_of(task: EpisodeTask, scenario: Mapping[str, Any]) -> str:
    """The family the generator chose, from its names ``gen-<difficulty>-<family>-<seed>``
    ("" for other names)."""
    name = str(scenario.get("name", ""))
    match = re.fullmatch(rf"gen-{re.escape(task.tier)}-(.+)-{task.seed}(?:-x[^-]+)?", name)
    return match[1] if match else ""


def run_task(
    task: EpisodeTask, generate: Callable[..., dict[str, Any]] | None = None
) -> dict[str, Any]:
    """The record of one episode (a failure record, with ``error`` and ``traceback``, when
    anything raises). ``generate`` defaults to ``safe_env.generator.generate_scenario``."""
    try:
        record, _ = run_scenario(task, scenario_of(task, generate))
        return record
    except Exception as err:
        return _failure_record(task, err)


def _failure_record(task: EpisodeTask, err: BaseException) -> dict[str, Any]:
    record = _base_record(task)
    record["error"] = f"{type(err).__name__}: {err}".replace("\n", " ")
    record["traceback"] = "".join(traceback.format_exception(err))
    return record


def build_tasks(
    tiers: Sequence[str],
    scenarios: int,
    variants: Sequence[Variant],
    planners: Sequence[str] = ("goal",),
    families: Sequence[str] | None = None,
    seed_offset: int = 0,
    max_steps: int | None = None,
    obstacle_speed: float = 1.0,
    seeds: Sequence[int] | None = None,
) -> list[EpisodeTask]:
    """Every episode, in the order of the results: tier, seed, family, variant, planner.

    The seeds are ``seed_offset`` to ``seed_offset + scenarios - 1``, or ``seeds`` when given
    (then ``scenarios`` and ``seed_offset`` are not used): a rerun of chosen scenes, the ones
    a change can affect, say.
    """
    tasks: list[EpisodeTask] = []
    chosen = list(seeds) if seeds is not None else range(seed_offset, seed_offset + scenarios)
    for tier in tiers:
        for seed in chosen:
            for family in families or [None]:
                for variant in variants:
                    for planner in planners:
                        tasks.append(
                            EpisodeTask(
                                len(tasks),
                                tier,
                                seed,
                                variant,
                                planner,
                                family,
                                max_steps,
                                obstacle_speed,
                            )
                        )
    return tasks


def _iter_results(
    tasks: Sequence[EpisodeTask],
    workers: int | None,
    generate: Callable[..., dict[str, Any]] | None,
    ray_address: str | None = None,
) -> Iterator[tuple[EpisodeTask, dict[str, Any]]]:
    """``(task, record)`` as episodes finish (:func:`training.executor.iter_jobs`: in order
    with one worker, else in a process pool or on Ray; a worker that dies fails its episodes,
    reported, not dropped)."""
    jobs = [Job((task, generate), seed=task.seed, replay=replay_command(task)) for task in tasks]
    for index, result in iter_jobs(run_task, jobs, workers=workers, ray_address=ray_address):
        task = tasks[index]
        if isinstance(result, JobFailure):
            record = _base_record(task)
            record["error"] = result.error
            record["traceback"] = result.traceback
            result = record
        yield task, result


# --------------------------------------------------------------------------------- statistics


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % for z = 1.96);
    ``(nan, nan)`` for ``n = 0``.

    Raises:
        ValueError: unless ``0 <= k <= n``.
    """
    if n == 0:
        return math.nan, math.nan
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    denom = 1.0 + z2 / n
    center = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    lo = 0.0 if k == 0 else max(0.0, center - half)
    hi = 1.0 if k == n else min(1.0, center + half)
    return lo, hi


def _values(records: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    v = np.asarray([float(r.get(key, math.nan)) for r in records], dtype=float)
    return v[~np.isnan(v)]


def _counts(records: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    """Every record's count ``key``; all NaN when some record lacks it (a run from before the
    field was recorded, merged with ``--merge``, says nothing about it)."""
    if any(r.get(key) in (None, "") for r in records):
        return np.full(len(records), math.nan)
    return np.asarray([float(r[key]) for r in records], dtype=float)


def _min(records: Sequence[Mapping[str, Any]], key: str) -> float:
    v = _values(records, key)
    return float(v.min()) if v.size else math.nan


def _max(records: Sequence[Mapping[str, Any]], key: str) -> float:
    v = _values(records, key)
    return float(v.max()) if v.size else math.nan


def _median(records: Sequence[Mapping[str, Any]], key: str) -> float:
    v = _values(records, key)
    return float(np.median(v)) if v.size else math.nan


def _rate(k: float, n: float) -> float:
    return k / n if n else math.nan


def cell(
    tier: str, variant: str, planner: str, records: Sequence[Mapping[str, Any]], failed: int = 0
) -> dict[str, Any]:
    """The metrics of one tier × variant × planner over its (successful) episode records."""
    n = len(records)
    collided = sum(bool(r["collided"]) for r in records)
    lo, hi = wilson_interval(collided, n)
    steps = sum(int(r["steps"]) for r in records)
    shielded_steps = sum(int(r["steps"]) for r in records if r["shielded"])
    infeasible = sum(int(r["infeasible_steps"]) for r in records)
    backup = sum(int(r["backup_steps"]) for r in records)
    unverified = _counts(records, "unverified_steps")
    known = not np.isnan(unverified).any()
    success = sum(bool(r["success"]) for r in records)
    safe_success = sum(bool(r["success"]) and not bool(r["collided"]) for r in records)
    timeouts = sum(bool(r["timed_out"]) for r in records)
    statuses = [*STATUS_NAMES]
    for r in records:
        statuses += [k[7:] for k in r if k.startswith("status_") and k[7:] not in statuses]
    row: dict[str, Any] = {
        "tier": tier,
        "variant": variant,
        "planner": planner,
        "episodes": n,
        "failed": failed,
        "collided": collided,
        "collided_rate": _rate(collided, n),
        "collided_lo": lo,
        "collided_hi": hi,
        "collision_steps": sum(int(r["collision_steps"]) for r in records),
        "success": success,
        "success_rate": _rate(success, n),
        "safe_success": safe_success,
        "safe_success_rate": _rate(safe_success, n),
        "timeouts": timeouts,
        "timeout_rate": _rate(timeouts, n),
        "steps": steps,
        "shielded_steps": shielded_steps,
        "infeasible_steps": infeasible,
        "infeasible_rate": _rate(infeasible, shielded_steps),
        "backup_steps": backup,
        "backup_rate": _rate(backup, shielded_steps),
        "unverified_steps": float(unverified.sum()),
        "unverified_rate": _rate(float(unverified.sum()), shielded_steps),
        "unverified_episodes": float((unverified > 0).sum()) if known else math.nan,
        "dogleg_steps": float(_counts(records, "dogleg_steps").sum()),
    }
    for s in statuses:
        row[f"status_{s}"] = sum(int(r.get(f"status_{s}", 0)) for r in records)
    row.update(
        min_distance=_min(records, "min_distance"),
        min_distance_median=_median(records, "min_distance"),
        h_min=_min(records, "h_min"),
        h_min_median=_median(records, "h_min"),
        filter_us_p50=_median(records, "filter_us_p50"),
        filter_us_p99=_median(records, "filter_us_p99"),
        filter_us_max=_max(records, "filter_us_max"),
        core_us_max=_max(records, "core_us_max"),
    )
    return row


def aggregate(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One :func:`cell` per (tier, variant, planner), in the order they first appear; failed
    episodes (``error`` set) are counted in ``failed``, not in the statistics."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    failed: dict[tuple[str, str, str], int] = {}
    for r in records:
        key = (str(r["tier"]), str(r["variant"]), str(r["planner"]))
        groups.setdefault(key, [])
        failed.setdefault(key, 0)
        if r.get("error"):
            failed[key] += 1
        else:
            groups[key].append(r)
    return [cell(*key, rs, failed[key]) for key, rs in groups.items()]


def mcnemar_p(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value of ``b`` and ``c`` discordant pairs: the probability,
    under "either outcome of a discordant pair is equally likely", of a split at least as
    uneven as ``b : c`` (a two-sided binomial test of ``min(b, c)`` in ``b + c`` at 1/2);
    1 when there is no discordant pair.

    Raises:
        ValueError: when a count is negative.
    """
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired_difference(b: int, c: int, n: int, z: float = 1.96) -> tuple[float, float, float]:
    """The paired difference of two rates over the same ``n`` items, ``(c - b) / n``, with its
    asymptotic 95 % interval (Wald, the paired variance ``(b + c - (c - b)^2 / n) / n^2``):
    ``b`` items only the reference had, ``c`` only the other. NaNs for ``n = 0``."""
    if n == 0:
        return math.nan, math.nan, math.nan
    d = (c - b) / n
    half = z * math.sqrt(max(0.0, b + c - (c - b) ** 2 / n)) / n
    return d, d - half, d + half


#: The outcomes :func:`paired_comparison` pairs.
PAIRED_OUTCOMES = ("success", "collided")


def _scenario_key(record: Mapping[str, Any]) -> tuple[str, str, int, str]:
    """What identifies one scenario and nominal within a run: tier, planner, seed, family (a
    run has one obstacle-speed factor)."""
    return (
        str(record["tier"]),
        str(record["planner"]),
        int(record["seed"]),
        str(record.get("family") or ""),
    )


def paired_comparison(
    records: Sequence[Mapping[str, Any]], reference: str | None = None
) -> list[dict[str, Any]]:
    """Every variant against ``reference`` (default: the first variant of ``records``) on the
    scenarios both ran (same tier, planner, seed and family), per tier and planner.

    Per outcome of :data:`PAIRED_OUTCOMES`: ``<o>_reference`` and ``<o>_variant`` (counts
    over the pairs), ``<o>_only_reference`` / ``<o>_only_variant`` (the discordant pairs),
    ``<o>_diff`` with ``<o>_diff_lo`` / ``<o>_diff_hi`` (:func:`paired_difference`, variant
    minus reference) and ``<o>_p`` (:func:`mcnemar_p`). Failed episodes are left out with
    their pair.
    """
    ok = [r for r in records if not r.get("error")]
    variants = list(dict.fromkeys(str(r["variant"]) for r in ok))
    if reference is None:
        if not variants:
            return []
        reference = variants[0]
    elif reference not in variants:
        raise ValueError(f"reference={reference!r} is not a variant of the records: {variants}")

    base = {_scenario_key(r): r for r in ok if r["variant"] == reference}
    rows: dict[tuple[str, str, str], dict[str, Any]] = {}
    for r in ok:
        variant = str(r["variant"])
        ref = base.get(_scenario_key(r))
        if variant == reference or ref is None:
            continue
        row = rows.setdefault(
            (str(r["tier"]), str(r["planner"]), variant),
            {
                "tier": str(r["tier"]),
                "planner": str(r["planner"]),
                "reference": reference,
                "variant": variant,
                "pairs": 0,
                **{
                    f"{o}_{part}": 0
                    for o in PAIRED_OUTCOMES
                    for part in ("reference", "variant", "only_reference", "only_variant")
                },
            },
        )
        row["pairs"] += 1
        for o in PAIRED_OUTCOMES:
            a, v = bool(ref[o]), bool(r[o])
            row[f"{o}_reference"] += a
            row[f"{o}_variant"] += v
            row[f"{o}_only_reference"] += a and not v
            row[f"{o}_only_variant"] += v and not a
    for row in rows.values():
        for o in PAIRED_OUTCOMES:
            b, c = row[f"{o}_only_reference"], row[f"{o}_only_variant"]
            d, lo, hi = paired_difference(b, c, row["pairs"])
            row.update({f"{o}_diff": d, f"{o}_diff_lo": lo, f"{o}_diff_hi": hi})
            row[f"{o}_p"] = mcnemar_p(b, c)
    return list(rows.values())


def _paired_text(row: Mapping[str, Any], outcome: str) -> str:
    return (
        f"{row[f'{outcome}_reference']} / {row[f'{outcome}_variant']} "
        f"(-{row[f'{outcome}_only_reference']} +{row[f'{outcome}_only_variant']}; "
        f"{format_value(100 * row[f'{outcome}_diff'], '+.1f')} pts, "
        f"{format_value(100 * row[f'{outcome}_diff_lo'], '+.1f')} to "
        f"{format_value(100 * row[f'{outcome}_diff_hi'], '+.1f')}; "
        f"p {format_value(row[f'{outcome}_p'], '.2g')})"
    )


def paired_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table of :func:`paired_comparison` rows."""
    header = ["tier", "planner", "variant", "pairs", "success", "collided"]
    body = [
        [
            str(r["tier"]),
            str(r["planner"]),
            f"`{r['variant']}`",
            str(r["pairs"]),
            _paired_text(r, "success"),
            _paired_text(r, "collided"),
        ]
        for r in rows
    ]
    return markdown_table(header, body, ["l", "l", "l", "r", "r", "r"])


PAIRED_NOTES = (
    "Each cell: the reference's count / the variant's over the same scenarios (-k: scenarios "
    "only the reference had, +k: only the variant), the variant's rate minus the reference's "
    "in percentage points with an asymptotic 95 % interval (paired Wald), and the exact "
    "McNemar p-value of the discordant pairs (small: the difference is unlikely to be chance).\n"
)


def worst_episodes(
    records: Sequence[Mapping[str, Any]], k: int = WORST_EPISODES
) -> list[Mapping[str, Any]]:
    """The ``k`` worst episodes: collided first, then most collision steps, then closest."""
    ok = [r for r in records if not r.get("error")]
    return sorted(
        ok,
        key=lambda r: (not r["collided"], -int(r["collision_steps"]), float(r["min_distance"])),
    )[:k]


# ------------------------------------------------------------------------------------ outputs


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]], first: Sequence[str]) -> None:
    fields = list(first)
    for r in rows:
        fields += [k for k in r if k not in fields and k != "traceback"]
    with open(path, "w", encoding="utf-8", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def plot_collision_rate(
    cells: Sequence[Mapping[str, Any]], path: Path, tiers: Sequence[str]
) -> Path | None:
    """Grouped bars: collided-episode rate per tier (groups) and variant (bars), Wilson 95 %
    intervals as error bars, ``k/n`` above each bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [c for c in cells if c["episodes"] > 0]
    if not rows:
        return None
    planners = list(dict.fromkeys(str(c["planner"]) for c in rows))
    series = list(dict.fromkeys((str(c["variant"]), str(c["planner"])) for c in rows))
    tiers = [t for t in tiers if any(c["tier"] == t for c in rows)]
    width = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 + 1.1 * len(tiers) * len(series) * 0.6), 4.5))
    colors = matplotlib.colormaps["tab10"]
    # The axis ends a little above the highest interval (rates of a few percent stay readable).
    top_of = max(
        (float(c["collided_hi"]) for c in rows if np.isfinite(c["collided_hi"])), default=1.0
    )
    y_top = min(1.0, max(0.05, 1.3 * top_of))
    for j, (variant, planner) in enumerate(series):
        xs, ys, lo, hi, counts = [], [], [], [], []
        for i, tier in enumerate(tiers):
            c = next(
                (
                    c
                    for c in rows
                    if c["tier"] == tier and c["variant"] == variant and c["planner"] == planner
                ),
                None,
            )
            if c is None:
                continue
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(c["collided_rate"])
            lo.append(c["collided_rate"] - c["collided_lo"])
            hi.append(c["collided_hi"] - c["collided_rate"])
            counts.append(f"{c['collided']}/{c['episodes']}")
        label = variant if len(planners) == 1 else f"{variant} ({planner})"
        ax.bar(xs, ys, width * 0.9, yerr=[lo, hi], capsize=3, label=label, color=colors(j % 10))
        for x, y, top, text in zip(xs, ys, hi, counts, strict=True):
            ax.text(x, y + top + 0.01 * y_top, text, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(tiers)), tiers)
    ax.set_ylim(0.0, 1.15 * y_top)
    ax.set_ylabel("episodes with a collision")
    ax.set_title(
        "Collided-episode rate per tier and variant (Wilson 95 % intervals)"
        + ("" if len(planners) > 1 else f", planner {planners[0]}"),
        fontsize=9,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", ncol=min(4, len(series)))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _collided_text(c: Mapping[str, Any]) -> str:
    if not c["episodes"]:
        return "-"
    return (
        f"{c['collided']}/{c['episodes']} ({format_value(c['collided_rate'], '.1%')}; "
        f"{format_value(c['collided_lo'], '.1%')}-{format_value(c['collided_hi'], '.1%')})"
    )


def _unverified_text(c: Mapping[str, Any]) -> str:
    rate, episodes = c.get("unverified_rate", math.nan), c.get("unverified_episodes", math.nan)
    if not math.isfinite(float(episodes)):
        return "-"
    return f"{format_value(rate, '.2%')} ({int(episodes)})"


#: Columns of the per-tier table: (header, function of the cell).
TABLE: tuple[tuple[str, Callable[[Mapping[str, Any]], str]], ...] = (
    ("variant", lambda c: f"`{c['variant']}`"),
    ("planner", lambda c: str(c["planner"])),
    ("episodes", lambda c: format_value(c["episodes"], "d")),
    ("collided (rate; 95% CI)", _collided_text),
    ("collision steps", lambda c: format_value(c["collision_steps"], "d")),
    ("success", lambda c: format_value(c["success_rate"], ".1%")),
    ("collision-free success", lambda c: format_value(c["safe_success_rate"], ".1%")),
    ("timeouts", lambda c: format_value(c["timeouts"], "d")),
    ("infeasible steps", lambda c: format_value(c["infeasible_rate"], ".2%")),
    ("backup steps", lambda c: format_value(c["backup_rate"], ".2%")),
    ("unverified steps (episodes)", _unverified_text),
    ("min dist [m] (min / median)", lambda c: _pair(c, "min_distance", ".3f")),
    ("h_min (min / median)", lambda c: _pair(c, "h_min", ".4f")),
    (
        "filter p50 / p99 / max [µs]",
        lambda c: (
            f"{format_value(c['filter_us_p50'], '.0f')} / {format_value(c['filter_us_p99'], '.0f')}"
            f" / {format_value(c['filter_us_max'], '.0f')}"
        ),
    ),
    ("core max [µs]", lambda c: format_value(c["core_us_max"], ".0f")),
    ("failed", lambda c: format_value(c["failed"], "d")),
)


def _pair(c: Mapping[str, Any], key: str, spec: str) -> str:
    return f"{format_value(c[key], spec)} / {format_value(c[f'{key}_median'], spec)}"


def cells_table(cells: Sequence[Mapping[str, Any]]) -> str:
    """A Markdown table of cells (:data:`TABLE` columns)."""
    align = ["l" if i < 2 else "r" for i in range(len(TABLE))]
    rows = [[f(c) for _, f in TABLE] for c in cells]
    return markdown_table([h for h, _ in TABLE], rows, align)


NOTES = """\
* **collided**: episodes with at least one step in contact (`info["cost"] > 0`, MuJoCo's
  contacts and distances, never the shield's model), with the Wilson 95 % score interval;
  **collision steps**: such steps in total. **success**: every goal reached
  (`info["is_success"]`), whether or not the episode collided on the way; **collision-free
  success**: every goal reached without a collision; **timeouts**: truncated without success.
* **infeasible steps** / **backup steps**: share of the shielded steps where the CBF-QP was
  infeasible (`info["shield_qp_infeasible"]` when the shield reports it, else status
  `relaxed` or `braking`) / where the backup answered (status `backup`).
* **unverified steps (episodes)**: share of the shielded steps whose command no escape was
  verified for (`info["shield_backup"]` `qp_unverified`, `escape_unverified` or
  `dogleg_unverified`: the gatekeeper found no verified way out, so its guarantee did not
  cover the step), and in parentheses the episodes with at least one such step. `-`: not
  recorded (a merged run from before the column existed).
* **min dist**: true robot-obstacle distance (m, capped at the env's `distance_max`), smallest
  over all episodes and the median of the episodes' minima; **h_min**: the shield's smallest
  barrier value, the same way (`inf`: no obstacle ever activated a constraint).
* **filter p50 / p99 / max**: medians over the episodes of the shield's per-episode wall-clock
  percentiles (seen from Python), and the slowest single step of any episode: the rare steps
  where no escape verifies run the widest searches. **core max**: the same slowest step timed
  inside the binding (the Rust filter alone, without the interpreter's pauses). Wall-clock
  times depend on the machine and its load. `-`: does not apply (no shield), no episodes, or
  not recorded (a merged run from before the column existed).
"""


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|")


def write_outputs(
    out: Path,
    records: Sequence[Mapping[str, Any]],
    meta: Mapping[str, Any],
    videos: Mapping[str, str] | None = None,
) -> Path:
    """``episodes.csv``, ``cells.csv``, ``results.json``, ``collision_rate.png`` and
    ``report.md`` from ``records`` (finished episodes, in result order); returns report.md."""
    out.mkdir(parents=True, exist_ok=True)
    cells = aggregate(records)
    paired = paired_comparison(records)
    worst = worst_episodes(records)
    failures = [r for r in records if r.get("error")]
    _write_csv(out / "episodes.csv", records, EPISODE_FIELDS)
    _write_csv(out / "cells.csv", cells, list(cells[0]) if cells else ["tier", "variant"])
    if paired:
        _write_csv(out / "paired.csv", paired, list(paired[0]))
    figure_note = ""
    try:
        figure = plot_collision_rate(cells, out / "collision_rate.png", meta.get("tiers") or [])
    except Exception as err:  # the numbers matter more than the picture
        figure, figure_note = None, f"(figure failed: {type(err).__name__}: {err})"
    payload = {
        "meta": dict(meta),
        "cells": cells,
        "paired": paired,
        "episodes": list(records),
        "worst": [r["replay"] for r in worst],
        "failures": failures,
        "videos": dict(videos or {}),
    }
    with open(out / "results.json", "w", encoding="utf-8") as f:
        json.dump(finite_or_null(payload), f, indent=2, default=str)

    machine = meta.get("machine") or {}
    versions = ", ".join(f"{k} {v}" for k, v in (machine.get("versions") or {}).items())
    done, total = len(records), int(meta.get("episodes_planned", len(records)))
    lines = [
        "# Safety benchmark",
        "",
        f"Generated {datetime.now():%Y-%m-%d %H:%M}.",
        "",
        "```",
        shlex.join(meta.get("command") or [MODULE]),
        "```",
        "",
        f"* Scenarios: `{meta.get('generator')}`, {meta.get('scenarios')} per tier "
        f"(seeds {_seeds_text(meta.get('seeds'))}), "
        f"families: {meta.get('families') or 'the generator picks'}; "
        f"step cap: {meta.get('max_steps') or 'the scenario limit'}"
        + (
            f"; obstacle speeds x{meta['obstacle_speed']:g} (a stress test past rule 1)."
            if meta.get("obstacle_speed", 1.0) != 1.0
            else "."
        ),
        "* Variants: " + ", ".join(f"`{v}`" for v in meta.get("variants", [])) + ".",
        "* Planner(s): " + ", ".join(f"`{p}`" for p in meta.get("planners", [])) + ".",
        f"* Machine: {machine.get('cpu', '?')}, {machine.get('cores', '?')} CPUs "
        f"({machine.get('usable_cores', '?')} usable); {machine.get('platform', '')}; "
        f"{meta.get('workers')} worker(s). Versions: {versions}.",
        f"* Wall time: {float(meta.get('wall_seconds', math.nan)):.0f} s; "
        f"{done} of {total} episodes finished, {len(failures)} failed.",
    ]
    if meta.get("status") != "complete":
        lines += ["", f"**Partial results: {meta.get('status')}.**"]
    for tier in meta.get("tiers") or []:
        rows = [c for c in cells if c["tier"] == tier]
        if rows:
            lines += ["", f"## Tier `{tier}`", "", cells_table(rows)]
    lines += ["", NOTES]
    if paired:
        lines += [
            f"## Paired against `{paired[0]['reference']}`",
            "",
            paired_table(paired),
            "",
            PAIRED_NOTES,
        ]
    if figure is not None:
        lines += ["## Collision rate", "", f"![collision rate]({figure.name})", ""]
    elif figure_note:
        lines += [figure_note, ""]
    if worst:
        lines += [
            f"## Worst episodes (top {len(worst)})",
            "",
            "Ranked by collided, then collision steps, then smallest distance.",
            "",
            "| # | tier | family | seed | variant | scenario | collided | collision steps "
            "| min dist [m] | infeasible steps | success | replay |",
            "|---:|---|---|---:|---|---|---|---:|---:|---:|---|---|",
        ]
        for i, r in enumerate(worst, 1):
            video = (videos or {}).get(r["replay"])
            replay = f"`{_md_escape(r['replay'])}`" + (f" ([video]({video}))" if video else "")
            lines.append(
                f"| {i} | {r['tier']} | {r['family'] or '-'} | {r['seed']} | `{r['variant']}` "
                f"| {r['scenario']} | {'yes' if r['collided'] else 'no'} "
                f"| {r['collision_steps']} | {format_value(r['min_distance'], '.3f')} "
                f"| {r['infeasible_steps']} | {'yes' if r['success'] else 'no'} | {replay} |"
            )
        lines.append("")
    if meta.get("video_note"):
        lines += [str(meta["video_note"]), ""]
    if failures:
        lines += [f"## Failed episodes ({len(failures)})", ""]
        lines += [
            f"* {r['tier']} seed {r['seed']} `{r['variant']}`"
            + (f" family {r['family']}" if r["family"] else "")
            + f": {r['error']}; replay: `{r['replay']}`"
            for r in failures
        ]
        lines.append("")
    lines += [
        "Files: `episodes.csv` (one row per episode), `cells.csv` (one row per tier, variant "
        "and planner), `results.json` (both, the failures' tracebacks and this run's metadata), "
        "`episodes.jsonl` (appended as episodes finished).",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_episodes(path: str | Path) -> list[dict[str, Any]]:
    """The episode records of a run's ``episodes.jsonl``, in the order they were written. JSON
    has no NaN or inf: the nulls written for them read back as NaN."""
    with open(path, encoding="utf-8") as f:
        return [
            {k: math.nan if v is None else v for k, v in json.loads(line).items()}
            for line in f
            if line.strip()
        ]


def merge_runs(folders: Sequence[str | Path], out: str | Path) -> Path:
    """One report from several report folders: their episodes in task order (tier, seed,
    family, variant, planner; tiers, families, variants and planners ranked as the folders list
    them), a
    later folder's episode replacing an earlier one's with the same tier, seed, family,
    variant and planner (a rerun of one variant after a change updates the earlier run, the
    other variants' episodes kept). Each folder needs ``results.json`` (its metadata) and
    ``episodes.jsonl``, and all must share one ``--obstacle-speed`` (episodes carry no speed
    factor, so runs at different speeds cannot be told apart); returns the path of the merged
    ``report.md``."""
    merged: dict[tuple[Any, ...], dict[str, Any]] = {}
    metas: list[dict[str, Any]] = []
    for folder in map(Path, folders):
        results, jsonl = folder / "results.json", folder / "episodes.jsonl"
        for path in (results, jsonl):
            if not path.is_file():
                raise ValueError(f"--merge: {folder} has no {path.name}")
        metas.append(json.loads(results.read_text(encoding="utf-8")).get("meta") or {})
        for record in read_episodes(jsonl):
            merged[(*_scenario_key(record), str(record["variant"]))] = record
    speeds = {float(m.get("obstacle_speed") or 1.0) for m in metas}
    if len(speeds) > 1:
        raise ValueError(f"--merge: the runs have different --obstacle-speed: {sorted(speeds)}")
    first = metas[0]
    keep = ("scenarios", "seeds", "families", "generator", "obstacle_speed")
    meta: dict[str, Any] = {k: first.get(k) for k in keep if k in first}
    # episodes.jsonl is in the order episodes finished (workers race), so put the merged
    # records back in the order build_tasks makes them: tier, seed, family, variant, planner
    order = {
        field: {
            v: i for i, v in enumerate(dict.fromkeys(x for m in metas for x in m.get(key) or []))
        }
        for field, key in (
            ("tier", "tiers"),
            ("family", "families"),
            ("variant", "variants"),
            ("planner", "planners"),
        )
    }

    def task_order(record: Mapping[str, Any]) -> tuple[Any, ...]:
        rank = {f: order[f].get(str(record.get(f) or ""), len(order[f])) for f in order}
        family = str(record.get("family") or "")
        return (
            rank["tier"],
            int(record["seed"]),
            rank["family"],
            family,
            rank["variant"],
            rank["planner"],
        )

    records = sorted(merged.values(), key=task_order)
    meta |= {
        "command": ["python", "-m", MODULE, "--merge", *map(str, folders), "--out", str(out)],
        "merged_from": [shlex.join(m.get("command") or [MODULE]) for m in metas],
        # Like the variants and planners, the tiers are those of the merged records (the first
        # run's alone would leave another run's tiers out of the report).
        "tiers": list(dict.fromkeys(r["tier"] for r in records)),
        "variants": list(dict.fromkeys(r["variant"] for r in records)),
        "planners": list(dict.fromkeys(r["planner"] for r in records)),
        "machine": first.get("machine") or {},
        "workers": "see the merged runs",
        "episodes_planned": len(records),
        "wall_seconds": sum(float(m.get("wall_seconds") or 0.0) for m in metas),
        "status": "complete"
        if all(m.get("status") == "complete" for m in metas)
        else "merged from incomplete runs",
    }
    return write_outputs(Path(out), records, meta)


# ---------------------------------------------------------------------------------- benchmark


def run_benchmark(
    tasks: Sequence[EpisodeTask],
    out: str | Path,
    *,
    workers: int | None = 1,
    generate: Callable[..., dict[str, Any]] | None = None,
    video: int = 0,
    ray_address: str | None = None,
    progress: bool = True,
    meta: Mapping[str, Any] | None = None,
) -> tuple[Path, list[dict[str, Any]]]:
    """Run every task and write the report folder (also, partially, on Ctrl-C or a crash).

    Args:
        tasks: From :func:`build_tasks`.
        out: Report folder.
        workers: Processes (1: in this process; None: the usable cores).
        ray_address: Run the episodes as Ray tasks on this cluster (default ``$RAY_ADDRESS``).
        generate: The scenario generator (default ``safe_env.generator.generate_scenario``); a
            module-level function, so that worker processes can import it.
        video: Render this many of the worst episodes (after a complete run).
        progress: A progress bar over all episodes.
        meta: Extra metadata for the report (command, scenarios, seeds, ...).

    Returns:
        The path of ``report.md`` and the episode records in task order.
    """
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    done: dict[int, dict[str, Any]] = {}
    info: dict[str, Any] = {
        "tiers": list(dict.fromkeys(t.tier for t in tasks)),
        "variants": list(dict.fromkeys(t.variant.label for t in tasks)),
        "planners": list(dict.fromkeys(t.planner for t in tasks)),
        "generator": _qualname(generate) if generate else "safe_env.generator.generate_scenario",
        **dict(meta or {}),
        "machine": machine_info(),
        "workers": workers,
        "episodes_planned": len(tasks),
    }
    status = "complete"
    videos: dict[str, str] = {}
    collided = failed = 0
    start = time.perf_counter()
    jsonl = folder / "episodes.jsonl"
    bar = tqdm(total=len(tasks), desc="safety benchmark", disable=not progress, unit="ep")
    results = _iter_results(tasks, workers, generate, ray_address)
    try:
        with open(jsonl, "w", encoding="utf-8") as log:
            for task, record in results:
                done[task.index] = record
                log.write(json.dumps(finite_or_null(record), default=str) + "\n")
                log.flush()
                collided += bool(record.get("collided"))
                failed += bool(record.get("error"))
                bar.update()
                bar.set_postfix(collided=collided, failed=failed)
        bar.close()
        if video > 0:
            videos, info["video_note"] = render_worst(
                [done[i] for i in sorted(done)], tasks, folder, video, generate
            )
    except BaseException as err:
        if isinstance(err, KeyboardInterrupt):
            status = "interrupted (Ctrl-C)"
        else:
            status = f"stopped by {type(err).__name__}: {err}"
        raise
    finally:
        results.close()
        bar.close()
        info["status"] = status
        info["wall_seconds"] = time.perf_counter() - start
        records = [done[i] for i in sorted(done)]
        path = write_outputs(folder, records, info, videos)
        if status != "complete":
            print(f"\n{status}; partial results of {len(done)} episodes in {folder}/")
    return path, records


def _qualname(fn: Callable[..., Any]) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def _task_of(record: Mapping[str, Any], tasks: Sequence[EpisodeTask]) -> EpisodeTask:
    return next(t for t in tasks if replay_command(t) == record["replay"])


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-")


def render_worst(
    records: Sequence[Mapping[str, Any]],
    tasks: Sequence[EpisodeTask],
    out: Path,
    k: int,
    generate: Callable[..., dict[str, Any]] | None = None,
) -> tuple[dict[str, str], str]:
    """Videos of the ``k`` worst episodes in ``out/videos``: ``({replay command: relative
    path}, note)``; rendering failures are reported in the note, not raised."""
    videos: dict[str, str] = {}
    worst = worst_episodes(records, k)
    for rank, record in enumerate(worst, 1):
        task = _task_of(record, tasks)
        name = f"videos/worst{rank:02d}_{task.tier}_s{task.seed}_{_safe_name(task.variant.label)}"
        try:
            path = save_video(task, out / name, generate)
        except Exception as err:
            msg = f"Videos skipped: rendering is unavailable ({type(err).__name__}: {err})."
            print(msg, file=sys.stderr)
            return videos, msg
        videos[record["replay"]] = str(path.relative_to(out))
    return videos, f"Videos of the {len(videos)} worst episodes in `videos/`."


def save_video(
    task: EpisodeTask, path: str | Path, generate: Callable[..., dict[str, Any]] | None = None
) -> Path:
    """Render ``task``'s episode with :func:`training.evaluate.record_video` (mp4, gif
    fallback); ``MUJOCO_GL`` defaults to ``osmesa``. Returns the path written."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    scenario = scenario_of(task, generate)
    steps_cap = int(scenario["max_episode_steps"])
    if task.max_steps is not None:
        steps_cap = min(steps_cap, int(task.max_steps))
    env_kwargs = {"scenario": dict(scenario), "max_episode_steps": steps_cap}
    spec = replace(planner_spec(task.planner, ENV_ID), config={"env_kwargs": env_kwargs})
    return record_video(
        spec,
        [task.variant.shield],
        path,
        seed=task.seed,
        shield_params=task.variant.shield_params or None,
    )


# ------------------------------------------------------------------------------------- replay


def _nanmin(a: float, b: float) -> float:
    if math.isnan(a):
        return b
    return a if math.isnan(b) else min(a, b)


def step_segments(steps: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Runs of consecutive steps with the same (status, backup, collided): ``first``, ``last``
    (step numbers from 1), ``status``, ``backup``, ``collided``, ``infeasible`` (steps),
    ``h_min``, ``min_distance``."""
    segments: list[dict[str, Any]] = []
    key = ("status", "backup", "collided")
    for k, s in enumerate(steps, 1):
        if segments and all(segments[-1][f] == s[f] for f in key):
            seg = segments[-1]
            seg["last"] = k
            seg["infeasible"] += int(s["infeasible"])
            seg["h_min"] = _nanmin(seg["h_min"], s["h_min"])
            seg["min_distance"] = min(seg["min_distance"], s["min_distance"])
        else:
            segments.append(
                {
                    "first": k,
                    "last": k,
                    "status": s["status"],
                    "backup": s["backup"],
                    "collided": s["collided"],
                    "infeasible": int(s["infeasible"]),
                    "h_min": s["h_min"],
                    "min_distance": s["min_distance"],
                }
            )
    return segments


def format_replay(record: Mapping[str, Any], steps: Sequence[Mapping[str, Any]]) -> str:
    """The per-step summary of a replayed episode."""
    lines = [
        f"tier {record['tier']}, seed {record['seed']}, variant {record['variant']}, "
        f"planner {record['planner']}, scenario {record['scenario']!r}"
        + (f", family {record['family']}" if record["family"] else ""),
        f"{record['steps']} steps: success {record['success']}, collided {record['collided']} "
        f"({record['collision_steps']} steps), timed out {record['timed_out']}, "
        f"min distance {record['min_distance']:.4f} m, h_min {record['h_min']:.4g}, "
        f"infeasible steps {record['infeasible_steps']}, backup steps {record['backup_steps']}, "
        f"unverified steps {record['unverified_steps']}",
        "",
        f"{'steps':>11}  {'status':<10} {'backup':<17} {'contact':<8} {'infeas.':>7} "
        f"{'h_min':>10} {'min dist':>9}",
    ]
    for seg in step_segments(steps):
        lines.append(
            f"{seg['first']:>5}-{seg['last']:<5}  {seg['status']:<10} {seg['backup']:<17} "
            f"{'YES' if seg['collided'] else '-':<8} {seg['infeasible']:>7} "
            f"{seg['h_min']:>10.4g} {seg['min_distance']:>9.4f}"
        )
    return "\n".join(lines)


def parse_detail(text: str) -> tuple[int, int]:
    """``"FIRST:LAST"`` (step numbers from 1, both included) as a pair; ValueError naming
    ``--detail`` otherwise."""
    try:
        first, last = (int(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"--detail takes FIRST:LAST step numbers, got {text!r}") from None
    if not 1 <= first <= last:
        raise ValueError(f"--detail needs 1 <= FIRST <= LAST, got {text!r}")
    return first, last


def format_detail(steps: Sequence[Mapping[str, Any]], first: int, last: int) -> str:
    """One line per step from ``first`` to ``last`` (numbers from 1): status, backup, contact,
    h_min, min distance and its pair, the base's position and commands (x, y)."""

    def xy(v: tuple[float, float] | None) -> str:
        return "-" if v is None else f"({v[0]:+.2f}, {v[1]:+.2f})"

    lines = [
        f"{'step':>5}  {'status':<10} {'backup':<17} {'contact':<8} {'h_min':>10} "
        f"{'min dist':>9}  {'closest pair':<28} {'base':<16} {'u_nom':<16} u_safe"
    ]
    for k in range(first, min(last, len(steps)) + 1):
        s = steps[k - 1]
        lines.append(
            f"{k:>5}  {s['status']:<10} {s['backup']:<17} {'YES' if s['collided'] else '-':<8} "
            f"{s['h_min']:>10.4g} {s['min_distance']:>9.4f}  {s['pair']:<28} "
            f"{xy(s['base']):<16} {xy(s['u_nom']):<16} {xy(s['u_safe'])}"
        )
    return "\n".join(lines)


def format_escapes(step: int, escapes: Sequence[Mapping[str, Any]]) -> str:
    """The table of one step's escapes (``explain_escapes``): each candidate in the
    gatekeeper's order, its verdict from now, the largest share of the obstacles' uncertainty
    it verifies under when it does not under the full bounds, whether it (or stopping short)
    keeps the reserve (verifies for ``backup_horizon + backup_reserve``, which the search from
    now prefers), its penetration over the horizon
    from the structures (and the workspace) and from the movers (m s; what ranks the escapes
    when every one fails at once), the obstacle that ends it first and, where the straight
    escape fails but stopping short of a structure verifies, when that one stops."""
    lines = [
        f"step {step}: the escapes from now, in the order they are tried (the committed slot "
        "is skipped by the search from now)",
        f"{'#':>3}  {'velocity':<16} {'slot':<10} {'verified':<9} {'survival':>9} "
        f"{'clearance':>10} {'stops at':>9} {'reserve':>7} {'share':>6} "
        f"{'depth fixed/moving':>19}  blocker",
    ]
    for k, e in enumerate(escapes):
        vx, vy = e["velocity"]
        clearance = e["clearance"]
        stop = e.get("stop")
        share = "-" if e["graded_share"] is None else f"{e['graded_share']:g}"
        depth = f"{e['penetration_structures']:.4f}/{e['penetration_movers']:.4f}"
        lines.append(
            f"{k:>3}  {f'({vx:+.2f}, {vy:+.2f})':<16} "
            f"{'committed' if e['committed'] else '-':<10} {'yes' if e['verified'] else 'no':<9} "
            f"{e['survival']:>9.3f} {'-' if math.isinf(clearance) else f'{clearance:.4f}':>10} "
            f"{'-' if stop is None else f'{stop:.3f}':>9} "
            f"{'yes' if e['keeps_reserve'] else 'no':>7} {share:>6} {depth:>19}  "
            f"{e['blocker'] or '-'}"
        )
    return "\n".join(lines)


def replay(
    task: EpisodeTask,
    video: str | Path | None = None,
    generate: Callable[..., dict[str, Any]] | None = None,
    detail: tuple[int, int] | None = None,
    explain: Sequence[int] = (),
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Rerun one episode: print its per-step summary (and, with ``detail = (first, last)``,
    every step of that window; with ``explain``, the shield's escapes at those steps),
    optionally save its video; returns the record and the per-step log."""
    record, steps = run_scenario(
        task, scenario_of(task, generate), keep_steps=True, explain=explain
    )
    print(format_replay(record, steps))
    if detail is not None:
        print()
        print(format_detail(steps, *detail))
    for k in sorted(set(explain)):
        print()
        if k > len(steps):
            print(f"step {k}: past the episode's end ({len(steps)} steps)")
        else:
            print(format_escapes(k, steps[k - 1]["escapes"]))
    if video is not None:
        try:
            path = save_video(task, video, generate)
            print(f"video: {path}")
            record["video"] = str(path)
        except Exception as err:
            print(
                f"video skipped: rendering is unavailable ({type(err).__name__}: {err})",
                file=sys.stderr,
            )
    return record, steps


# ----------------------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog=f"python -m {MODULE}",
        fromfile_prefix_chars="@",
        description="Generated scenarios x shield variants x nominal planner: collisions, "
        "success, infeasibility, with Wilson intervals.",
        allow_abbrev=False,
    )
    p.add_argument("--tiers", nargs="+", default=list(DEFAULT_TIERS), help="difficulty tiers")
    p.add_argument(
        "--scenarios",
        type=int,
        default=None,
        help=f"scenarios per tier (default {DEFAULT_SCENARIOS})",
    )
    p.add_argument("--seed-offset", type=int, default=None, help="first scenario seed (default 0)")
    p.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=None,
        metavar="SEED",
        help="exactly these scenario seeds in every tier, instead of --scenarios and "
        "--seed-offset (a long list: @FILE reads the arguments from FILE, one per line)",
    )
    p.add_argument(
        "--variants",
        nargs="+",
        default=None,
        metavar="LABEL",
        help="shield variants: none, or cbf|dcbf|r1cbf|r2cbf|rdcbf[:key=value,...] "
        f"(default: {' '.join(DEFAULT_VARIANTS)})",
    )
    p.add_argument("--families", nargs="+", default=None, help="only these scenario families")
    p.add_argument(
        "--planner",
        nargs="+",
        default=["goal"],
        choices=sorted(PLANNERS),
        help="nominal planner(s)",
    )
    p.add_argument("--out", type=Path, default=None, help="report folder")
    p.add_argument(
        "--video",
        default=None,
        metavar="K|PATH",
        help="render the K worst episodes (with --replay: the video's path)",
    )
    p.add_argument("--max-steps", type=int, default=None, help="cap on episode steps (smoke)")
    p.add_argument(
        "--obstacle-speed",
        type=float,
        default=1.0,
        metavar="K",
        help="scale every obstacle's speed by K (a stress test: above 1 obstacles may outrun "
        "the base; the generator's other rules hold)",
    )
    p.add_argument(
        "--replay", nargs=3, default=None, metavar=("TIER", "SEED", "VARIANT"), help="rerun one"
    )
    p.add_argument("--family", default=None, help="the family of the --replay episode")
    p.add_argument(
        "--detail",
        default=None,
        metavar="FIRST:LAST",
        help="with --replay: print every step from FIRST to LAST (numbers from 1)",
    )
    p.add_argument(
        "--explain",
        nargs="+",
        type=int,
        default=None,
        metavar="STEP",
        help="with --replay and a shielded variant: at each STEP (numbers from 1), every "
        "escape the gatekeeper checks from now, its verdict and the obstacle that ends it",
    )
    p.add_argument(
        "--scenario-set",
        nargs="+",
        default=None,
        metavar="KEY.SUBKEY=VALUE",
        help="with --replay: change the generated scenario before the run (a what-if: "
        "velocity_measurement.scale=1 tells the velocities exactly, disturbance.amplitude=0 "
        "removes the disturbance; a number given for a list sets every entry)",
    )
    p.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        default=None,
        metavar="DIR",
        help="write one report (--out) from these report folders instead of running; a later "
        "folder's episode replaces an earlier one's of the same tier, seed, family, variant and "
        "planner",
    )
    p.add_argument("--no-progress", action="store_true")
    add_executor_arguments(p)
    return p


def _seeds_text(seeds: Any) -> str:
    """The report's account of the seeds: a range ``[first, last]``, or ``{"chosen": [...]}``
    given by ``--seeds`` (its length and ends when long)."""
    if isinstance(seeds, Mapping):
        chosen = list(seeds.get("chosen") or [])
        if len(chosen) > 8:
            return f"{len(chosen)} chosen: {chosen[0]}, {chosen[1]}, ..., {chosen[-1]}"
        return f"chosen: {', '.join(map(str, chosen))}"
    return str(seeds)


def _check_names(kind: str, given: Sequence[str], valid: Sequence[str]) -> None:
    bad = [g for g in given if g not in valid]
    if bad:
        raise ValueError(f"unknown {kind} {', '.join(map(repr, bad))}; choose from {list(valid)}")


def main(argv: Sequence[str] | None = None) -> Path | dict[str, Any]:
    """Run the benchmark (returns the path of report.md) or, with ``--replay``, one episode
    (returns its record)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.seeds is not None:
            if args.scenarios is not None or args.seed_offset is not None:
                raise ValueError("--seeds excludes --scenarios and --seed-offset")
            repeated = sorted({s for s in args.seeds if args.seeds.count(s) > 1})
            if repeated:
                raise ValueError(f"--seeds given twice: {repeated}")
        scenarios = DEFAULT_SCENARIOS if args.scenarios is None else args.scenarios
        seed_offset = 0 if args.seed_offset is None else args.seed_offset
        if args.max_steps is not None and args.max_steps < 1:
            raise ValueError(f"--max-steps must be >= 1, got {args.max_steps}")
        if not (math.isfinite(args.obstacle_speed) and args.obstacle_speed > 0.0):
            raise ValueError(
                f"--obstacle-speed must be a positive number, got {args.obstacle_speed}"
            )
        if args.merge is not None:
            if args.out is None:
                raise ValueError("--merge needs --out, the folder of the merged report")
            if args.replay is not None:
                raise ValueError("--merge and --replay exclude each other")
            path = merge_runs(args.merge, args.out)
            print(f"report: {path}")
            return path
        generate, difficulties, families = load_generator()
        scenario_sets = [parse_scenario_set(t) for t in args.scenario_set or []]
        if scenario_sets and args.replay is None:
            raise ValueError(f"--scenario-set needs --replay, got {args.scenario_set}")
        if scenario_sets:
            generate = _with_scenario_sets(generate, scenario_sets)
        if args.replay is not None:
            tier, seed_text, label = args.replay
            _check_names("tier", [tier], difficulties)
            if args.family is not None:
                _check_names("family", [args.family], families)
            try:
                seed = int(seed_text)
            except ValueError:
                raise ValueError(f"--replay SEED must be an integer, got {seed_text!r}") from None
            task = EpisodeTask(
                0,
                tier,
                seed,
                parse_variant(label),
                args.planner[0],
                args.family,
                args.max_steps,
                args.obstacle_speed,
            )
            detail = parse_detail(args.detail) if args.detail is not None else None
            explain = args.explain or []
            if explain and task.variant.shield is None:
                raise ValueError(f"--explain needs a shielded variant, got {label!r}")
            if any(k < 1 for k in explain):
                raise ValueError(f"--explain takes step numbers from 1, got {explain}")
            if scenario_sets:
                scenario_of(task, generate)  # a key or value --scenario-set cannot set
        elif args.detail is not None:
            raise ValueError(f"--detail needs --replay, got --detail {args.detail}")
        elif args.explain is not None:
            raise ValueError(f"--explain needs --replay, got --explain {args.explain}")
        if args.replay is None:
            if scenarios < 1:
                raise ValueError(f"--scenarios must be >= 1, got {scenarios}")
            check_workers(args.workers)
            _check_names("tier", args.tiers, difficulties)
            if args.families:
                _check_names("family", args.families, families)
            variants = parse_variants(
                args.variants if args.variants is not None else DEFAULT_VARIANTS
            )
            try:
                n_video = int(args.video) if args.video is not None else 0
            except ValueError:
                raise ValueError(
                    f"--video takes a number of episodes here, got {args.video!r}"
                ) from None
    except ValueError as err:
        parser.error(str(err))
    if args.replay is not None:
        if scenario_sets:
            print("scenario changed: " + ", ".join(args.scenario_set))
        record, _ = replay(task, args.video, generate, detail, explain)
        return record
    tasks = build_tasks(
        list(dict.fromkeys(args.tiers)),
        scenarios,
        variants,
        list(dict.fromkeys(args.planner)),
        list(dict.fromkeys(args.families)) if args.families else None,
        seed_offset,
        args.max_steps,
        args.obstacle_speed,
        args.seeds,
    )
    out = args.out or Path("reports") / f"safety_{datetime.now():%Y%m%d-%H%M%S}"
    meta = {
        "command": ["python", "-m", MODULE, *(argv if argv is not None else sys.argv[1:])],
        "tiers": list(dict.fromkeys(args.tiers)),
        "scenarios": scenarios if args.seeds is None else len(args.seeds),
        "seeds": [seed_offset, seed_offset + scenarios - 1]
        if args.seeds is None
        else {"chosen": args.seeds},
        "families": args.families,
        "variants": [v.label for v in variants],
        "shield_params": {v.label: v.shield_params for v in variants},
        "planners": list(dict.fromkeys(args.planner)),
        "max_steps": args.max_steps,
        "obstacle_speed": args.obstacle_speed,
    }
    try:
        path, records = run_benchmark(
            tasks,
            out,
            workers=default_workers() if args.workers is None else args.workers,
            ray_address=args.ray_address,
            generate=generate,
            video=n_video,
            progress=not args.no_progress,
            meta=meta,
        )
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    cells = aggregate(records)
    for tier in meta["tiers"]:
        print(f"\ntier {tier}:\n" + cells_table([c for c in cells if c["tier"] == tier]))
    print(f"\nreport: {path}")
    return path


if __name__ == "__main__":
    main()
