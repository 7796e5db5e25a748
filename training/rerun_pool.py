"""A paired comparison of a change to the shield's unverified escape, at a fraction of the cost.

The gatekeeper's unverified branch (docs/architecture.md §6, step 5) runs only at steps where
no escape verifies. A change confined to it leaves every episode without such a step
bit-identical, so a paired comparison over a whole range of scenes needs the new variant only
on the scenes where the baseline had unverified steps (about 5 % of hard scenes): its records
there, the baseline's records everywhere else.

A change confined to another kind of step names the record's count of those steps with
``--touched`` (default ``unverified_steps``): ``--touched dogleg_steps`` for a change to the
two-leg escapes (turning them off, say), whose episodes without a dogleg step stay
bit-identical.

Two steps, on report folders of ``training.safety_benchmark``:

    python -m training.rerun_pool seeds RUN[:LABEL] ... --tier hard --out seeds.txt
    python -m training.safety_benchmark --tiers hard @seeds.txt --variants NEW --out rerun
    python -m training.rerun_pool compare RUN[:LABEL] ... --rerun rerun

``RUN:LABEL`` names the baseline variant of each run (needed when a run holds several); a long
list of them can live in a file, one per line, passed as ``@pool.txt``. The
claim that untouched episodes stay bit-identical is the caller's to check (rerun a sample of
them with the baseline itself: ``compare`` then reports every field equal or lists the ones
that differ).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from training.safety_benchmark import EPISODE_FIELDS, TIMING_FIELDS, mcnemar_p, read_episodes

MODULE = "training.rerun_pool"

#: The fields of an episode record that a rerun must reproduce to the bit: every outcome the
#: benchmark records, not the scene's name, the labels, the timings or the replay command.
SAME_FIELDS: tuple[str, ...] = tuple(
    f
    for f in EPISODE_FIELDS
    if f not in TIMING_FIELDS
    and f not in ("tier", "family", "seed", "variant", "planner", "scenario", "error", "replay")
)


def _records(folder: Path) -> list[dict[str, Any]]:
    path = folder / "episodes.jsonl"
    if not path.is_file():
        raise ValueError(f"{folder} has no episodes.jsonl (not a safety_benchmark report folder)")
    return read_episodes(path)


def load_baseline(specs: Sequence[str]) -> dict[tuple[str, int], dict[str, Any]]:
    """The baseline's records by ``(tier, seed)`` from ``RUN[:LABEL]`` specs (a later run's
    record of the same scene replaces an earlier one's)."""
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for spec in specs:
        folder, _, label = spec.partition(":")
        records = _records(Path(folder))
        labels = sorted({str(r["variant"]) for r in records})
        if not label:
            if len(labels) != 1:
                raise ValueError(f"{folder} holds variants {labels}: name one as {folder}:LABEL")
            label = labels[0]
        elif label not in labels:
            raise ValueError(f"{folder} has no variant {label!r}; it holds {labels}")
        for r in records:
            if r["variant"] == label:
                out[(str(r["tier"]), int(r["seed"]))] = r
    return out


#: The record counts ``--touched`` may name: the steps a change is confined to.
TOUCHED_FIELDS: tuple[str, ...] = ("unverified_steps", "dogleg_steps")


def _check_touched(touched: str) -> None:
    if touched not in TOUCHED_FIELDS:
        raise ValueError(f"touched must be one of {TOUCHED_FIELDS}, got {touched!r}")


def _touched(record: Mapping[str, Any], touched: str) -> bool:
    """Whether the baseline's ``record`` has a step of the kind ``touched`` counts. A failed
    episode (``error`` set: the generator drew no scene, say) counts nothing and says nothing
    about its steps, so it is always rerun."""
    if record.get("error"):
        return True
    value = record.get(touched)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        raise ValueError(
            f"baseline record {record.get('tier')} {record.get('seed')} has no {touched!r} "
            "(a run from before the field was recorded): rerun the baseline"
        )
    return value > 0


def unverified_seeds(
    baseline: Mapping[tuple[str, int], Mapping[str, Any]],
    tier: str,
    touched: str = "unverified_steps",
) -> list[int]:
    """The seeds of ``tier`` whose baseline episode had a step ``touched`` counts (by default
    unverified steps), in order."""
    _check_touched(touched)
    return sorted(s for (t, s), r in baseline.items() if t == tier and _touched(r, touched))


def compare(
    baseline: Mapping[tuple[str, int], Mapping[str, Any]],
    rerun: Sequence[Mapping[str, Any]],
    touched: str = "unverified_steps",
) -> list[dict[str, Any]]:
    """Per tier and rerun variant, over every baseline scene of the tier: the baseline's and the
    variant's collided, success and timeout counts, the seeds only one of them collided in and
    McNemar's exact p of that split, how many of the baseline's touched scenes (a step that
    ``touched`` counts: by default an unverified one) the rerun lacks, and the reruns of
    untouched scenes that differ from the baseline in a field of :data:`SAME_FIELDS` both
    records have (for a change confined to the touched steps, none)."""
    _check_touched(touched)
    rows = []
    for tier, variant in dict.fromkeys((str(r["tier"]), str(r["variant"])) for r in rerun):
        mine = {int(r["seed"]): r for r in rerun if r["tier"] == tier and r["variant"] == variant}
        seeds = sorted(s for (t, s) in baseline if t == tier)
        if not seeds:
            raise ValueError(f"the baseline has no {tier} scenes for the rerun's {variant!r}")
        strays = sorted(set(mine) - set(seeds))
        if strays:
            raise ValueError(f"rerun {tier} seeds outside the baseline: {strays[:10]}")
        old = {s: baseline[(tier, s)] for s in seeds}
        new = {s: mine.get(s, old[s]) for s in seeds}
        differ = [
            s
            for s in mine
            if not _touched(old[s], touched)
            and any(
                not _same(old[s][f], mine[s][f])
                for f in SAME_FIELDS
                if f in old[s] and f in mine[s]
            )
        ]
        # A failed episode (no outcome) counts as neither collided nor a success.
        only_old = [s for s in seeds if old[s].get("collided") and not new[s].get("collided")]
        only_new = [s for s in seeds if new[s].get("collided") and not old[s].get("collided")]
        rows.append(
            {
                "tier": tier,
                "variant": variant,
                "scenes": len(seeds),
                "rerun": len(mine),
                "missing": len(set(unverified_seeds(baseline, tier, touched)) - set(mine)),
                "touched": touched,
                "collided": (_count(old, "collided"), _count(new, "collided")),
                "success": (_count(old, "success"), _count(new, "success")),
                "timeouts": (_count(old, "timed_out"), _count(new, "timed_out")),
                "only_baseline": only_old,
                "only_variant": only_new,
                "p": mcnemar_p(len(only_old), len(only_new)),
                "differ_untouched": sorted(differ),
            }
        )
    return rows


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _count(records: Mapping[int, Mapping[str, Any]], field: str) -> int:
    return sum(bool(r.get(field)) for r in records.values())


def format_rows(rows: Sequence[Mapping[str, Any]]) -> str:
    """The comparison as a markdown table and the seeds behind it."""
    lines = [
        "| tier | variant | scenes (rerun) | collided | success | timeouts | McNemar p |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for r in rows:
        pair = {k: f"{r[k][0]} -> {r[k][1]}" for k in ("collided", "success", "timeouts")}
        lines.append(
            f"| {r['tier']} | `{r['variant']}` | {r['scenes']} ({r['rerun']}) | "
            f"{pair['collided']} | {pair['success']} | {pair['timeouts']} | {r['p']:.3g} |"
        )
        notes.append(
            f"- {r['tier']} `{r['variant']}`: collided only with the baseline "
            f"{r['only_baseline']}, only with the variant {r['only_variant']}"
        )
        kind = r.get("touched", "unverified_steps")
        if r["missing"]:
            notes.append(f"  - {r['missing']} of the baseline's scenes with {kind} not rerun yet")
        if r["differ_untouched"]:
            notes.append(
                f"  - reruns without {kind} that differ from the baseline: "
                f"{r['differ_untouched'][:20]} (the change is not confined to those steps)"
            )
    return "\n".join([*lines, "", *notes])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"python -m {MODULE}",
        description=__doc__.split("\n")[0],
        # A long pool of baseline runs lives in a file, one RUN[:LABEL] per line: @pool.txt.
        fromfile_prefix_chars="@",
    )
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser(
        "seeds", help="write the baseline's touched (by default unverified) scenes as an @file"
    )
    s.add_argument("runs", nargs="+", metavar="RUN[:LABEL]")
    s.add_argument("--tier", required=True)
    s.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("compare", help="the pooled paired comparison")
    c.add_argument("runs", nargs="+", metavar="RUN[:LABEL]")
    c.add_argument("--rerun", nargs="+", type=Path, required=True, metavar="DIR")
    for command in (s, c):
        command.add_argument(
            "--touched",
            choices=TOUCHED_FIELDS,
            default="unverified_steps",
            help="the record's count of the steps the change is confined to (default "
            "unverified_steps; dogleg_steps for a change to the two-leg escapes)",
        )
    return p


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]] | Path:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        baseline = load_baseline(args.runs)
        if args.command == "seeds":
            seeds = unverified_seeds(baseline, args.tier, args.touched)
            if not seeds:
                raise ValueError(f"the baseline has no {args.tier} episode with {args.touched}")
            args.out.write_text("--seeds\n" + "\n".join(map(str, seeds)) + "\n", "utf-8")
            print(f"{len(seeds)} seeds -> {args.out}")
            return args.out
        rerun = [r for folder in args.rerun for r in _records(folder)]
        rows = compare(baseline, rerun, args.touched)
    except ValueError as err:
        parser.error(str(err))
    print(format_rows(rows))
    return rows


if __name__ == "__main__":
    main()
