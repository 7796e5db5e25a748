"""The shield wrapper: Gymnasium/SB3 API with the shield, determinism, pickling, vector envs,
errors, and the headline behaviour (GoalPlanner + rdcbf is safe and finishes scenario A)."""

from __future__ import annotations

import pickle
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import safe_env  # noqa: F401  (registers the ids)
from safe_env.envs import ENV_IDS
from safe_env.errors import InvalidInputError, ParameterError
from safe_env.filter import VARIANTS
from safe_env.planners import GoalPlanner
from safe_env.shield import ShieldWrapper, uncertainty_bounds

A_ID, B_ID = list(ENV_IDS)[:2]
INFO_KEYS = {"shield_intervened", "shield_status", "h_min", "u_nom", "u_safe", "n_active"}


def _shield_of(env) -> ShieldWrapper:
    while not isinstance(env, ShieldWrapper):
        env = env.env
    return env


@pytest.mark.parametrize("env_id", [A_ID, B_ID])
def test_checkers_pass_with_the_shield(env_id):
    env = gymnasium.make(env_id, shield="rdcbf")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_check_env(_shield_of(env), skip_render_check=True)
        sb3_check_env(env, warn=True)
    finally:
        env.close()


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_steps_and_reports(variant):
    env = gymnasium.make(A_ID, shield=variant)
    try:
        env.reset(seed=1)
        for _ in range(5):
            _, _, _, _, info = env.step(env.action_space.sample())
        assert INFO_KEYS <= set(info)
        assert info["shield_status"] in {"solved", "fallback", "relaxed", "braking"}
        lo, hi = env.unwrapped.velocity_limits
        assert np.all(info["u_safe"] >= lo - 1e-9) and np.all(info["u_safe"] <= hi + 1e-9)
        stats = env.get_wrapper_attr("shield_stats").summary()
        for key in ("steps", "interventions", "fallbacks", "filter_us_p50", "filter_us_p99"):
            assert key in stats
        assert stats["steps"] == 5 and np.isfinite(stats["filter_us_p99"])
        # The slowest step bounds every percentile, from Python and inside the binding.
        assert stats["filter_us_max"] >= stats["filter_us_p99"] >= stats["filter_us_p50"]
        assert stats["core_us_max"] >= stats["core_us_p50"] > 0.0
        assert "filter_us" not in info  # wall-clock times stay out of info
    finally:
        env.close()


def _rollout(env, seed: int, n: int = 40) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(n):
        obs, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        out.append(obs)
    return out


def test_seeded_shielded_rollouts_are_bitwise_identical():
    a, b = (gymnasium.make(B_ID, shield="rdcbf") for _ in range(2))
    try:
        ra, rb = _rollout(a, 3), _rollout(b, 3)
        assert all(np.array_equal(x, y) for x, y in zip(ra, rb, strict=True))
        # and a reset with the same seed replays the episode on the same env
        rc = _rollout(a, 3)
        assert all(np.array_equal(x, y) for x, y in zip(ra, rc, strict=True))
    finally:
        a.close()
        b.close()


def test_shielded_env_pickles_and_runs_in_async_vector_env():
    env = gymnasium.make(A_ID, shield="rdcbf", shield_params={"gamma": 3.0})
    try:
        clone = pickle.loads(pickle.dumps(_shield_of(env)))
        assert clone.shield_params.gamma == 3.0 and clone.shield == "rdcbf"
        clone.close()
    finally:
        env.close()
    vec = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make(A_ID, shield="rdcbf") for _ in range(2)]
    )
    try:
        vec.reset(seed=0)
        _, _, _, _, infos = vec.step(np.zeros((2, 8), np.float32))
        assert infos["shield_status"].shape == (2,)
    finally:
        vec.close()
    vec = gymnasium.make_vec(A_ID, num_envs=2, shield="dcbf")
    try:
        vec.reset(seed=0)
        vec.step(np.zeros((2, 8), np.float32))
    finally:
        vec.close()


def test_goal_planner_with_rdcbf_finishes_scenario_a_without_collisions():
    # The acceptance test: 20 seeds at 0.4 m/s (the unshielded planner collides on these: see
    # test_env_planner.py).
    env = gymnasium.make(A_ID, shield="rdcbf")
    try:
        for seed in range(20):
            obs, _ = env.reset(seed=seed)
            planner = GoalPlanner(env)
            for _ in range(env.spec.max_episode_steps):
                obs, _, terminated, truncated, info = env.step(planner.predict(obs)[0])
                if terminated or truncated:
                    break
            assert info["is_success"], f"seed {seed} did not reach the goal"
            assert info["collisions"] == 0, f"seed {seed} collided"
    finally:
        env.close()


def test_bounds_come_from_the_scenario_and_params_override_them():
    env = gymnasium.make(B_ID, shield="rdcbf", shield_params={"eps_v_rel": 0.9})
    try:
        shield = _shield_of(env)
        bounds = uncertainty_bounds(env.unwrapped.scenario)
        amp = np.array([0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45])
        assert bounds["omega0"] == pytest.approx(np.linalg.norm(amp))
        assert shield.shield_params.omega0 == pytest.approx(bounds["omega0"])
        assert bounds["eps_v_rel"] == pytest.approx(0.4 / 0.6)
        assert shield.shield_params.eps_v_rel == 0.9
        # The env's measurement is a scalar gain: the error lies on the measured line.
        assert bounds["eps_v_along"] is True and shield.shield_params.eps_v_along
    finally:
        env.close()


def test_errors_are_clear():
    with pytest.raises(InvalidInputError, match="shield must be one of"):
        gymnasium.make(A_ID, shield="mpc")
    with pytest.raises(InvalidInputError, match="unknown filter parameter `gama`"):
        gymnasium.make(A_ID, shield="rdcbf", shield_params={"gama": 1.0})
    with pytest.raises(ParameterError, match="mu < 2 alpha"):
        gymnasium.make(A_ID, shield="rdcbf", shield_params={"alpha": 1.0})
    with pytest.raises(InvalidInputError, match="shield is None"):
        gymnasium.make(A_ID, shield_params={"gamma": 1.0})
    env = gymnasium.make(A_ID, shield="rdcbf")
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="action"):
            env.step(np.full(8, np.nan, np.float32))
        with pytest.raises(ValueError, match="action"):
            env.step(np.zeros(7, np.float32))
    finally:
        env.close()


def test_filter_action_alone_matches_step_and_checks_dt():
    """A caller that resets the inner env, syncs the filter and calls filter_action gets the
    command the wrapper's own step applies; dt must be a positive number."""
    stepped = gymnasium.make(A_ID, shield="rdcbf")
    alone = gymnasium.make(A_ID, shield="rdcbf")
    stepped.reset(seed=3)
    shield = _shield_of(alone)
    shield.env.reset(seed=3)
    shield.sync_filter()
    action = np.full(8, 0.5, dtype=np.float32)
    _, _, _, _, info = stepped.step(action)
    _, u_safe, _ = shield.filter_action(action, dt=0.02)
    np.testing.assert_array_equal(u_safe, info["u_safe"])
    for bad in (0.0, -0.02, float("nan")):
        with pytest.raises(InvalidInputError, match="dt must be"):
            shield.filter_action(action, dt=bad)
    stepped.close()
    alone.close()
