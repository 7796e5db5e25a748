"""Gymnasium / SB3 API of the environments: checkers, vector envs, pickling, determinism."""

from __future__ import annotations

import pickle
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import safe_env
from safe_env.envs import ENV_IDS, register_envs
from safe_env.errors import InvalidInputError

IDS = list(ENV_IDS)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = gymnasium.make(env_id)
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    env = gymnasium.make(env_id)
    try:
        sb3_check_env(env, warn=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_and_registration(env_id):
    env = gymnasium.make(env_id)
    try:
        assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (8,), np.float32)
        assert env.observation_space.shape == (29 + 19 * 24,)
        assert env.observation_space.dtype == np.float32
        assert env.spec.max_episode_steps == env.unwrapped.scenario.max_episode_steps
        obs, info = env.reset(seed=0)
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert "min_distance" in info
        space = env.observation_space
        assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
        for _ in range(20):
            obs, *_ = env.step(env.action_space.sample())
            assert env.observation_space.contains(obs)
    finally:
        env.close()


def test_register_envs_is_idempotent():
    before = {k: gymnasium.registry[k] for k in IDS}
    register_envs()
    register_envs()
    assert all(gymnasium.registry[k] is before[k] for k in IDS)
    assert "register_envs" in safe_env.__all__


def test_make_with_module_prefix_imports_safe_env():
    code = (
        "import gymnasium\n"
        "env = gymnasium.make('safe_env:safe_env/MobileManipulatorApproach-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape[0], env.spec.max_episode_steps)\n"
        "env.close()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.split() == ["485", "500"]


def _rollout(env, seed: int, steps: int):
    rng = np.random.default_rng(99)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    infos = []
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        out.append(obs)
        infos.append((reward, term, trunc, info["cost"], info["min_distance"]))
    return np.array(out), infos


def test_seeded_rollouts_are_bitwise_identical():
    env_a = gymnasium.make(IDS[1])
    env_b = gymnasium.make(IDS[1])
    try:
        obs_a, info_a = _rollout(env_a, 7, 60)
        obs_b, info_b = _rollout(env_b, 7, 60)
        obs_c, _ = _rollout(env_a, 7, 60)  # the same env again
        obs_d, _ = _rollout(env_a, 8, 60)
    finally:
        env_a.close()
        env_b.close()
    assert obs_a.tobytes() == obs_b.tobytes() == obs_c.tobytes()
    assert info_a == info_b
    assert obs_a.tobytes() != obs_d.tobytes()


def test_pickle_round_trip_gives_the_same_rollout():
    env = gymnasium.make(IDS[0], obstacle_speed=0.6, goal_bonus=3.0)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    try:
        assert clone.scenario.obstacle_speed == pytest.approx(0.6)
        assert clone.goal_bonus == 3.0
        a, _ = _rollout(env.unwrapped, 3, 20)
        b, _ = _rollout(clone, 3, 20)
    finally:
        env.close()
        clone.close()
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gymnasium.make_vec(IDS[0], num_envs=2, vectorization_mode=mode)
    try:
        obs, infos = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 485)
        for _ in range(3):
            obs, rewards, _, _, infos = envs.step(envs.action_space.sample())
        assert rewards.shape == (2,) and "cost" in infos and infos["cost"].shape == (2,)
    finally:
        envs.close()


def test_async_vector_env_with_env_fns():
    fns = [lambda: gymnasium.make(IDS[1]) for _ in range(2)]
    envs = gymnasium.vector.AsyncVectorEnv(fns)
    try:
        obs, _ = envs.reset(seed=5)
        obs2, *_ = envs.step(np.zeros((2, 8), dtype=np.float32))
        assert obs.shape == obs2.shape == (2, 485)
        # different seeds per sub-env (5, 6) give different randomisation
        assert not np.array_equal(obs[0], obs[1])
    finally:
        envs.close()


@pytest.mark.parametrize("camera", ["track", "overview"])
def test_render_rgb_array(camera):
    env = gymnasium.make(IDS[1], render_mode="rgb_array", width=160, height=120, camera_name=camera)
    try:
        env.reset(seed=0)
        env.step(np.zeros(8, dtype=np.float32))
        frame = env.render()
    finally:
        env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.full(8, np.nan), r"action must be finite, got \[nan"),
        (np.array([0.0] * 7 + [np.inf]), r"action must be finite"),
        (np.zeros(7), r"action must have shape \(8,\), got shape \(7,\)"),
        (np.zeros((2, 8)), r"action must have shape \(8,\), got shape \(2, 8\)"),
        ("fast", r"action must be a numeric array"),
    ],
)
def test_bad_actions_raise_value_error(action, message):
    """The env and the shield in front of it reject bad actions alike (one checker), with an
    InvalidInputError that is also a ValueError."""
    env = gymnasium.make(IDS[0], shield="rdcbf")
    try:
        env.reset(seed=0)
        with pytest.raises(InvalidInputError, match=message):
            env.unwrapped.step(action)
        with pytest.raises(InvalidInputError, match=message):
            env.step(action)
    finally:
        env.close()
    assert issubclass(InvalidInputError, ValueError)


def test_constructor_argument_errors():
    with pytest.raises(
        ValueError, match=r"max_obstacles must be >= the scenario.s 22 .*=22 or more"
    ):
        gymnasium.make(IDS[1], max_obstacles=10)
    with pytest.raises(ValueError, match="obstacle_speed must be >= 0"):
        gymnasium.make(IDS[0], obstacle_speed=-1.0)
    with pytest.raises(FileNotFoundError, match="missing_scenario"):
        gymnasium.make(IDS[0], scenario="/nonexistent/missing_scenario.yaml")
