"""Evaluation: the CLI on a tiny run and the planner writes every report file with finite numbers
on shared seeds; metrics agree with the episodes; footprints match their areas; CLI errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import APPROACH_ID as A_ID
from conftest import run_module, train_tiny

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import evaluate, plots
from training.common import SHIELD_VARIANTS

#: Metrics that exist for every row (with or without a shield) and must be finite.
ALWAYS = (
    "episodes",
    "steps",
    "success_rate",
    "return_mean",
    "return_std",
    "length_mean",
    "path_length_m",
    "collision_episodes",
    "collisions",
    "cost_rate",
    "min_distance",
    "min_distance_mean",
    "env_steps_per_s",
    "policy_us",
)
#: Metrics of shielded rows only.
SHIELDED = (
    "h_min",
    "intervention_rate",
    "fallbacks",
    "relaxed",
    "braking",
    "n_active_mean",
    "unverified_steps",
    "unverified_episodes",
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A tiny PPO run with one env (the DummyVecEnv path) and 30-step episodes."""
    return train_tiny(tmp_path_factory.mktemp("eval") / "run")


@pytest.fixture(scope="module")
def evaluated(tiny_run, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "report"
    proc = run_module(
        "training.evaluate",
        str(tiny_run),
        "--planner",
        "goal",
        "--episodes",
        "2",
        "--seed",
        "5",
        "--shields",
        "none,rdcbf",
        "--out",
        str(out),
        "--no-progress",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "report:" in proc.stdout and "| policy |" in proc.stdout
    return out


def test_report_folder_has_every_file(evaluated):
    for name in (
        "report.md",
        "metrics.csv",
        "metrics.json",
        "learning_curves.png",
        "h_min.png",
        "base_paths.png",
    ):
        assert (evaluated / name).is_file() and (evaluated / name).stat().st_size > 0, name
    videos = list(evaluated.glob("episodes.mp4")) + list(evaluated.glob("episodes.gif"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    text = (evaluated / "report.md").read_text()
    assert "| policy |" in text and "planner:goal" in text and "learning_curves.png" in text
    assert videos[0].name in text


def test_every_applicable_number_is_finite(evaluated):
    df = pd.read_csv(evaluated / "metrics.csv")
    shields = {"none", "rdcbf"}
    assert set(df["shield"]) == shields
    assert len(df) == 2 * len(shields)  # (PPO run, planner) x shield settings
    assert (df["episodes"] == 2).all()
    for _, row in df.iterrows():
        for key in ALWAYS:
            assert math.isfinite(float(row[key])), (row["policy"], row["shield"], key)
        for key in SHIELDED:
            value = float(row[key])
            if row["shield"] == "none":
                assert math.isnan(value), key
            elif key == "h_min":
                # +inf: no obstacle came within the activation distance (short episodes)
                assert not math.isnan(value) and value > -1.0, (row["policy"], key)
            else:
                assert math.isfinite(value), (row["policy"], key)
        assert 0.0 <= row["success_rate"] <= 1.0 and 0.0 <= row["cost_rate"] <= 1.0
    data = json.loads((evaluated / "metrics.json").read_text())
    assert data["meta"]["episodes"] == 2 and data["meta"]["machine"]["cores"] >= 1
    assert len(data["rows"]) == len(df)


def test_every_policy_and_setting_ran_the_same_seeds(evaluated):
    data = json.loads((evaluated / "metrics.json").read_text())
    seeds = {tuple(e["seed"] for e in s["episodes"]) for s in data["settings"]}
    assert seeds == {(5, 6)}
    ppo = [s for s in data["settings"] if s["policy"].startswith("ppo")]
    assert all(e["length"] == 30 for s in ppo for e in s["episodes"])  # the run's time limit


def test_metrics_agree_with_the_episodes(evaluated):
    data = json.loads((evaluated / "metrics.json").read_text())
    for row, setting in zip(data["rows"], data["settings"], strict=True):
        eps = setting["episodes"]
        steps = sum(e["length"] for e in eps)
        assert row["steps"] == steps
        assert row["collisions"] == sum(e["collisions"] for e in eps)
        assert row["collision_episodes"] == sum(e["collisions"] > 0 for e in eps)
        # cost is 1.0 exactly on the collision steps
        assert row["cost_rate"] == pytest.approx(sum(e["cost"] for e in eps) / steps)
        assert sum(e["cost"] for e in eps) == row["collisions"]
        assert row["min_distance"] == pytest.approx(min(e["min_distance"] for e in eps))
        assert row["return_mean"] == pytest.approx(np.mean([e["return"] for e in eps]))
        if row["shield"] != "none":
            assert row["unverified_steps"] == sum(e["unverified_steps"] for e in eps)
            assert row["unverified_episodes"] == sum(e["unverified_steps"] > 0 for e in eps)


def test_planner_evaluation_is_deterministic_and_counts_collisions():
    spec = evaluate.planner_spec("goal", A_ID)
    first = evaluate.evaluate_setting(spec, None, episodes=2, seed=11, progress=False)
    second = evaluate.evaluate_setting(spec, "none", episodes=2, seed=11, progress=False)
    assert [e.ret for e in first.episodes] == [e.ret for e in second.episodes]
    assert [e.collisions for e in first.episodes] == [e.collisions for e in second.episodes]
    m = first.metrics()
    # The obstacle-blind planner drives through the obstacles of scenario A.
    assert m["collisions"] > 0 and m["min_distance"] <= 0.0 and m["collision_episodes"] == 2
    trace = first.episodes[0].trace
    assert trace is not None and second.episodes[1].trace is None
    assert len(trace["t"]) == first.episodes[0].length + 1
    assert np.asarray(trace["obstacles"]).shape == (len(trace["t"]), 4, 3)
    assert trace["goals"] == [[0.0, 2.0]]


def test_the_report_lists_each_collided_episode_with_its_replay_command():
    from training import report

    spec = evaluate.planner_spec("goal", A_ID)
    blind = evaluate.evaluate_setting(spec, None, episodes=2, seed=11, progress=False)
    shielded = evaluate.evaluate_setting(spec, "rdcbf", episodes=1, seed=11, progress=False)
    assert [e.seed for e, _ in blind.collided()] == sorted(
        (11, 12), key=lambda s: -blind.episodes[s - 11].collisions
    )
    assert shielded.collided() == []  # scenario A with the default shield: no contact
    lines = report.collision_lines([blind, shielded])
    text = "\n".join(lines)
    assert "## Episodes with a collision" in text
    for e, replay in blind.collided():
        assert f"| {e.seed} | {e.collisions} |" in text
        assert replay == evaluate.replay_command(spec, None, {}, e.seed) and replay in text
    assert "rdcbf" not in text  # only settings with a collided episode appear
    assert report.collision_lines([shielded]) == []


def test_shielded_planner_reports_the_shield_statistics():
    spec = evaluate.planner_spec("goal", A_ID)
    result = evaluate.evaluate_setting(spec, "rdcbf", episodes=1, seed=0, progress=False)
    m = result.metrics()
    assert result.shield_stats is not None
    assert result.shield_stats["steps"] >= m["steps"]
    assert m["filter_us_p99"] >= m["filter_us_p50"] > 0.0
    assert 0.0 < m["intervention_rate"] <= 1.0


# ------------------------------------------------------------------------------- footprints


def polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_convex_hull_drops_interior_and_collinear_points():
    pts = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0], [0.5, 1.5]], dtype=float)
    hull = plots.convex_hull(pts)
    assert sorted(map(tuple, hull)) == [(0, 0), (0, 2), (2, 0), (2, 2)]
    assert polygon_area(hull) == pytest.approx(4.0)


def test_footprints_have_the_areas_of_their_shapes():
    c, s = math.cos(0.5), math.sin(0.5)
    rot_z = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    box = plots.footprint("box", [1.0, 2.0, 0.5], rot_z, [0.3, 0.2, 0.4])
    assert polygon_area(box) == pytest.approx(4 * 0.3 * 0.2)
    assert np.allclose(box.mean(axis=0), [1.0, 2.0])
    sphere = plots.footprint("sphere", [0.0, 0.0, 1.0], np.eye(3), [0.2])
    assert polygon_area(sphere) == pytest.approx(math.pi * 0.04, rel=0.01)
    upright = plots.footprint("capsule", [0.0, 0.0, 0.7], np.eye(3), [0.7, 0.12])
    assert polygon_area(upright) == pytest.approx(math.pi * 0.12**2, rel=0.01)
    lying = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # local z -> world x
    flat = plots.footprint("capsule", [0.0, 0.0, 0.2], lying, [0.5, 0.1])
    assert polygon_area(flat) == pytest.approx(0.2 * 1.0 + math.pi * 0.01, rel=0.01)


# ------------------------------------------------------------------------------------- CLI


def test_cli_rejects_a_folder_that_is_not_a_run(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.main([str(tmp_path), "--episodes", "1"])
    assert exc.value.code == 2
    assert "is not a training run folder: config.yaml is missing" in capsys.readouterr().err


def test_cli_rejects_a_bad_shield_name(capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--planner", "goal", "--shields", "none,rdcfb"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown shield 'rdcfb'" in err
    assert all(v in err for v in SHIELD_VARIANTS)


def test_cli_reports_bad_shield_parameters_with_the_shields_message(capsys):
    with pytest.raises(SystemExit) as exc:
        evaluate.main(["--planner", "goal", "--shield-param", "margin=-1"])
    assert exc.value.code == 2
    assert "margin" in capsys.readouterr().err


def test_cli_needs_something_to_evaluate(capsys):
    with pytest.raises(SystemExit):
        evaluate.main([])
    assert "nothing to evaluate" in capsys.readouterr().err


def test_every_pretrained_folder_loads_and_evaluates(tmp_path):
    """``python -m training.evaluate pretrained/<name>`` works on a fresh clone (one episode
    with the shield it was trained with)."""
    root = Path(__file__).resolve().parents[1] / "pretrained"
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    assert folders, "no pretrained policies in the repository"
    for folder in folders:
        assert sum(f.stat().st_size for f in folder.iterdir()) < 5 * 2**20, folder
        out = tmp_path / folder.name
        proc = run_module(
            "training.evaluate",
            str(folder),
            "--episodes",
            "1",
            "--shields",
            "rdcbf",
            "--workers",
            "1",
            "--no-video",
            "--no-progress",
            "--out",
            str(out),
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert (out / "report.md").is_file()
