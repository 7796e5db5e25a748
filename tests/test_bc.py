"""The behaviour-cloning warm start (training.bc): its config checks, the fit against the
planner's labels, the picklable actor against SB3's own prediction, and the CLI's run folder."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch
import yaml
from conftest import APPROACH_ID as A_ID
from conftest import run_module
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import bc as bcmod
from training import train

#: Short episodes of A, a small network, a few demonstrations.
SMALL = [
    "bc.episodes=2",
    "bc.dagger_rounds=1",
    "bc.dagger_episodes=1",
    "env_kwargs.max_episode_steps=60",
    "ppo.policy_kwargs.net_arch=[32]",
    "ppo.n_steps=64",
    "ppo.batch_size=64",
]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"overrides": ["bc.rounds=2"]}, "unknown bc keys \\['rounds'\\]"),
        ({"bc": "teleport"}, "bc.planner must be one of .* got 'teleport'"),
        ({"bc": "goal", "overrides": ["bc.episodes=0"]}, "bc.episodes must be an integer >= 1"),
        ({"bc": "goal", "overrides": ["bc.beta=1.5"]}, "bc.beta must be in \\[0, 1\\], got 1.5"),
        (
            {"bc": "goal", "overrides": ["bc.learning_rate=-1"]},
            "bc.learning_rate must be > 0, got -1.0",
        ),
        ({"bc": "goal", "residual": "goal"}, "bc and residual exclude each other"),
    ],
)
def test_bad_bc_entries_are_rejected_with_the_key_and_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        train.resolve_config(A_ID, **kwargs)


def test_bc_is_off_by_default_and_resolved_with_its_defaults():
    config = train.resolve_config(A_ID)
    assert config["bc"] == {**bcmod.BC_DEFAULTS, "planner": None}
    config = train.resolve_config(A_ID, bc="goal", overrides=["bc.epochs=3"])
    assert config["bc"]["planner"] == "goal" and config["bc"]["epochs"] == 3


@pytest.fixture(scope="module")
def model_and_demos():
    config = train.resolve_config(A_ID, seed=4, bc="goal", overrides=[*SMALL, "n_envs=1"])
    venv = VecNormalize(train.build_vec_env(config), gamma=0.99)
    model = PPO(
        "MlpPolicy", venv, seed=4, policy_kwargs={"net_arch": [32]}, n_steps=64, batch_size=64
    )
    demos = bcmod.collect(config, config["bc"], [11, 12], workers=1, progress=False)
    yield config, model, venv, demos
    venv.close()


def _mean_actions(model, venv, obs):
    with torch.no_grad():
        t = torch.as_tensor(venv.normalize_obs(obs), dtype=torch.float32)
        return model.policy.get_distribution(t).distribution.mean.numpy()


def test_demonstrations_record_every_step_with_the_planners_labels(model_and_demos):
    _config, _model, _venv, demos = model_and_demos
    slices = demos.episode_slices()
    assert len(slices) == 2 and demos.starts[0] == 0
    assert sum(s.stop - s.start for s in slices) == len(demos.rewards) == len(demos.obs)
    assert demos.actions.shape == (len(demos.obs), 8)
    assert np.all(np.abs(demos.actions) <= 1.0)
    assert np.all(np.isfinite(demos.obs)) and np.all(np.isfinite(demos.rewards))
    # The planner drives A's base toward its goal: the labels are not all zero.
    assert np.abs(demos.actions[:, :2]).max() > 0.5


def test_fit_sets_the_normalisers_and_brings_the_actor_to_the_labels(model_and_demos):
    config, model, venv, demos = model_and_demos
    before = np.mean((_mean_actions(model, venv, demos.obs) - demos.actions) ** 2)
    losses = bcmod.fit(model, venv, demos, {**config["bc"], "epochs": 300}, seed=0)
    np.testing.assert_allclose(venv.obs_rms.mean, demos.obs.mean(axis=0), rtol=1e-6, atol=1e-6)
    after = np.mean((_mean_actions(model, venv, demos.obs) - demos.actions) ** 2)
    assert after < 0.5 * before, (before, after)
    assert losses["actor"] == pytest.approx(after, rel=0.5)
    assert np.isfinite(losses["critic"])


def test_the_workers_actor_is_sb3s_deterministic_action(model_and_demos):
    _config, model, venv, demos = model_and_demos
    actor = pickle.loads(pickle.dumps(bcmod._Actor(model.policy, venv)))
    obs = demos.obs[::7]
    ours = np.stack([actor(o) for o in obs])
    sb3, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(ours, np.clip(sb3, -1, 1), atol=1e-5)


def test_cli_warm_start_writes_its_own_run_folder(tmp_path):
    run_dir = tmp_path / "run"
    overrides = [arg for kv in SMALL for arg in ("--set", kv)]
    proc = run_module(
        "training.train",
        "--env",
        A_ID,
        "--bc",
        "goal",
        "--timesteps",
        "128",
        "--run-dir",
        str(run_dir),
        "--no-progress",
        *overrides,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml", "bc.json"):
        assert (run_dir / "bc" / name).is_file(), name
    rounds = json.loads((run_dir / "bc" / "bc.json").read_text())["rounds"]
    assert [r["round"] for r in rounds] == [0, 1]
    assert rounds[0]["beta"] == 1.0 and rounds[1]["beta"] == pytest.approx(0.5)
    assert rounds[1]["total_steps"] == rounds[0]["steps"] + rounds[1]["steps"]
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert config["bc"]["planner"] == "goal" and config["bc"]["episodes"] == 2
    summary = json.loads((run_dir / "train_summary.json").read_text())
    assert len(summary["bc"]) == 2


# ------------------------------------------------------------------ init_from, critic_warmup


def test_bad_init_from_and_warmup_are_rejected(tmp_path):
    with pytest.raises(ValueError, match=r"init_from .* has no model\.zip"):
        train.resolve_config(A_ID, init_from=tmp_path)
    with pytest.raises(ValueError, match="critic_warmup must be an integer >= 0, got -1"):
        train.resolve_config(A_ID, overrides=["critic_warmup=-1"])
    with pytest.raises(ValueError, match="critic_warmup \\(500\\) must be below n_timesteps"):
        train.resolve_config(A_ID, n_timesteps=500, overrides=["critic_warmup=500"])


def test_init_from_copies_weights_and_statistics_but_not_log_std(tmp_path):
    config = train.resolve_config(
        A_ID,
        seed=1,
        n_timesteps=128,
        overrides=[*SMALL, "n_envs=1", "ppo.policy_kwargs.log_std_init=-1.0"],
    )
    validate = torch.distributions.Distribution._validate_args
    result = train.train(config, tmp_path / "src", progress_bar=False, command=["test"])
    # the argument checks train() switches off are as they were; the time split is a split
    assert torch.distributions.Distribution._validate_args == validate
    assert 0.0 < result.collect_seconds < result.wall_seconds
    source = result.run_dir
    config = train.resolve_config(
        A_ID,
        seed=2,
        init_from=source,
        overrides=[*SMALL, "n_envs=1", "ppo.policy_kwargs.log_std_init=-2.0"],
    )
    venv = VecNormalize(train.build_vec_env(config), gamma=0.99)
    try:
        policy_kwargs = train.ppo_kwargs(config)["policy_kwargs"]
        model = PPO("MlpPolicy", venv, seed=2, policy_kwargs=policy_kwargs)
        train.load_initial_weights(model, venv, source)
        src = PPO.load(source / "model.zip", device="cpu")
        for name, value in src.policy.state_dict().items():
            ours = model.policy.state_dict()[name]
            if name == "log_std":
                assert torch.all(ours == -2.0) and torch.all(value > -1.5)
            else:
                assert torch.equal(ours, value), name
        stats = VecNormalize.load(str(source / "vecnormalize.pkl"), train.build_vec_env(config))
        np.testing.assert_array_equal(venv.obs_rms.mean, stats.obs_rms.mean)
        assert venv.ret_rms.var == stats.ret_rms.var
        wide = PPO("MlpPolicy", venv, seed=2, policy_kwargs={"net_arch": [48]})
        with pytest.raises(ValueError, match="its network does not match this run's"):
            train.load_initial_weights(wide, venv, source)
    finally:
        venv.close()


def test_frozen_actor_parameters_stay_while_the_critic_learns():
    config = train.resolve_config(A_ID, seed=5, overrides=[*SMALL, "n_envs=1"])
    venv = VecNormalize(train.build_vec_env(config), gamma=0.99)
    try:
        model = PPO(
            "MlpPolicy", venv, seed=5, policy_kwargs={"net_arch": [32]}, n_steps=64, batch_size=64
        )
        actor = train._actor_parameters(model.policy)
        actor_ids = {id(p) for p in actor}
        critic = [p for p in model.policy.parameters() if id(p) not in actor_ids]
        before_a = [p.detach().clone() for p in actor]
        before_c = [p.detach().clone() for p in critic]
        for p in actor:
            p.requires_grad_(False)
        model.learn(total_timesteps=128)
        assert all(torch.equal(a, b) for a, b in zip(actor, before_a, strict=True))
        assert any(not torch.equal(c, b) for c, b in zip(critic, before_c, strict=True))
    finally:
        venv.close()
