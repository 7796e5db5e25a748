"""Benchmark: the numpy geometry of the Python reference filter against brute force, the Python
filter against the native one on logged states, and a tiny run of the whole benchmark."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import benchmark, reference_filter

RNG_SEED = 1234
#: Samples along the first segment of the brute-force minimisers (exact inner minimisation).
BRUTE_SAMPLES = 4001


def _brute_point_segment(p, a0, a1):
    d = a1 - a0
    t = np.clip(np.dot(p - a0, d) / max(np.dot(d, d), 1e-300), 0.0, 1.0)
    r = a0 + t * d - p
    return float(np.dot(r, r))


def _brute_segment_segment(a0, a1, b0, b1):
    s = np.linspace(0.0, 1.0, BRUTE_SAMPLES)
    pts = a0 + s[:, None] * (a1 - a0)
    return min(_brute_point_segment(p, b0, b1) for p in pts[:: max(1, BRUTE_SAMPLES // 400)]), pts


def _brute_segment_rectangle(a0, a1, c, u, v, half):
    s = np.linspace(0.0, 1.0, BRUTE_SAMPLES)
    pts = a0 + s[:, None] * (a1 - a0)
    rel = pts - c
    x = np.clip(rel @ u, -half[0], half[0])
    y = np.clip(rel @ v, -half[1], half[1])
    closest = c + x[:, None] * u + y[:, None] * v
    return float(np.min(np.sum((pts - closest) ** 2, axis=1)))


def _random_frame(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q[:, 0], q[:, 1]


def test_point_segment_matches_brute_force_and_handles_point_segments():
    rng = np.random.default_rng(RNG_SEED)
    n = 200
    p, a0, a1 = rng.normal(size=(3, n, 3))
    a1[:10] = a0[:10]  # degenerate segments
    d2, xi, a = reference_filter.point_segment(p, a0, a1)
    expected = [_brute_point_segment(p[k], a0[k], a1[k]) for k in range(n)]
    assert np.allclose(d2, expected, rtol=1e-12, atol=1e-14)
    assert np.all((0.0 <= xi) & (xi <= 1.0)) and np.all(xi[:10] == 0.0)
    assert np.allclose(np.sum((a - p) ** 2, axis=1), d2)


def test_segment_segment_matches_brute_force_including_parallel_and_degenerate():
    rng = np.random.default_rng(RNG_SEED + 1)
    n = 60
    a0, a1, b0, b1 = rng.normal(size=(4, n, 3))
    b1[:8] = b0[:8] + 0.7 * (a1[:8] - a0[:8])  # parallel
    # parallel and overlapping, 0.3 apart
    perp = np.cross(a1[8:12] - a0[8:12], rng.normal(size=(4, 3)))
    perp *= 0.3 / np.linalg.norm(perp, axis=1, keepdims=True)
    b0[8:12] = a0[8:12] + perp
    b1[8:12] = a1[8:12] + perp
    a1[12:16] = a0[12:16]  # first segment a point
    b1[16:20] = b0[16:20]  # second segment a point
    d2, s, a, b = reference_filter.segment_segment(a0, a1, b0, b1)
    for k in range(n):
        brute, _ = _brute_segment_segment(a0[k], a1[k], b0[k], b1[k])
        # The sampled minimum is an upper bound that the exact one undercuts by at most the
        # sampling error.
        assert d2[k] <= brute + 1e-12, k
        assert d2[k] >= brute - 2e-4, k
    assert np.allclose(np.sum((a - b) ** 2, axis=1), d2)
    assert np.allclose(d2[8:12], 0.09)
    assert np.all((0.0 <= s) & (s <= 1.0))


def test_segment_rectangle_matches_brute_force_and_finds_crossings():
    rng = np.random.default_rng(RNG_SEED + 2)
    n = 80
    a0, a1 = rng.normal(size=(2, n, 3))
    center = rng.normal(size=(n, 3)) * 0.3
    frames = [_random_frame(rng) for _ in range(n)]
    u = np.array([f[0] for f in frames])
    v = np.array([f[1] for f in frames])
    half = rng.uniform(0.1, 0.8, size=(n, 2))
    # Force crossings: segments through the rectangle's center along its normal.
    normal = np.cross(u[:10], v[:10])
    a0[:10] = center[:10] - normal
    a1[:10] = center[:10] + normal
    d2, xi, a, b = reference_filter.segment_rectangle(a0, a1, center, u, v, half)
    for k in range(n):
        brute = _brute_segment_rectangle(a0[k], a1[k], center[k], u[k], v[k], half[k])
        assert d2[k] <= brute + 1e-12, k
        assert d2[k] >= brute - 2e-4, k
    assert np.all(d2[:10] == 0.0) and np.allclose(xi[:10], 0.5)
    assert np.allclose(np.sum((a - b) ** 2, axis=1), d2)
    rel = b - center
    assert np.all(np.abs(np.einsum("ij,ij->i", rel, u)) <= half[:, 0] + 1e-12)
    assert np.all(np.abs(np.einsum("ij,ij->i", rel, v)) <= half[:, 1] + 1e-12)


@pytest.mark.parametrize("scenario", ["A", "B"])
def test_python_filter_agrees_with_the_native_filter(scenario):
    env_id = benchmark.SCENARIOS[scenario]
    log = benchmark.log_states(env_id, steps=40, seed=2)
    result = benchmark.compare_filters(env_id, log, repeats=1)
    assert result["steps"] == 40
    # Same rows, same barrier values: the two are one filter written twice.
    assert result["row_count_mismatches"] == 0, result
    assert result["max_abs_constraint_diff"] < 1e-9, result
    assert result["max_abs_dh_min"] < 1e-9, result
    # The QP answers differ by the interior-point solver's accuracy (clarabel's defaults: a
    # command at its bound is held ~1e-5 inside it), not by the model.
    assert result["median_abs_du"] < 1e-4, result
    assert result["max_abs_du"] < 1e-3, result
    for key in ("rust_step", "rust_with_update", "python"):
        assert result[key]["p99_us"] >= result[key]["p50_us"] > 0.0


def test_tiny_benchmark_runs_and_prints_ratios(capsys):
    result = benchmark.main(
        [
            "--scenarios",
            "A",
            "--env-steps",
            "30",
            "--filter-steps",
            "10",
            "--repeats",
            "1",
            "--ppo-steps",
            "64",
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert "machine:" in out and "| A |" in out and "Python / Rust" in out
    ppo = result["scenarios"]["A"]["ppo"]
    assert ppo["n_envs"] == 2 and ppo["timesteps"] == 64
    assert all(v > 0.0 for v in ppo["steps_per_s"].values()) and "PPO steps/s (rdcbf)" in out
    for shield, rate in ppo["steps_per_s"].items():
        # the split is of the fastest run: its two parts add up to its time per step
        split = ppo["split_us_per_step"][shield]
        assert split["collect"] > 0.0 and split["update"] > 0.0
        assert split["collect"] + split["update"] == pytest.approx(1e6 / rate, rel=1e-6)
        c = ppo["concurrency"][shield]
        assert c["shield"] == shield and c["alone_step_p50_us"] > 0.0
        assert c["slowdown"] == pytest.approx(c["concurrent_step_p50_us"] / c["alone_step_p50_us"])
        assert math.isfinite(c["physics_slowdown"]) and c["physics_slowdown"] > 0.0
    assert "2 at once" in out
    s = result["scenarios"]["A"]
    for v in s["env_steps_per_s"].values():
        assert math.isfinite(v) and v > 0.0
    assert math.isfinite(s["filters"]["ratio_python_over_rust_p50"])
    # the two ratios of issue 13 (reported, never asserted: timing)
    assert "env.step / physics (none)" in out and "shield Python / core" in out
    for v in s["env_over_physics"].values():
        assert math.isfinite(v) and v > 0.0
    assert math.isfinite(s["shield_python_over_core"]) and s["shield_python_over_core"] > 0.0


def test_cli_rejects_unknown_scenarios(capsys):
    with pytest.raises(SystemExit):
        benchmark.main(["--scenarios", "A,C"])
    assert "unknown scenarios ['C']" in capsys.readouterr().err


def test_shield_log_holds_everything_the_filter_was_given(tmp_path):
    """The log of training.shield_log replays through a filter built from the log alone and
    answers the logged commands (the Rust env_log bench asserts the same)."""
    from safe_env import _rdcbf
    from training import shield_log

    log = shield_log.record_log("safe_env/MobileManipulatorApproach-v0", steps=25, seed=3)
    assert log["format"] == shield_log.FORMAT and log["runs_agree"]
    assert log["python"]["filter_us_p50"] > 0.0
    path = tmp_path / "log.json"
    path.write_text(json.dumps(log), encoding="utf-8")
    log = json.loads(path.read_text(encoding="utf-8"))

    def inf(v, sign):
        return sign * math.inf if v is None else v

    model = _rdcbf.RobotModel(log["model"]["bodies"], log["model"]["capsules"])
    position = np.array([[inf(lo, -1), inf(hi, 1)] for lo, hi in log["position_limits"]])
    native = _rdcbf.Filter(
        model,
        log["velocity_lo"],
        log["velocity_hi"],
        params=_rdcbf.FilterParams(**log["params"]),
        position_limits=position,
        workspace=log["workspace"],
        self_pairs=[tuple(p) for p in log["self_pairs"]],
    )
    steps = 0
    for episode in log["episodes"]:
        native.reset()
        native.set_obstacles(
            [getattr(_rdcbf.Obstacle, o["kind"])(*o["args"]) for o in episode["obstacles"]]
        )
        for s in episode["steps"]:
            native.update_obstacles(s["positions"], s["velocities"])
            u, _ = native.step(s["q"], s["qdot"], s["u_nom"], s["dt"])
            np.testing.assert_allclose(u, s["u_safe"], atol=1e-12)
            steps += 1
    assert steps == 25


def test_criterion_median_names_the_missing_file(tmp_path):
    from training import shield_log

    with pytest.raises(FileNotFoundError, match="env_log"):
        shield_log.criterion_median_us(target=tmp_path)
    est = tmp_path / "criterion" / shield_log.BENCH_ID / "new"
    est.mkdir(parents=True)
    (est / "estimates.json").write_text('{"median": {"point_estimate": 12500.0}}')
    assert shield_log.criterion_median_us(target=tmp_path) == pytest.approx(12.5)
