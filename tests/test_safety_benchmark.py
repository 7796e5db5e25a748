"""Safety benchmark: the CLI end to end on a stand-in generator (scenario A per seed), the same
records with two worker processes, variant labels and their errors, the Wilson interval, the
aggregation on hand-made records, failures and Ctrl-C reported, the replay command runs."""

from __future__ import annotations

import csv
import json
import math
import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from safe_env import _rdcbf
from training import safety_benchmark as sb

SCENARIO_A = Path(__file__).resolve().parents[1] / "safe_env" / "scenarios" / "scenario_a.yaml"
DIFFICULTIES = ("easy", "hard", "extreme")
FAMILIES = ("approach", "crossing")
TINY = ["--scenarios", "1", "--max-steps", "40", "--no-progress"]
VARIANTS = ["--variants", "none", "rdcbf", "rdcbf:gamma=20"]


def fake_generate(
    seed: int, difficulty: str = "easy", family: str | None = None, *, obstacle_speed: float = 1.0
) -> dict:
    """Stand-in for safe_env.generator.generate_scenario: scenario A, faster per tier (and
    ``obstacle_speed`` times that).

    Module level, so that spawned worker processes can import it.
    """
    d = yaml.safe_load(SCENARIO_A.read_text(encoding="utf-8"))
    d["name"] = f"standin_{difficulty}_{family or 'approach'}_{seed}"
    d["obstacle_speed"] = {"easy": 0.3, "hard": 0.5, "extreme": 0.8}[difficulty] * obstacle_speed
    return d


def failing_generate(seed: int, difficulty: str = "easy", family: str | None = None) -> dict:
    if seed == 1:
        raise ValueError("no scenario for seed 1")
    return fake_generate(seed, difficulty, family)


def interrupted_generate(seed: int, difficulty: str = "easy", family: str | None = None) -> dict:
    if seed == 1:
        raise KeyboardInterrupt
    return fake_generate(seed, difficulty, family)


@pytest.fixture
def standin(monkeypatch):
    """The stand-in generator in place of safe_env.generator; returns a setter for another."""

    def use(generate=fake_generate):
        monkeypatch.setattr(sb, "load_generator", lambda: (generate, DIFFICULTIES, FAMILIES))

    use()
    return use


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def reverse_log(folder: Path) -> None:
    """Reverses a run's ``episodes.jsonl``, as if its workers had finished in the other order."""
    log = folder / "episodes.jsonl"
    log.write_text("".join(reversed(log.read_text(encoding="utf-8").splitlines(True))))


def without_timing(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in sb.TIMING_FIELDS} for r in rows]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory) -> Path:
    """One tiny CLI run, one worker: 2 tiers x 1 scenario x 3 variants."""
    out = tmp_path_factory.mktemp("safety") / "one"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sb, "load_generator", lambda: (fake_generate, DIFFICULTIES, FAMILIES))
        path = sb.main([*TINY, *VARIANTS, "--tiers", "easy", "hard", "--out", str(out)])
    assert path == out / "report.md"
    return out


# ------------------------------------------------------------------------------------ CLI


def test_cli_writes_every_file_with_the_right_columns(cli_run):
    for name in (
        "report.md",
        "episodes.csv",
        "cells.csv",
        "paired.csv",
        "results.json",
        "collision_rate.png",
    ):
        assert (cli_run / name).is_file(), name
    episodes = read_csv(cli_run / "episodes.csv")
    assert list(episodes[0])[: len(sb.EPISODE_FIELDS)] == list(sb.EPISODE_FIELDS)
    order = [(r["tier"], r["seed"], r["variant"]) for r in episodes]
    assert order == [
        (t, "0", v) for t in ("easy", "hard") for v in ("none", "rdcbf", "rdcbf:gamma=20")
    ]
    assert all(r["error"] == "" and int(r["steps"]) == 40 for r in episodes)
    assert all(r["timed_out"] == "True" for r in episodes)  # 40 steps cannot reach the goal
    assert {r["shielded"] for r in episodes if r["variant"] == "none"} == {"False"}
    cells = read_csv(cli_run / "cells.csv")
    assert [(c["tier"], c["variant"]) for c in cells] == [
        (t, v) for t in ("easy", "hard") for v in ("none", "rdcbf", "rdcbf:gamma=20")
    ]
    for key in (
        "planner",
        "episodes",
        "failed",
        "collided",
        "collided_rate",
        "collided_lo",
        "collided_hi",
        "collision_steps",
        "success_rate",
        "safe_success_rate",
        "timeouts",
        "infeasible_rate",
        "backup_rate",
        "min_distance",
        "min_distance_median",
        "h_min",
        "filter_us_p50",
        "filter_us_p99",
        "filter_us_max",
        "core_us_max",
    ):
        assert key in cells[0], key
    # JSON without NaN (null instead), the records and the cells in it.
    text = (cli_run / "results.json").read_text(encoding="utf-8")
    result = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in results.json"))
    assert len(result["episodes"]) == 6 and len(result["cells"]) == 6
    assert result["meta"]["status"] == "complete"
    assert result["episodes"][0]["h_min"] is None  # unshielded
    assert math.isfinite(result["episodes"][1]["filter_us_p50"])
    assert len((cli_run / "episodes.jsonl").read_text().splitlines()) == 6
    report = (cli_run / "report.md").read_text(encoding="utf-8")
    for text in (
        "--max-steps 40",
        "CPUs",
        "## Tier `easy`",
        "## Tier `hard`",
        "Worst episodes",
        "## Paired against `none`",
    ):
        assert text in report, text
    paired = read_csv(cli_run / "paired.csv")
    assert [(r["tier"], r["reference"], r["variant"]) for r in paired] == [
        (t, "none", v) for t in ("easy", "hard") for v in ("rdcbf", "rdcbf:gamma=20")
    ]
    assert all(r["pairs"] == "1" for r in paired) and len(result["paired"]) == 4


def test_two_workers_give_the_same_records(cli_run, tmp_path, standin):
    out = tmp_path / "two"
    sb.main([*TINY, *VARIANTS, "--tiers", "easy", "hard", "--out", str(out), "--workers", "2"])
    one = without_timing(read_csv(cli_run / "episodes.csv"))
    two = without_timing(read_csv(out / "episodes.csv"))
    assert two == one


def test_replay_command_of_the_report_runs(cli_run, standin, capsys, tmp_path):
    report = (cli_run / "report.md").read_text(encoding="utf-8")
    command = re.search(r"`(python -m training\.safety_benchmark --replay [^`]+)`", report)[1]
    argv = shlex.split(command)
    assert argv[:4] == ["python", "-m", "training.safety_benchmark", "--replay"]
    record = sb.main(argv[3:])
    printed = capsys.readouterr().out
    assert "steps" in printed and record["variant"] in printed
    listed = next(r for r in read_csv(cli_run / "episodes.csv") if r["replay"] == command)
    assert record["steps"] == int(listed["steps"])
    assert record["collision_steps"] == int(listed["collision_steps"])
    assert record["min_distance"] == pytest.approx(float(listed["min_distance"]), abs=1e-12)


def test_replay_detail_prints_every_step_of_the_window(standin, capsys):
    record = sb.main(["--replay", "hard", "0", "rdcbf", "--max-steps", "12", "--detail", "3:5"])
    printed = capsys.readouterr().out
    assert record["steps"] == 12
    lines = printed.splitlines()
    head = next(k for k, line in enumerate(lines) if line.split()[:2] == ["step", "status"])
    rows = lines[head + 1 :]
    assert [int(r.split()[0]) for r in rows] == [3, 4, 5]
    for row in rows:
        # status and what the backup check did, a closest pair of MuJoCo's, base (x, y) and
        # both commands
        assert row.split()[1] in {"solved", "fallback", "relaxed", "braking", "backup"}
        assert row.split()[2] in _rdcbf.BACKUP_USES
        assert "/" in row and row.count("(") == 3


def test_detail_arguments_are_checked(standin):
    for bad, match in (
        ("5", "FIRST:LAST"),
        ("a:b", "FIRST:LAST"),
        ("6:2", "1 <= FIRST <= LAST"),
        ("0:3", "1 <= FIRST <= LAST"),
    ):
        with pytest.raises(ValueError, match=match):
            sb.parse_detail(bad)
        with pytest.raises(SystemExit):
            sb.main(["--replay", "easy", "0", "rdcbf", "--detail", bad])
    with pytest.raises(SystemExit):
        sb.main([*TINY, "--detail", "1:2"])


def test_replay_explain_prints_the_escapes_of_each_step_asked(standin, capsys):
    record = sb.main(
        ["--replay", "hard", "0", "rdcbf", "--max-steps", "8", "--explain", "2", "5", "30"]
    )
    printed = capsys.readouterr().out
    assert record["steps"] == 8
    for k in (2, 5):
        head = printed.index(f"step {k}: the escapes from now")
        table = printed[head:].split("\n\n")[0].splitlines()[2:]
        # The full candidate set (16 directions and standing still), plus the committed slot
        # when there is one, each with its verdict; a verified escape names no blocker.
        assert len(table) in (17, 18)
        for row in table:
            # #, (vx, vy), slot, verified, survival, clearance, stops at, reserve, share,
            # depth, blocker
            fields = row.split()
            assert fields[1].startswith("(") and fields[4] in {"yes", "no"}, row
            # An escape that keeps the reserve verifies (or stops short) over the horizon too.
            assert fields[8] in {"yes", "no"}, row
            if fields[8] == "yes":
                assert fields[4] == "yes" or fields[7] != "-", row
            fixed, moving = map(float, fields[-2].split("/"))
            assert fixed >= 0.0 and moving >= 0.0, row
            if fields[4] == "yes":
                assert fields[-1] == "-"
    assert "step 30: past the episode's end (8 steps)" in printed


def test_explain_arguments_are_checked(standin):
    for argv in (
        ["--replay", "easy", "0", "none", "--explain", "3"],  # no shield to explain
        ["--replay", "easy", "0", "rdcbf", "--explain", "0"],
        [*TINY, "--explain", "3"],  # not a replay
    ):
        with pytest.raises(SystemExit):
            sb.main(argv)


def test_replay_with_a_video_at_tiny_size(standin, tmp_path, capsys):
    record = sb.main(
        ["--replay", "easy", "0", "rdcbf", "--max-steps", "6", "--video", str(tmp_path / "v.mp4")]
    )
    captured = capsys.readouterr()
    # Either a video was written or the reason rendering is unavailable was printed.
    assert (record.get("video") and Path(record["video"]).is_file()) or (
        "video skipped" in captured.err
    )


def test_failed_episode_is_reported_with_its_replay_command(standin, tmp_path):
    standin(failing_generate)
    out = tmp_path / "fail"
    sb.main(
        [*TINY, "--scenarios", "2", "--tiers", "easy", "--variants", "rdcbf", "--out", str(out)]
    )
    rows = read_csv(out / "episodes.csv")
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert rows[0]["error"] == "" and "no scenario for seed 1" in rows[1]["error"]
    cells = read_csv(out / "cells.csv")
    assert (cells[0]["episodes"], cells[0]["failed"]) == ("1", "1")
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "Failed episodes (1)" in report
    assert "--replay easy 1 rdcbf --max-steps 40" in report
    failures = json.loads((out / "results.json").read_text())["failures"]
    assert "ValueError" in failures[0]["traceback"]


def test_ctrl_c_writes_the_partial_results(standin, tmp_path):
    standin(interrupted_generate)
    out = tmp_path / "partial"
    # One worker, in order: seed 2 never starts (a pool may have finished it before seed 1).
    argv = [*TINY, "--scenarios", "3", "--tiers", "easy", "--variants", "none", "--workers", "1"]
    with pytest.raises(SystemExit) as exc:
        sb.main([*argv, "--out", str(out)])
    assert exc.value.code == 130
    assert [r["seed"] for r in read_csv(out / "episodes.csv")] == ["0"]
    assert "Partial results: interrupted (Ctrl-C)" in (out / "report.md").read_text()


def test_families_run_every_family_per_seed(standin, tmp_path):
    out = tmp_path / "fam"
    argv = [*TINY, "--tiers", "easy", "--variants", "none", "--families", *FAMILIES]
    sb.main([*argv, "--out", str(out)])
    rows = read_csv(out / "episodes.csv")
    assert [(r["seed"], r["family"]) for r in rows] == [("0", "approach"), ("0", "crossing")]
    assert rows[1]["scenario"] == "standin_easy_crossing_0"
    assert "--family crossing" in rows[1]["replay"]
    tasks = sb.build_tasks(["easy"], 2, [sb.parse_variant("none")], families=FAMILIES)
    assert [(t.seed, t.family) for t in tasks] == [
        (0, "approach"),
        (0, "crossing"),
        (1, "approach"),
        (1, "crossing"),
    ]


def test_seeds_run_exactly_the_chosen_scenes(standin, tmp_path, capsys):
    base = ["--max-steps", "40", "--no-progress", "--tiers", "easy", "--variants", "none"]
    out = tmp_path / "chosen"
    sb.main([*base, "--seeds", "7", "3", "--out", str(out)])
    rows = read_csv(out / "episodes.csv")
    assert [r["seed"] for r in rows] == ["7", "3"]
    assert [r["scenario"] for r in rows] == ["standin_easy_approach_7", "standin_easy_approach_3"]
    assert "(seeds chosen: 7, 3)" in (out / "report.md").read_text(encoding="utf-8")
    # a long list from a file, one argument per line
    listed = tmp_path / "seeds.txt"
    listed.write_text("--seeds\n" + "\n".join(map(str, range(20, 30))) + "\n", encoding="utf-8")
    tasks_seen = []
    real_run = sb.run_benchmark

    def counting(tasks, out, **kwargs):
        tasks_seen.extend(t.seed for t in tasks)
        return real_run(tasks[:1], out, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sb, "run_benchmark", counting)
        sb.main([*base, f"@{listed}", "--out", str(tmp_path / "file")])
    assert tasks_seen == list(range(20, 30))
    assert "10 chosen: 20, 21, ..., 29" in (tmp_path / "file" / "report.md").read_text("utf-8")
    capsys.readouterr()
    for bad, message in (
        (["--seeds", "1", "--scenarios", "2"], "--seeds excludes --scenarios and --seed-offset"),
        (["--seeds", "1", "--seed-offset", "0"], "--seeds excludes --scenarios and --seed-offset"),
        (["--seeds", "4", "5", "4"], "--seeds given twice: [4]"),
        (["--scenarios", "0"], "--scenarios must be >= 1, got 0"),
    ):
        with pytest.raises(SystemExit):
            sb.main([*base, *bad, "--out", str(tmp_path / "never")])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


# ------------------------------------------------------------------------------------ labels


def test_parse_value():
    assert sb.parse_value("true") is True and sb.parse_value("False") is False
    assert sb.parse_value("20") == 20 and isinstance(sb.parse_value("20"), int)
    assert sb.parse_value("2.5") == 2.5 and sb.parse_value("1e-3") == 1e-3
    assert sb.parse_value(" none ") == "none"


def test_parse_variant():
    assert sb.parse_variant("none") == sb.Variant("none", None)
    assert sb.parse_variant("RDCBF") == sb.Variant("rdcbf", "rdcbf")
    v = sb.parse_variant("rdcbf:gamma=20")
    assert (v.label, v.shield, v.shield_params) == ("rdcbf:gamma=20", "rdcbf", {"gamma": 20})
    v = sb.parse_variant("dcbf: gamma = 2.5 , self_collision=false")
    assert v.shield_params == {"gamma": 2.5, "self_collision": False}
    assert v.label == "dcbf:gamma=2.5,self_collision=false"
    assert sb.parse_variant(v.label) == v  # labels round-trip (the replay command uses them)


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("bogus", "'bogus'"),
        ("bogus:gamma=1", "unknown shield"),
        ("none:gamma=1", "no parameters"),
        ("rdcbf:", "no parameters after"),
        ("rdcbf:gamma", "expected key=value"),
        ("rdcbf:gamma=", "expected key=value"),
        ("rdcbf:nonsense=1", "unknown shield parameter 'nonsense'"),
        ("rdcbf:variant=cbf", "unknown shield parameter 'variant'"),
        ("rdcbf:gamma=1,gamma=2", "given twice"),
        ("rdcbf:gamma=-1", "gamma"),
        ("rdcbf:gamma=abc", "gamma"),
    ],
)
def test_parse_variant_errors_name_the_label(label, message):
    with pytest.raises(ValueError, match="variant") as err:
        sb.parse_variant(label)
    assert message in str(err.value) and repr(label) in str(err.value)


def test_bad_labels_fail_before_any_run(standin, tmp_path, capsys):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        sb.main([*TINY, "--variants", "none", "rdcbf:gamma=oops", "--out", str(out)])
    assert exc.value.code == 2
    assert "rdcbf:gamma=oops" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit):
        sb.main([*TINY, "--variants", "none", "none", "--out", str(out)])
    for argv in (["--tiers", "medium"], ["--families", "nope"], ["--video", "x.mp4"]):
        with pytest.raises(SystemExit):
            sb.main([*TINY, "--variants", "none", "--out", str(out), *argv])
        assert repr(argv[1]) in capsys.readouterr().err
    assert not out.exists()


def test_obstacle_speed_reaches_the_scenarios_and_the_replay_command(standin, tmp_path, capsys):
    seen = []

    def recording(seed, difficulty="easy", family=None, **kwargs):
        seen.append(kwargs)
        return fake_generate(seed, difficulty, family, **kwargs)

    standin(recording)
    out = tmp_path / "fast"
    sb.main([*TINY, "--tiers", "easy", "--variants", "rdcbf", "--obstacle-speed", "1.5",
             "--out", str(out)])  # fmt: skip
    assert seen == [{"obstacle_speed": 1.5}]
    (row,) = read_csv(out / "episodes.csv")
    assert row["replay"].endswith("--obstacle-speed 1.5")
    assert "obstacle speeds x1.5" in (out / "report.md").read_text(encoding="utf-8")
    # the replay asks the generator for the same scenario
    record = sb.main(shlex.split(row["replay"])[3:])
    assert seen[-1] == {"obstacle_speed": 1.5}
    assert record["steps"] == int(row["steps"])
    # the default asks for the generator's own scenarios
    sb.main([*TINY, "--tiers", "easy", "--variants", "none", "--out", str(tmp_path / "plain")])
    assert seen[-1] == {}
    capsys.readouterr()
    for bad in ("0", "-1", "nan"):
        with pytest.raises(SystemExit):
            sb.main([*TINY, "--obstacle-speed", bad, "--out", str(tmp_path / "never")])
        assert "--obstacle-speed must be a positive number" in capsys.readouterr().err


def test_default_variants_are_valid_labels():
    labels = [v.label for v in sb.parse_variants(sb.DEFAULT_VARIANTS)]
    assert labels == ["none", "rdcbf:feasibility=none", "rdcbf"]


# ------------------------------------------------------------------------------- statistics


def test_wilson_interval_known_values():
    lo, hi = sb.wilson_interval(0, 500)
    assert lo == 0.0 and hi == pytest.approx(0.007624, abs=2e-6)
    lo, hi = sb.wilson_interval(500, 500)
    assert hi == 1.0 and lo == pytest.approx(1.0 - 0.007624, abs=2e-6)
    # Published 95 % Wilson intervals (4 decimals).
    assert sb.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert sb.wilson_interval(1, 10) == pytest.approx((0.0179, 0.4042), abs=1e-4)
    assert sb.wilson_interval(3, 3) == (pytest.approx(0.4385, abs=1e-4), 1.0)
    assert sb.wilson_interval(2, 7, z=0.0) == pytest.approx((2 / 7, 2 / 7))
    assert all(math.isnan(x) for x in sb.wilson_interval(0, 0))
    for k, n in ((-1, 5), (6, 5)):
        with pytest.raises(ValueError):
            sb.wilson_interval(k, n)


def record(**kw: Any) -> dict[str, Any]:
    base = {
        "tier": "easy",
        "family": "",
        "seed": 0,
        "variant": "rdcbf",
        "planner": "goal",
        "scenario": "s",
        "shielded": True,
        "success": True,
        "collided": False,
        "collision_steps": 0,
        "timed_out": False,
        "steps": 100,
        "min_distance": 0.3,
        "h_min": 0.1,
        "infeasible_steps": 0,
        "backup_steps": 0,
        "unverified_steps": 0,
        "dogleg_steps": 0,
        "status_solved": 100,
        "filter_us_p50": 10.0,
        "filter_us_p99": 30.0,
        "filter_us_max": 90.0,
        "core_us_max": 60.0,
        "error": "",
        "replay": "r",
    }
    return {**base, **kw}


def test_aggregation_on_hand_made_records():
    records = [
        record(seed=0, collided=True, collision_steps=4, success=False, min_distance=-0.02),
        record(
            seed=1,
            infeasible_steps=10,
            backup_steps=5,
            unverified_steps=3,
            dogleg_steps=2,
            status_backup=5,
            filter_us_p50=20.0,
            filter_us_max=4000.0,
            core_us_max=3500.0,
        ),
        record(seed=2, steps=200, timed_out=True, success=False, h_min=math.inf),
        record(seed=3, error="ValueError: x", steps=0, filter_us_max=9000.0),
        record(variant="none", shielded=False, h_min=math.nan, filter_us_p50=math.nan),
        record(tier="hard", collided=True, collision_steps=1, min_distance=0.0),
    ]
    cells = sb.aggregate(records)
    assert [(c["tier"], c["variant"]) for c in cells] == [
        ("easy", "rdcbf"),
        ("easy", "none"),
        ("hard", "rdcbf"),
    ]
    c = cells[0]
    assert (c["episodes"], c["failed"], c["collided"], c["collision_steps"]) == (3, 1, 1, 4)
    assert c["collided_rate"] == pytest.approx(1 / 3)
    assert (c["collided_lo"], c["collided_hi"]) == pytest.approx(sb.wilson_interval(1, 3))
    assert (c["success"], c["timeouts"], c["steps"], c["shielded_steps"]) == (1, 1, 400, 400)
    assert (c["safe_success"], c["safe_success_rate"]) == (1, pytest.approx(1 / 3))
    hard = cells[2]
    assert (hard["success"], hard["safe_success"]) == (1, 0)
    assert c["infeasible_rate"] == pytest.approx(10 / 400)
    assert c["backup_rate"] == pytest.approx(5 / 400) and c["status_backup"] == 5
    assert (c["unverified_steps"], c["unverified_episodes"]) == (3, 1)
    assert c["unverified_rate"] == pytest.approx(3 / 400) and c["dogleg_steps"] == 2
    assert sb._unverified_text(c) == "0.75% (1)"
    assert c["min_distance"] == -0.02 and c["min_distance_median"] == pytest.approx(0.3)
    assert c["h_min"] == 0.1 and c["h_min_median"] == pytest.approx(0.1)
    assert c["filter_us_p50"] == pytest.approx(10.0)
    # The slowest step of any episode, not a median: the failed episode's is left out.
    assert (c["filter_us_max"], c["core_us_max"]) == (4000.0, 3500.0)
    none = cells[1]
    assert none["shielded_steps"] == 0 and math.isnan(none["infeasible_rate"])
    assert math.isnan(none["h_min"]) and math.isnan(none["filter_us_p50"])
    worst = sb.worst_episodes(records, k=3)
    assert [(r["tier"], r["seed"]) for r in worst] == [("easy", 0), ("hard", 0), ("easy", 1)]
    assert all(not r["error"] for r in sb.worst_episodes(records))
    # A run from before the column existed (merged): unknown, not zero.
    old = {k: v for k, v in record().items() if k != "unverified_steps"}
    mixed = sb.cell("easy", "rdcbf", "goal", [old, record(unverified_steps=2)])
    assert math.isnan(mixed["unverified_steps"]) and math.isnan(mixed["unverified_episodes"])
    no_dogleg = {k: v for k, v in record().items() if k != "dogleg_steps"}
    assert math.isnan(sb.cell("easy", "rdcbf", "goal", [no_dogleg, record()])["dogleg_steps"])
    assert sb._unverified_text(mixed) == "-"
    empty = sb.cell("easy", "none", "goal", [], failed=2)
    assert empty["episodes"] == 0 and math.isnan(empty["collided_rate"])


def test_mcnemar_p_is_scipys_exact_binomial_test():
    scipy_stats = pytest.importorskip("scipy.stats")
    for b, c in ((0, 0), (0, 1), (5, 4), (11, 9), (0, 8), (3, 17), (40, 60), (1, 0)):
        expected = (
            1.0
            if b + c == 0
            else scipy_stats.binomtest(min(b, c), b + c, 0.5, alternative="two-sided").pvalue
        )
        assert sb.mcnemar_p(b, c) == pytest.approx(expected, rel=1e-12), (b, c)
    with pytest.raises(ValueError, match="b=-1"):
        sb.mcnemar_p(-1, 2)


def test_paired_difference_against_the_paired_items():
    # 10 items: the reference alone has 2, the variant alone 5, both 1.
    ref = [1, 1, 0, 0, 0, 0, 0, 1, 0, 0]
    var = [0, 0, 1, 1, 1, 1, 1, 1, 0, 0]
    diffs = [v - r for r, v in zip(ref, var, strict=True)]
    n = len(diffs)
    mean = sum(diffs) / n
    var_of_mean = sum((x - mean) ** 2 for x in diffs) / n / n  # the plug-in variance
    d, lo, hi = sb.paired_difference(2, 5, n)
    assert d == pytest.approx(0.3)
    assert hi - d == pytest.approx(d - lo) == pytest.approx(1.96 * math.sqrt(var_of_mean))
    assert all(math.isnan(x) for x in sb.paired_difference(0, 0, 0))


def test_paired_comparison_pairs_the_same_scenarios():
    ref, var = "rdcbf:feasibility=none", "rdcbf"
    outcomes = {  # seed: (reference success, collided), (variant success, collided)
        0: ((True, True), (True, False)),
        1: ((True, False), (False, False)),
        2: ((False, True), (True, False)),
        3: ((True, False), (True, False)),
        4: ((False, False), (False, True)),
    }
    records = []
    for seed, (a, b) in outcomes.items():
        records.append(record(seed=seed, variant=ref, success=a[0], collided=a[1]))
        records.append(record(seed=seed, variant=var, success=b[0], collided=b[1]))
    records.append(record(seed=9, variant=var))  # no reference episode: not paired
    records.append(record(seed=5, variant=ref))
    records.append(record(seed=5, variant=var, error="ValueError: x"))  # failed: not paired
    records.append(record(seed=0, tier="hard", variant=ref, success=False))
    records.append(record(seed=0, tier="hard", variant=var))
    rows = sb.paired_comparison(records)
    assert [(r["tier"], r["variant"], r["reference"]) for r in rows] == [
        ("easy", var, ref),
        ("hard", var, ref),
    ]
    easy = rows[0]
    assert easy["pairs"] == 5
    assert (easy["success_reference"], easy["success_variant"]) == (3, 3)
    assert (easy["success_only_reference"], easy["success_only_variant"]) == (1, 1)
    assert easy["success_diff"] == 0.0 and easy["success_p"] == 1.0
    assert (easy["collided_reference"], easy["collided_variant"]) == (2, 1)
    assert (easy["collided_only_reference"], easy["collided_only_variant"]) == (2, 1)
    assert easy["collided_diff"] == pytest.approx(-0.2)
    assert easy["collided_p"] == pytest.approx(sb.mcnemar_p(2, 1))
    assert rows[1]["success_only_variant"] == 1 and rows[1]["success_diff"] == 1.0
    # Against another reference the signs turn.
    back = sb.paired_comparison(records, reference=var)
    assert back[0]["variant"] == ref and back[0]["collided_diff"] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="reference='cbf'"):
        sb.paired_comparison(records, reference="cbf")
    assert sb.paired_comparison([]) == []
    table = sb.paired_table(rows)
    assert "3 / 3 (-1 +1; +0.0 pts" in table and "2 / 1 (-2 +1; -20.0 pts" in table


def test_real_generator(tmp_path):
    out = tmp_path / "real"
    sb.main([*TINY, "--tiers", "easy", "--variants", "none", "rdcbf", "--out", str(out)])
    rows = read_csv(out / "episodes.csv")
    assert [r["error"] for r in rows] == ["", ""] and rows[0]["scenario"]


def test_video_of_the_worst_episodes(standin, tmp_path):
    out = tmp_path / "video"
    argv = [*TINY, "--tiers", "easy", "--variants", "none", "--max-steps", "6", "--video", "1"]
    sb.main([*argv, "--out", str(out)])
    report = (out / "report.md").read_text(encoding="utf-8")
    videos = (
        list((out / "videos").glob("worst01_easy_s0_none.*")) if (out / "videos").is_dir() else []
    )
    assert (videos and "[video](videos/" in report) or "Videos skipped" in report


def test_merge_keeps_the_order_families_were_asked_in(standin, tmp_path):
    """Families given out of alphabetical order come back from a merge in that order, each seed's
    episodes together, however the log had them."""
    run, merged = tmp_path / "run", tmp_path / "merged"
    families = ["crossing", "approach"]
    argv = [*TINY, "--scenarios", "2", "--tiers", "easy", "--max-steps", "2"]
    sb.main([*argv, "--variants", "none", "--families", *families, "--out", str(run)])
    reverse_log(run)
    sb.main(["--merge", str(run), "--out", str(merged)])
    rows = read_csv(merged / "episodes.csv")
    assert [(r["seed"], r["family"]) for r in rows] == [
        (seed, family) for seed in ("0", "1") for family in families
    ]


def test_merge_replaces_a_rerun_variant_and_keeps_the_others(standin, tmp_path):
    """Run two variants, rerun one into another folder: the merge has the first run's other
    variant, the rerun's episodes of the rerun one, in task order, and the paired table between
    them."""
    both, again, merged = tmp_path / "both", tmp_path / "again", tmp_path / "merged"
    argv = [*TINY, "--tiers", "easy", "--max-steps", "5"]
    sb.main([*argv, "--variants", "none", "rdcbf", "--out", str(both)])
    sb.main([*argv, "--variants", "rdcbf", "--max-steps", "3", "--out", str(again)])
    # workers finish in any order and episodes.jsonl keeps theirs: the merge restores task order
    reverse_log(both)
    assert sb.main(["--merge", str(both), str(again), "--out", str(merged)]) == merged / "report.md"
    rows = read_csv(merged / "episodes.csv")
    assert [(r["variant"], r["steps"]) for r in rows] == [("none", "5"), ("rdcbf", "3")]
    paired = read_csv(merged / "paired.csv")
    assert [(p["reference"], p["variant"]) for p in paired] == [("none", "rdcbf")]
    report = (merged / "report.md").read_text(encoding="utf-8")
    assert "--merge" in report and "## Paired against `none`" in report
    meta = json.loads((merged / "results.json").read_text(encoding="utf-8"))["meta"]
    assert len(meta["merged_from"]) == 2 and "--max-steps 3" in meta["merged_from"][1]
    with pytest.raises(SystemExit):
        sb.main(["--merge", str(both)])  # no --out
    with pytest.raises(SystemExit):
        sb.main(["--merge", str(tmp_path / "nowhere"), "--out", str(merged)])
    # A run of another tier joins the report with a section of its own.
    hard, mixed = tmp_path / "hard", tmp_path / "mixed"
    sb.main(
        [*TINY, "--tiers", "hard", "--max-steps", "3", "--variants", "rdcbf", "--out", str(hard)]
    )
    sb.merge_runs([again, hard], mixed)
    report = (mixed / "report.md").read_text(encoding="utf-8")
    assert "## Tier `easy`" in report and "## Tier `hard`" in report
    meta = json.loads((mixed / "results.json").read_text(encoding="utf-8"))["meta"]
    assert meta["tiers"] == ["easy", "hard"]
    faster = tmp_path / "faster"
    sb.main([*argv, "--variants", "rdcbf", "--obstacle-speed", "1.5", "--out", str(faster)])
    with pytest.raises(ValueError, match="obstacle-speed"):
        sb.merge_runs([both, faster], merged)


def test_scenario_sets_change_a_copy_of_the_generated_scenario():
    from safe_env import generate_scenario

    drawn = generate_scenario(3, "hard")
    sets = [
        sb.parse_scenario_set(t)
        for t in ("velocity_measurement.scale=1", "disturbance.amplitude=0")
    ]
    assert sets[0] == (("velocity_measurement", "scale"), 1)
    changed = sb.apply_scenario_sets(drawn, sets)
    assert changed["velocity_measurement"]["scale"] == 1.0
    amplitude = changed["disturbance"]["amplitude"]
    assert amplitude == [0.0] * len(drawn["disturbance"]["amplitude"]) and len(amplitude) == 8
    # The drawn scenario is untouched.
    assert drawn["velocity_measurement"]["scale"] != 1.0
    assert any(a != 0.0 for a in drawn["disturbance"]["amplitude"])
    assert generate_scenario(3, "hard") == drawn
    for text, match in (
        ("velocity_measurement.bogus=1", "velocity_measurement has no key 'bogus'.*'scale'"),
        ("nothing=1", "the scenario has no key 'nothing'"),
        ("name.first=1", "name has no key 'first'"),
        ("name=3", "scenario.name must be a non-empty string, got 3"),
        ("velocity_measurement.scale=fast", "velocity_measurement.scale must be a number"),
        ("velocity_measurement.scale=-1", r"velocity_measurement.scale must be >= 0"),
        ("max_episode_steps=10.5", "max_episode_steps must be a positive integer, got 10.5"),
    ):
        with pytest.raises(ValueError, match=match):
            sb.apply_scenario_sets(drawn, [sb.parse_scenario_set(text)])
    for bad in ("scale", "velocity_measurement.scale=", ".scale=1", "a..b=1"):
        with pytest.raises(ValueError, match=r"KEY\.SUBKEY=VALUE"):
            sb.parse_scenario_set(bad)


def test_replay_runs_the_scenario_as_changed(standin, capsys):
    replay = ["--replay", "easy", "0", "none", "--max-steps", "3"]
    record = sb.main([*replay, "--scenario-set", "name=whatif", "obstacle_speed=0.1"])
    assert record["scenario"] == "whatif" and record["steps"] == 3
    assert "scenario changed: name=whatif, obstacle_speed=0.1" in capsys.readouterr().out
    for argv in (
        [*TINY, "--scenario-set", "name=x"],  # not a replay
        ["--replay", "easy", "0", "none", "--scenario-set", "nothing=1"],
    ):
        with pytest.raises(SystemExit):
            sb.main(argv)
