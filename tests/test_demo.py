"""The main job (``make demo``) at a tiny budget: it runs end to end, evaluates the shipped
policy, and prints the same outcome table on a second run."""

from __future__ import annotations

import pytest

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import run_demo


def _run(tmp_path, name):
    return run_demo.run_demo(
        timesteps=64,
        episodes=1,
        runs_root=tmp_path / name / "runs",
        reports_root=tmp_path / name / "reports",
        video=False,
        progress=False,
        workers=1,
    )


def test_demo_outcome_table_is_the_same_on_every_run(tmp_path, capsys):
    report, first = _run(tmp_path, "one")
    assert report.is_file()
    assert "ppo_a_rdcbf (pretrained)" in first and "GoalPlanner" in first
    # The clock's columns are in the timing table only.
    assert "filter p50" not in first and "env steps/s" not in first
    out = capsys.readouterr().out
    assert "timing (measured in this run)" in out and "filter p50" in out
    _, second = _run(tmp_path, "two")
    assert second == first


def test_demo_rejects_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(SystemExit):
        run_demo.main(["--pretrained", str(tmp_path), "--timesteps", "64"])
