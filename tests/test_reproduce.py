"""The paper-reproduction script: bisection, latency-faithful timing, and a tiny full run."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from training import reproduce_paper as rp

ENV_A = rp.ENV_A


def test_scan_and_bisection_find_a_threshold_within_tolerance() -> None:
    speed, saturated, probes = rp.max_safe_speed(
        lambda v: v <= 0.37, high=1.5, tolerance=0.01, step=0.2
    )
    assert not saturated
    assert 0.36 <= speed <= 0.37
    assert probes[:2] == [(0.2, True), (0.4, False)]  # the scan, then the bisection
    assert all(ok == (v <= 0.37) for v, ok in probes)
    assert (speed, True) in probes


def test_scan_sees_what_a_bisection_would_miss() -> None:
    # Unsafe only in (0.3, 0.5): bisection from [0, 1.5] would probe 0.75 (safe) and go up.
    speed, saturated, _ = rp.max_safe_speed(lambda v: not 0.3 < v < 0.5, 1.5, 0.01, 0.2)
    assert not saturated and 0.29 <= speed <= 0.3


def test_scan_saturates_and_bottoms_out() -> None:
    speed, saturated, probes = rp.max_safe_speed(lambda v: True, 1.0, 0.1, 0.3)
    assert (speed, saturated) == (1.0, True)
    assert [v for v, _ in probes] == pytest.approx([0.3, 0.6, 0.9, 1.0])
    speed, saturated, probes = rp.max_safe_speed(lambda v: False, 1.0, 0.1, 0.3)
    assert (speed, saturated, [v for v, _ in probes]) == (0.0, False, [0.3, 0.0])


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [("high", {"high": 0.0}), ("tolerance", {"tolerance": -1.0}), ("step", {"step": math.nan})],
)
def test_scan_rejects_bad_bounds(name: str, kwargs: dict[str, float]) -> None:
    args = {"high": 1.0, "tolerance": 0.1, **kwargs}
    with pytest.raises(ValueError, match=name):
        rp.max_safe_speed(lambda v: True, **args)


class _SlowConstant:
    """Takes at least `seconds` per plan and always commands the same base velocity."""

    report = None

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.calls: list[float] = []

    def reset(self, env) -> None:
        self.calls.clear()

    def command(self, obs, dt: float) -> np.ndarray:
        self.calls.append(dt)
        time.sleep(self.seconds)
        u = np.zeros(8)
        u[1] = 0.5
        return u


def test_latency_mode_applies_commands_late_and_plans_less_often(monkeypatch) -> None:
    slow = _SlowConstant(0.045)  # more than two control periods of 0.02 s
    monkeypatch.setattr(rp, "make_controller", lambda *args: slow)
    late = rp.run_episode("rdcbf", ENV_A, 0, latency=True, max_steps=30, trace=True)
    # A plan takes >= 3 periods (ceil(0.045 / 0.02)), so at most every third step plans, and
    # the observer is told the true interval since the previous plan.
    assert late.plans <= 10
    assert all(dt >= 3 * 0.02 - 1e-12 for dt in slow.calls[1:])
    assert late.compute_ms_mean >= 45.0
    # The first command arrives after >= 2 periods (round(0.045 / 0.02)): the base is at rest
    # for the first two steps, then moves in +y.
    y = np.asarray(late.trace["base"])[:, 1]
    assert abs(y[2] - y[0]) < 1e-3
    assert y[-1] - y[0] > 0.1

    sync = rp.run_episode("rdcbf", ENV_A, 0, latency=False, max_steps=30, trace=True)
    assert sync.plans == 30
    y_sync = np.asarray(sync.trace["base"])[:, 1]
    assert y_sync[2] - y_sync[0] > 1e-3


def test_episode_of_a_shielded_method_reports_its_outcome() -> None:
    run = rp.run_episode("rdcbf", ENV_A, 0, latency=True, obstacle_speed=0.2, trace=True)
    assert run.success and not run.collided
    assert run.time_to_goal == pytest.approx(run.steps * 0.02)
    assert run.path_length >= 2.0 - 0.15  # at least the straight line, less the tolerance
    # inf while no obstacle is within the activation distance, never NaN (NaN = no shield).
    # (The trace starts at the reset, before any filter step.)
    h = np.asarray(run.trace["h_min"])[1:]
    assert not np.isnan(h).any() and np.isfinite(h).any() and run.frequency > 0


def test_unknown_method_is_named() -> None:
    with pytest.raises(ValueError, match="'bogus'"):
        rp.make_controller("bogus", None)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs", "0"], "--runs"),
        (["--tolerance", "0"], "--tolerance"),
        (["--mpc-runs", "0"], "--mpc-runs"),
        (["--grid", "-1"], "--grid"),
    ],
)
def test_bad_arguments_are_named(argv: list[str], message: str, tmp_path) -> None:
    with pytest.raises(SystemExit, match=message):
        rp.main([*argv, "--out", str(tmp_path)])


def test_tiny_reproduction_writes_both_tables(tmp_path) -> None:
    out = tmp_path / "paper"
    result = rp.main(
        [
            "--table", "both", "--latency", "both", "--seeds", "0", "--runs", "1",
            "--max-steps", "25", "--max-speed", "0.4", "--tolerance", "0.25", "--grid", "0.2",
            "--methods-i", "apf", "mpc2", "rdcbf", "--methods-ii", "apf", "mpc2", "rdcbf",
            "--out", str(out),
        ]
    )  # fmt: skip
    for name in ("tables.md", "table_i.csv", "table_ii.csv", "results.json"):
        assert (out / name).stat().st_size > 0, name
    for name in ("base_paths_a.png", "h_min_a_sync.png", "base_paths_b_sync.png", "h_min_b.png"):
        assert (out / name).stat().st_size > 1000, name
    assert len(result["table_i"]) == 6 and len(result["table_ii"]) == 6
    text = (out / "tables.md").read_text()
    for label in ("APF", "MPC(N=2)", "RDCBF", "335.57 Hz", "96 %"):
        assert label in text
    stored = json.loads((out / "results.json").read_text())
    assert {r["method"] for r in stored["table_ii"]} == {"APF", "MPC(N=2)", "RDCBF"}
    assert all(r["frequency_hz"] > 0 for r in stored["table_i"])


def test_shield_param_must_be_an_assignment(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit):
        rp.main(["--shield-param", "gamma", "--out", str(tmp_path)])
    assert "--shield-param" in capsys.readouterr().err


def test_shield_params_reach_the_filter() -> None:
    env = __import__("gymnasium").make(ENV_A)
    controller = rp.make_controller("rdcbf", env, {"gamma": 2.5})
    env.reset(seed=0)
    controller.reset(env)
    assert controller.shield.params.gamma == 2.5
    env.close()


def test_speed_search_uses_the_shield_parameters(monkeypatch) -> None:
    # Table I's speed limit is searched with the same filter parameters as its metrics.
    seen = []
    real = rp.run_episode

    def spy(*args, **kwargs):
        seen.append(kwargs.get("shield_params"))
        return real(*args, **kwargs)

    monkeypatch.setattr(rp, "run_episode", spy)
    rp.speed_limit(
        "rdcbf", [0], True, high=0.2, tolerance=0.2, grid=0.2, max_steps=5,
        shield_params={"gamma": 2.5},
    )  # fmt: skip
    assert seen and all(p == {"gamma": 2.5} for p in seen)


def test_speed_search_rounds_give_the_sequential_limit() -> None:
    # The executor's search (one round per probed speed, the seeds side by side) finds what
    # the sequential speed_limit finds.
    from functools import partial

    from training import executor

    kw = {"high": 0.6, "tolerance": 0.1, "grid": 0.2, "max_steps": 40}
    limit = rp.speed_limit("cbf", [0, 1], False, **kw)
    search = executor.Search(partial(rp.speed_search, "cbf", [0, 1], False, **kw))
    for workers in (1, 2):
        batch = executor.run_jobs(rp.run_job, [search], workers=workers, progress=False)
        ((found, seconds),) = batch.results
        assert found == limit and seconds > 0.0


@pytest.mark.parametrize(("value", "message"), [("gama=3", "gama"), ("gamma=-3", "gamma")])
def test_bad_shield_param_fails_before_any_run(value: str, message: str, tmp_path) -> None:
    with pytest.raises(SystemExit, match=f"--shield-param: .*{message}"):
        rp.main(["--shield-param", value, "--out", str(tmp_path)])
    assert not (tmp_path / "tables.md").exists()
