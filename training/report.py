"""The evaluation report: metrics files, plots and ``report.md``.

:func:`write_report` writes into the report folder:

* ``metrics.csv``: one row per (policy, shield setting), every metric of
  :meth:`training.evaluate.SettingResult.metrics`;
* ``metrics.json``: the same rows, every episode, the shield statistics and the run's metadata
  (machine, seeds, command); NaN is written as null;
* ``learning_curves.png``: episode return, cost and success over training steps, from the run
  folders' monitor files;
* ``h_min.png``: the shield's smallest barrier value and the true minimum distance over the first
  evaluation episode;
* ``base_paths.png``: top-down base paths of the first episode with the obstacles' footprints
  (at the start, solid; at the end, faint) and their tracks;
* ``interventions.png``: histogram of the shield's corrections ``||a_safe - a_nom||`` (normalised
  action units) over the steps where it intervened;
* ``report.md``: the comparison table, the column definitions, the figures and the video.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from training import plots, rollout
from training.plots import Curve
from training.rollout import finite_or_null

#: The evaluation's policies and per-setting results (training.evaluate's PolicySpec and
#: SettingResult; named loosely here so that this module does not import that one).
PolicySpec = Any
SettingResult = Any

__all__ = [
    "OUTCOME_COLUMNS",
    "TIMING_COLUMNS",
    "format_value",
    "markdown_table",
    "read_monitor",
    "write_metrics",
    "write_report",
]

#: Columns of the Markdown table: (metric key, header, format).
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("policy", "policy", "s"),
    ("shield", "eval shield", "s"),
    ("success_rate", "success", ".0%"),
    ("return_mean", "return", ".2f"),
    ("collision_episodes", "episodes w/ collision", "d"),
    ("collisions", "collision steps", "d"),
    ("cost_rate", "cost rate", ".4f"),
    ("min_distance", "min dist [m]", ".3f"),
    ("h_min", "h_min", ".4f"),
    ("unverified_episodes", "episodes w/ unverified steps", "d"),
    ("intervention_rate", "interv. rate", ".1%"),
    ("fallbacks", "fallback/relaxed/braking", "status"),
    ("filter_us_p50", "filter p50 [µs]", ".0f"),
    ("filter_us_p99", "filter p99 [µs]", ".0f"),
    ("env_steps_per_s", "env steps/s", ".0f"),
)
#: The columns measured by a clock: they differ from run to run, the others do not.
TIMING_KEYS = ("filter_us_p50", "filter_us_p99", "env_steps_per_s")
#: The outcome columns only (identical on every run of the same command on one machine).
OUTCOME_COLUMNS = tuple(c for c in TABLE_COLUMNS if c[0] not in TIMING_KEYS)
#: The timing columns with the row labels.
TIMING_COLUMNS = tuple(c for c in TABLE_COLUMNS if c[0] in ("policy", "shield", *TIMING_KEYS))


# ------------------------------------------------------------------------------------- tables


def format_value(value: Any, spec: str) -> str:
    """A table cell: ``-`` for None/NaN, ``inf``/``-inf``, else ``format(value, spec)``
    (``"s"``: str, ``"d"``: int)."""
    if value is None:
        return "-"
    if isinstance(value, float) and math.isnan(value):
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if spec == "s":
        return str(value)
    if spec == "d":
        return f"{int(value)}"
    return format(value, spec)


def markdown_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[tuple[str, str, str]] = TABLE_COLUMNS,
) -> str:
    """The comparison table (GitHub Markdown) of ``columns`` (default :data:`TABLE_COLUMNS`;
    :data:`OUTCOME_COLUMNS` and :data:`TIMING_COLUMNS` split it) for metric rows."""
    lines = []
    for row in rows:
        cells = []
        for key, _, spec in columns:
            if spec == "status":
                values = [row.get(k) for k in ("fallbacks", "relaxed", "braking")]
                if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in values):
                    cells.append("-")
                else:
                    cells.append("/".join(str(int(v)) for v in values))
            else:
                cells.append(format_value(row.get(key), spec))
        lines.append(cells)
    headers = [h for _, h, _ in columns]
    align = ["l" if f == "s" else "r" for _, _, f in columns]
    return rollout.markdown_table(headers, lines, align)


def write_metrics(
    results: Sequence[SettingResult], out: Path, meta: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """``metrics.csv`` (one row per setting) and ``metrics.json``; returns the rows."""
    import pandas as pd

    rows = [r.metrics() for r in results]
    pd.DataFrame(rows).to_csv(out / "metrics.csv", index=False)
    payload = {
        "meta": dict(meta),
        "rows": rows,
        "settings": [
            {
                "policy": r.policy,
                "shield": r.shield,
                "shield_params": r.shield_params,
                "shield_stats": r.shield_stats,
                "episodes": [
                    {
                        "seed": e.seed,
                        "return": e.ret,
                        "length": e.length,
                        "success": e.success,
                        "collisions": e.collisions,
                        "cost": e.cost,
                        "min_distance": e.min_distance,
                        "h_min": e.h_min,
                        "interventions": e.interventions,
                        "unverified_steps": e.tally.unverified_steps,
                        "status": e.status,
                        "path_length": e.path_length,
                    }
                    for e in r.episodes
                ],
            }
            for r in results
        ],
    }
    with open(out / "metrics.json", "w", encoding="utf-8") as f:
        json.dump(finite_or_null(payload), f, indent=2, default=str)
    return rows


# -------------------------------------------------------------------------------- learning curves


def read_monitor(run_dir: str | Path) -> Any:
    """All episodes of a run's monitor files as a DataFrame sorted by wall time.

    Columns: ``r``, ``l``, ``t`` and the info keywords, plus ``timesteps`` (cumulative steps
    over all environments at the end of each episode). None when the run has no monitor file.
    """
    import pandas as pd

    files = sorted((Path(run_dir) / "monitor").glob("*.monitor.csv"))
    frames = [pd.read_csv(f, skiprows=1) for f in files]
    frames = [f for f in frames if len(f)]
    if not frames:
        return None
    df = pd.concat(frames, ignore_index=True).sort_values("t", kind="stable")
    df["timesteps"] = df["l"].cumsum()
    return df.reset_index(drop=True)


def _rolling(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(values)))
    kernel = np.ones(window) / window
    padded = np.concatenate([np.full(window - 1, values[0]), values])
    return np.convolve(padded, kernel, mode="valid")


def plot_learning_curves(specs: Sequence[PolicySpec], path: Path) -> Path | None:
    """Return, cost and success (rolling means) over training steps of every run."""
    import matplotlib.pyplot as plt

    curves = [(s.name, read_monitor(s.run_dir)) for s in specs if s.run_dir is not None]
    curves = [(n, df) for n, df in curves if df is not None]
    if not curves:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name, df in curves:
        window = max(1, len(df) // 10)
        x = df["timesteps"].to_numpy()
        axes[0].plot(x, _rolling(df["r"].to_numpy(float), window), label=name)
        cost = df["episode_cost"] if "episode_cost" in df else df.get("collisions")
        if cost is not None:
            axes[1].plot(x, _rolling(cost.to_numpy(float), window), label=name)
        if "is_success" in df:
            success = df["is_success"].astype(str).str.lower().eq("true").to_numpy(float)
            axes[2].plot(x, _rolling(success, window), label=name)
    for ax, title in zip(
        axes, ("episode return", "episode cost (collision steps)", "success rate"), strict=True
    ):
        ax.set_title(title)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Training (rolling mean over a tenth of the episodes)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- episode plots


def _label(r: SettingResult) -> str:
    return f"{r.policy} | shield {r.shield}"


def _first_traced(results: Sequence[SettingResult]) -> list[SettingResult]:
    return [r for r in results if r.episodes and r.episodes[0].trace is not None]


def plot_h_min(results: Sequence[SettingResult], path: Path) -> Path | None:
    """h_min (shielded settings) and true minimum distance (all) over the first episode."""
    traced = _first_traced(results)
    curves = [Curve(_label(r), r.episodes[0].trace) for r in traced]
    title = f"First evaluation episode (seed {traced[0].episodes[0].seed})" if traced else ""
    return plots.plot_h_min(curves, path, title)


def plot_base_paths(results: Sequence[SettingResult], path: Path) -> Path | None:
    """Top-down base paths of the first episode, one panel per policy, obstacles drawn."""
    panels: dict[str, list[Curve]] = {}
    for r in _first_traced(results):
        curves = panels.setdefault(r.policy, [])
        curves.append(Curve(f"shield {r.shield}", r.episodes[0].trace))
    return plots.plot_base_paths(list(panels.items()), path, "Base paths, first episode")


def plot_interventions(results: Sequence[SettingResult], path: Path) -> Path | None:
    """Histogram of the shield's corrections over all intervened steps of each setting."""
    import matplotlib.pyplot as plt

    data = [
        (r, np.concatenate([e.deltas for e in r.episodes if e.deltas] or [np.zeros(0)]))
        for r in results
        if r.shield != "none"
    ]
    data = [(r, d) for r, d in data if d.size]
    if not data:
        return None
    fig, ax = plt.subplots(figsize=(8, 4.5))
    top = max(float(d.max()) for _, d in data)
    bins = np.linspace(0.0, top if top > 0 else 1.0, 40)
    for r, d in data:
        rate = r.metrics()["intervention_rate"]
        ax.hist(d, bins=bins, histtype="step", lw=1.5, label=f"{_label(r)} ({rate:.1%} of steps)")
    ax.set_xlabel("||a_safe - a_nom||  (normalised action units)")
    ax.set_ylabel("steps")
    ax.set_yscale("log")
    ax.set_title("Shield corrections on the steps where it intervened")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------- report.md

COLUMN_NOTES = """\
* **success**: share of episodes that completed every goal; **return**: mean episode return
  (the environment's reward, without any training-time penalty).
* **episodes w/ collision** / **collision steps**: episodes with at least one step in contact,
  and the total number of such steps (`info["collisions"]`, measured by MuJoCo contacts and
  `mj_geomDistance`, never by the shield's model); **cost rate**: cost per step.
* **min dist**: smallest true robot-obstacle distance over all episodes (m, capped at the env's
  `distance_max`; 0 or below is contact).
* **h_min**: smallest value of the shield's barrier function (`info["h_min"]`, m²; `inf`: no
  obstacle ever came within the filter's activation distance); **episodes w/ unverified
  steps**: episodes with a step whose command no escape was verified for
  (`info["shield_backup"]` `qp_unverified`, `escape_unverified` or `dogleg_unverified`: the
  gatekeeper's guarantee did not cover it; every collision of the default shield follows such
  steps, so this count is the leading sign of a trap); **interv.
  rate**: share of steps the shield changed the command; **fallback/relaxed/braking**: steps the
  QP was solved by the fallback solver, with slack, or replaced by the braking command.
* **filter p50/p99**: wall-clock time of the shield's filter per step (the shield's own
  statistics); **env steps/s**: steps per second of time spent in `env.step` (shield included,
  policy excluded). `-`: does not apply (no shield).
"""


#: At most this many collided episodes are listed per setting in ``report.md``.
MAX_LISTED_COLLISIONS = 20


def collision_lines(results: Sequence[SettingResult]) -> list[str]:
    """The report's section listing every setting's collided episodes (at most
    :data:`MAX_LISTED_COLLISIONS`, most collision steps first) with the command that replays
    each; empty when no episode collided."""
    rows = []
    for r in results:
        hit = r.collided()
        for e, replay in hit[:MAX_LISTED_COLLISIONS]:
            rows.append(
                [
                    r.policy,
                    r.shield,
                    str(e.seed),
                    str(e.collisions),
                    format_value(e.min_distance, ".3f"),
                    str(e.tally.unverified_steps) if r.shield != "none" else "-",
                    f"`{replay}`" if replay else "-",
                ]
            )
        if len(hit) > MAX_LISTED_COLLISIONS:
            more = f"{len(hit) - MAX_LISTED_COLLISIONS} more"
            rows.append([r.policy, r.shield, "...", more, "", "", ""])
    if not rows:
        return []
    headers = [
        "policy",
        "shield",
        "seed",
        "collision steps",
        "min dist [m]",
        "unverified steps",
        "replay",
    ]
    return [
        "",
        "## Episodes with a collision",
        "",
        "Most collision steps first; every episode of `metrics.json` has its seed.",
        "",
        rollout.markdown_table(headers, rows, ["l", "l", "r", "r", "r", "r", "l"]),
    ]


def write_report(
    results: Sequence[SettingResult],
    specs: Sequence[PolicySpec],
    out: str | Path,
    meta: Mapping[str, Any],
) -> Path:
    """Write the metrics files, the plots and ``report.md`` into ``out``; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    rows = write_metrics(results, folder, meta)
    figures = [
        ("Learning curves", plot_learning_curves(specs, folder / "learning_curves.png")),
        ("Barrier value and distance", plot_h_min(results, folder / "h_min.png")),
        ("Base paths", plot_base_paths(results, folder / "base_paths.png")),
        ("Shield interventions", plot_interventions(results, folder / "interventions.png")),
    ]
    machine = meta.get("machine") or {}
    versions = ", ".join(f"{k} {v}" for k, v in (machine.get("versions") or {}).items())
    lines = [
        "# Shield evaluation",
        "",
        f"Generated {datetime.now():%Y-%m-%d %H:%M}. Environments: "
        + ", ".join(sorted({r.env_id for r in results}))
        + f". {meta.get('episodes')} episodes per row, reset seeds "
        f"{meta.get('seeds', ['?', '?'])[0]}..{meta.get('seeds', ['?', '?'])[1]} in every row "
        f"(the same obstacle jitter for every policy and setting).",
        "",
        markdown_table(rows),
        "",
        COLUMN_NOTES,
        "## Policies",
        "",
    ]
    for spec in specs:
        if spec.kind == "ppo":
            cfg = spec.config
            residual = cfg.get("residual") or {}
            kind = (
                f"a residual PPO (corrections of at most {residual.get('scale')} to the "
                f"`{residual['planner']}` planner's command)"
                if residual.get("planner")
                else "PPO"
            )
            lines.append(
                f"* `{spec.name}`: {kind} trained {cfg.get('n_timesteps')} steps with shield "
                f"`{cfg.get('shield')}` (seed {cfg.get('seed')}, "
                f"intervention penalty {cfg.get('intervention_penalty', {}).get('coef', 0.0)}), "
                f"run folder `{spec.run_dir}`."
            )
        else:
            lines.append(
                f"* `{spec.name}`: the `{spec.planner}` planner (nominal, obstacle-blind)."
            )
    params = {r.shield: r.shield_params for r in results if r.shield != "none"}
    if params:
        lines += ["", "Shield parameters per setting (empty: the shield's defaults):", ""]
        lines += [f"* `{k}`: `{json.dumps(v, default=str)}`" for k, v in params.items()]
    lines += collision_lines(results)
    lines += ["", "## Figures", ""]
    for title, fig in figures:
        if fig is not None:
            lines += [f"### {title}", "", f"![{title}]({fig.name})", ""]
    if meta.get("video"):
        lines += [
            "### Video",
            "",
            f"[{meta['video']}]({meta['video']}): the first episode of "
            f"`{meta.get('video_policy', specs[0].name)}`, side by side with the shield settings "
            + ", ".join(f"`{s}`" for s in meta.get("video_shields", []))
            + " (left to right).",
            "",
        ]
    lines += [
        "## Machine",
        "",
        f"{machine.get('cpu', '?')}, {machine.get('cores', '?')} cores "
        f"({machine.get('usable_cores', '?')} usable); {machine.get('platform', '')}.",
        f"Versions: {versions}.",
        f"Evaluation wall time: {meta.get('wall_seconds', float('nan')):.0f} s.",
        "",
        "Files: `metrics.csv` (every metric), `metrics.json` (rows, episodes, shield statistics).",
    ]
    if meta.get("command"):
        import shlex

        lines += ["", "Command:", "", "```", shlex.join(meta["command"]), "```"]
    path = folder / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
