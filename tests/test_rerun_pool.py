"""training.rerun_pool on hand-made report folders: the seeds of the unverified scenes, the
pooled comparison (the baseline's records standing in where nothing was rerun), its checks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from training import rerun_pool as rp


def record(seed: int, variant: str, *, collided=False, unverified=0, steps=100, tier="hard"):
    return {
        "tier": tier,
        "seed": seed,
        "variant": variant,
        "success": not collided,
        "collided": collided,
        "collision_steps": 3 if collided else 0,
        "timed_out": False,
        "steps": steps,
        "min_distance": 0.05,
        "h_min": float("nan") if seed == 4 else 0.01,
        "infeasible_steps": 0,
        "backup_steps": 0,
        "unverified_steps": unverified,
    }


def write_run(folder: Path, records: list[dict]) -> Path:
    folder.mkdir(parents=True)
    text = "".join(json.dumps(r).replace("NaN", "null") + "\n" for r in records)
    (folder / "episodes.jsonl").write_text(text, encoding="utf-8")
    return folder


@pytest.fixture
def baseline(tmp_path) -> Path:
    # seeds 0-5 of the hard tier; 1, 2 and 5 had unverified steps; 1 and 5 collided. A second
    # variant in the same run must be told apart by its label.
    runs = [
        record(s, "rdcbf", collided=s in (1, 5), unverified=9 * (s in (1, 2, 5))) for s in range(6)
    ]
    runs += [record(s, "rdcbf:gamma=2", collided=True) for s in range(6)]
    return write_run(tmp_path / "base", runs)


def test_seeds_of_the_unverified_scenes(baseline, tmp_path, capsys):
    out = tmp_path / "seeds.txt"
    rp.main(["seeds", f"{baseline}:rdcbf", "--tier", "hard", "--out", str(out)])
    assert out.read_text("utf-8").split() == ["--seeds", "1", "2", "5"]
    with pytest.raises(SystemExit):
        rp.main(["seeds", str(baseline), "--tier", "hard", "--out", str(out)])
    assert "name one as" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rp.main(["seeds", f"{baseline}:nope", "--tier", "hard", "--out", str(out)])
    assert "has no variant 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rp.main(["seeds", f"{baseline}:rdcbf", "--tier", "easy", "--out", str(out)])
    assert "no easy episode with unverified_steps" in capsys.readouterr().err


def test_compare_pools_the_rerun_with_the_baseline(baseline, tmp_path, capsys):
    new = "rdcbf:backup_graded=false"
    # the rerun clears 1, keeps 5, adds 2; seed 4 (no unverified steps) reproduced, NaN and all
    rerun = write_run(
        tmp_path / "rerun",
        [
            record(1, new, unverified=4),
            record(2, new, collided=True, unverified=9),
            record(5, new, collided=True, unverified=9),
            record(4, new),
        ],
    )
    pool = tmp_path / "pool.txt"
    pool.write_text(f"{baseline}:rdcbf\n", "utf-8")
    (row,) = rp.main(["compare", f"@{pool}", "--rerun", str(rerun)])
    assert row["scenes"] == 6 and row["rerun"] == 4 and row["missing"] == 0
    assert row["collided"] == (2, 2) and row["success"] == (4, 4)
    assert row["only_baseline"] == [1] and row["only_variant"] == [2]
    assert row["p"] == 1.0 and row["differ_untouched"] == []
    printed = capsys.readouterr().out
    assert "| hard | `rdcbf:backup_graded=false` | 6 (4) | 2 -> 2 | 4 -> 4 |" in printed
    # a rerun of an untouched scene that changed is reported; unrerun unverified scenes counted
    changed = write_run(tmp_path / "changed", [record(3, new, steps=99), record(1, new)])
    (row,) = rp.compare(rp.load_baseline([f"{baseline}:rdcbf"]), rp._records(changed))
    assert row["differ_untouched"] == [3] and row["missing"] == 2
    assert "not confined to those steps" in rp.format_rows([row])
    # scenes outside the baseline are refused
    stray = write_run(tmp_path / "stray", [record(7, new)])
    with pytest.raises(SystemExit):
        rp.main(["compare", f"{baseline}:rdcbf", "--rerun", str(stray)])
    assert "outside the baseline: [7]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rp.main(["compare", f"{baseline}:rdcbf", "--rerun", str(tmp_path / "absent")])
    assert "has no episodes.jsonl" in capsys.readouterr().err


def test_touched_names_the_steps_the_change_is_confined_to(tmp_path, capsys):
    # Seeds 0-3: 0 had dogleg steps (and collided), 2 unverified ones only. A change to the
    # doglegs reruns 0 alone; a rerun of 2 that differs is then outside the confinement.
    runs = [record(s, "rdcbf", collided=s == 0, unverified=3 * (s == 2)) for s in range(4)]
    for r in runs:
        r["dogleg_steps"] = 5 * (r["seed"] == 0)
    base = write_run(tmp_path / "base", runs)
    out = tmp_path / "seeds.txt"
    rp.main(
        ["seeds", f"{base}:rdcbf", "--tier", "hard", "--out", str(out), "--touched", "dogleg_steps"]
    )
    assert out.read_text("utf-8").split() == ["--seeds", "0"]
    new = "rdcbf:backup_dogleg=false"
    rerun = write_run(tmp_path / "rerun", [record(0, new), record(2, new, unverified=4)])
    (row,) = rp.main(
        ["compare", f"{base}:rdcbf", "--rerun", str(rerun), "--touched", "dogleg_steps"]
    )
    assert row["collided"] == (1, 0) and row["only_baseline"] == [0]
    assert row["touched"] == "dogleg_steps" and row["missing"] == 0
    # The rerun records lack dogleg_steps (a field the baseline has): only shared fields count,
    # and seed 2's unverified count changed.
    assert row["differ_untouched"] == [2]
    assert "reruns without dogleg_steps that differ" in capsys.readouterr().out
    # A baseline from before the field: named, not read as zero.
    old = write_run(tmp_path / "old", [record(s, "rdcbf") for s in range(2)])
    with pytest.raises(SystemExit):
        rp.main(
            [
                "seeds",
                f"{old}:rdcbf",
                "--tier",
                "hard",
                "--out",
                str(out),
                "--touched",
                "dogleg_steps",
            ]
        )
    assert "hard 0 has no 'dogleg_steps'" in capsys.readouterr().err
    # A failed episode (no counts: the generator drew no scene) is rerun, not refused.
    failed = {"tier": "hard", "seed": 2, "variant": "rdcbf", "error": "RuntimeError: no scene"}
    with_failed = write_run(tmp_path / "failed", [record(s, "rdcbf") for s in range(2)] + [failed])
    rp.main(["seeds", f"{with_failed}:rdcbf", "--tier", "hard", "--out", str(out)])
    assert out.read_text("utf-8").split() == ["--seeds", "2"]
    again = write_run(tmp_path / "again", [{**failed, "variant": new}])
    (row,) = rp.main(["compare", f"{with_failed}:rdcbf", "--rerun", str(again)])
    assert row["collided"] == (0, 0) and row["success"] == (2, 2) and row["missing"] == 0
    with pytest.raises(SystemExit):
        rp.main(
            ["seeds", f"{old}:rdcbf", "--tier", "hard", "--out", str(out), "--touched", "steps"]
        )
    assert "invalid choice: 'steps'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="touched must be one of"):
        rp.compare(rp.load_baseline([f"{old}:rdcbf"]), [], touched="steps")
