"""Training: a tiny PPO run in a subprocess writes a complete run folder; config resolution,
the safety callback and the reward wrappers checked against hand-computed values; CLI errors."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import gymnasium
import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import APPROACH_ID as A_ID
from conftest import CLUTTER_ID as B_ID
from conftest import run_module
from gymnasium import spaces
from stable_baselines3.common.logger import Logger

import training  # noqa: F401  (hides triton from torch under OSMesa: see training/__init__)
from training import train
from training.callbacks import SafetyMetricsCallback
from training.common import EpisodeSafetyInfo, InterventionPenalty, check_shield

#: A few hundred steps, short episodes so that the monitor files get rows.
TINY = [
    "--timesteps",
    "256",
    "--set",
    "ppo.n_steps=64",
    "--set",
    "ppo.batch_size=64",
    "--set",
    "ppo.n_epochs=2",
    "--set",
    "ppo.policy_kwargs.net_arch=[16]",
    "--set",
    "checkpoint_freq=128",
    "--env-kwarg",
    "max_episode_steps=40",
    "--no-progress",
]
SAFETY_KEYS = {
    "safety/cost_rate",
    "safety/episode_cost",
    "safety/collisions",
    "safety/intervention_rate",
    "safety/fallbacks",
    "safety/min_distance",
}


def tensorboard_scalars(log_dir: Path) -> dict[str, list[float]]:
    """Every scalar of the event files under ``log_dir``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    return {tag: [e.value for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("train") / "run"
    proc = run_module(
        "training.train",
        "--env",
        A_ID,
        "--n-envs",
        "2",
        "--seed",
        "3",
        "--run-dir",
        str(run_dir),
        *TINY,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "run folder" in proc.stdout
    return run_dir


# --------------------------------------------------------------------------------- run folder


def test_run_folder_holds_resolved_config_command_model_and_statistics(tiny_run):
    for name in (
        "config.yaml",
        "command.txt",
        "model.zip",
        "vecnormalize.pkl",
        "train_summary.json",
    ):
        assert (tiny_run / name).is_file(), name
    config = yaml.safe_load((tiny_run / "config.yaml").read_text())
    assert config["env_id"] == A_ID
    assert config["seed"] == 3
    assert config["n_envs"] == 2 and config["n_timesteps"] == 256
    assert config["shield"] == "none"
    assert config["ppo"]["n_steps"] == 64 and config["ppo"]["policy_kwargs"]["net_arch"] == [16]
    assert config["env_kwargs"] == {"max_episode_steps": 40}
    assert config["intervention_penalty"] == {"coef": 0.0, "mode": "norm"}
    command = (tiny_run / "command.txt").read_text()
    assert "training.train" in command and "--run-dir" in command
    checkpoints = sorted(p.name for p in (tiny_run / "checkpoints").iterdir())
    assert "ppo_128_steps.zip" in checkpoints and "ppo_vecnormalize_128_steps.pkl" in checkpoints


def test_model_and_normalisation_statistics_load_and_are_finite(tiny_run):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model = PPO.load(tiny_run / "model.zip", device="cpu")
    env = DummyVecEnv([lambda: gymnasium.make(A_ID)])
    try:
        vecnorm = VecNormalize.load(str(tiny_run / "vecnormalize.pkl"), env)
        assert np.all(np.isfinite(vecnorm.obs_rms.mean)) and np.all(
            np.isfinite(vecnorm.obs_rms.var)
        )
        # 256 steps were seen by the statistics (plus the initial resets).
        assert vecnorm.obs_rms.count > 256
        obs = vecnorm.normalize_obs(env.reset())
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (1, 8) and np.all(np.abs(action) <= 1.0)
    finally:
        env.close()


def test_the_same_command_and_seed_train_the_same_model(tiny_run, tmp_path):
    """Reproducible training: a second run of the same command gives bitwise equal weights,
    optimizer-independent statistics and monitor returns."""
    import torch
    from stable_baselines3 import PPO

    again = tmp_path / "again"
    args = ["--env", A_ID, "--n-envs", "2", "--seed", "3", "--run-dir", str(again), *TINY]
    proc = run_module("training.train", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first = PPO.load(tiny_run / "model.zip", device="cpu").policy.state_dict()
    second = PPO.load(again / "model.zip", device="cpu").policy.state_dict()
    assert first.keys() == second.keys()
    for name, tensor in first.items():
        assert torch.equal(tensor, second[name]), name
    for k in (0, 1):
        a = pd.read_csv(tiny_run / "monitor" / f"{k}.monitor.csv", skiprows=1)
        b = pd.read_csv(again / "monitor" / f"{k}.monitor.csv", skiprows=1)
        np.testing.assert_array_equal(a["r"].to_numpy(), b["r"].to_numpy())


def test_monitor_files_log_every_episode_with_its_cost(tiny_run):
    frames = [pd.read_csv(tiny_run / "monitor" / f"{k}.monitor.csv", skiprows=1) for k in (0, 1)]
    for df in frames:
        assert list(df.columns) == list(("r", "l", "t", *train.MONITOR_KEYWORDS))
        # 128 steps per env, 40-step episodes (nothing reaches the goal in 40 steps).
        assert len(df) == 3 and (df["l"] == 40).all()
        assert np.all(np.isfinite(df[["r", "l", "t", "episode_cost"]].to_numpy(float)))
        assert (df["episode_cost"] == df["collisions"]).all()
        assert (df["episode_interventions"] == 0).all()


def test_callback_writes_the_safety_keys_to_tensorboard(tiny_run):
    scalars = tensorboard_scalars(tiny_run / "logs")
    assert SAFETY_KEYS <= set(scalars), sorted(scalars)
    assert "safety/h_min" not in scalars  # no shield, no barrier value
    for key in SAFETY_KEYS:
        assert all(math.isfinite(v) for v in scalars[key]), key
    assert all(v == 0.0 for v in scalars["safety/intervention_rate"])
    assert all(0.0 <= v <= 1.0 for v in scalars["safety/cost_rate"])
    progress = pd.read_csv(tiny_run / "logs" / "progress.csv")
    assert len(progress) == 2  # 256 steps = two rollouts of 2 x 64
    summary = yaml.safe_load((tiny_run / "train_summary.json").read_text())
    assert summary["timesteps"] == 256 and summary["steps_per_second"] > 0
    # the wall time split into collecting the two rollouts and the rest (updates, logging)
    assert 0.0 < summary["collect_seconds"] < summary["wall_seconds"]
    assert summary["collect_seconds"] + summary["update_seconds"] == pytest.approx(
        summary["wall_seconds"]
    )


@pytest.fixture(scope="module")
def shielded_run(tmp_path_factory) -> Path:
    """The RDCBF shield in the loop, with the intervention penalty; fast obstacles so that they
    come within the filter's activation distance in 64-step episodes."""
    run_dir = tmp_path_factory.mktemp("train") / "shielded"
    args = [a if a != "max_episode_steps=40" else "max_episode_steps=64" for a in TINY]
    proc = run_module(
        "training.train",
        "--env",
        A_ID,
        "--shield",
        "rdcbf",
        "--intervention-penalty",
        "0.1",
        "--n-envs",
        "2",
        "--run-dir",
        str(run_dir),
        *args,
        "--env-kwarg",
        "obstacle_speed=1.5",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return run_dir


def test_shield_in_the_loop_records_every_safety_key(shielded_run):
    config = yaml.safe_load((shielded_run / "config.yaml").read_text())
    assert config["shield"] == "rdcbf"
    assert config["intervention_penalty"] == {"coef": 0.1, "mode": "norm"}
    scalars = tensorboard_scalars(shielded_run / "logs")
    expected = SAFETY_KEYS | {"safety/h_min", "safety/filter_us_p50", "safety/filter_us_p99"}
    assert expected <= set(scalars), sorted(scalars)
    for key in expected:
        assert all(math.isfinite(v) for v in scalars[key]), key
    assert all(0.0 <= v <= 1.0 for v in scalars["safety/intervention_rate"])
    assert any(v > 0.0 for v in scalars["safety/intervention_rate"])
    summary = yaml.safe_load((shielded_run / "train_summary.json").read_text())
    stats = summary["shield_stats"]
    assert [s["steps"] for s in stats] == [128, 128]  # every step went through the filter
    assert all(s["filter_us_p99"] >= s["filter_us_p50"] > 0.0 for s in stats)
    # The monitor files count the shield's interventions per episode.
    df = pd.read_csv(shielded_run / "monitor" / "0.monitor.csv", skiprows=1)
    assert len(df) == 2 and (df["episode_interventions"] >= 0).all()
    assert df["episode_interventions"].sum() > 0


# ------------------------------------------------------------------------------------- config


def test_hyperparameter_file_shares_defaults_through_anchors():
    a = train.resolve_config(A_ID)
    b = train.resolve_config(B_ID)
    with open(train.DEFAULT_HYPERPARAMS) as f:
        defaults = yaml.safe_load(f)["defaults"]
    assert a["ppo"] == defaults["ppo"]
    assert b["ppo"]["learning_rate"] == defaults["ppo"]["learning_rate"]
    assert b["ppo"]["n_steps"] != defaults["ppo"]["n_steps"]
    assert b["ppo"]["policy_kwargs"]["activation_fn"] == "tanh"
    kwargs = train.ppo_kwargs(b)
    assert kwargs["policy_kwargs"]["activation_fn"] is train.ACTIVATIONS["tanh"]


def test_overrides_and_flags_are_applied_in_order():
    config = train.resolve_config(
        A_ID,
        seed=7,
        shield="none",
        n_timesteps=1000,
        overrides=["ppo.learning_rate=1e-4", "n_envs=3", "env_kwargs.collision_penalty=0.5"],
        env_kwargs={"goal_bonus": 5.0},
    )
    assert config["ppo"]["learning_rate"] == pytest.approx(1e-4)
    assert config["n_envs"] == 3 and config["n_timesteps"] == 1000 and config["seed"] == 7
    assert config["env_kwargs"] == {"collision_penalty": 0.5, "goal_bonus": 5.0}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"overrides": ["learning_rate=1e-4"]}, "unknown config key 'learning_rate'"),
        ({"n_timesteps": 0}, "n_timesteps must be a positive integer"),
        ({"shield": "bogus"}, "unknown shield 'bogus'"),
        ({"intervention_penalty": 0.5}, "an intervention penalty needs a shield"),
        ({"shield_params": {"gamma": 1.0}}, "shield_params were given but the shield is 'none'"),
        ({"overrides": ["ppo.policy_kwargs.activation_fn=swish"]}, None),
    ],
)
def test_invalid_configs_are_rejected(kwargs, message):
    if message is None:
        config = train.resolve_config(A_ID, **kwargs)
        with pytest.raises(ValueError, match="unknown activation_fn 'swish'"):
            train.ppo_kwargs(config)
        return
    with pytest.raises(ValueError, match=message):
        train.resolve_config(A_ID, **kwargs)


def test_cli_reports_a_bad_env_id_clearly(capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--env", "safe_env/NoSuchEnv-v0", "--timesteps", "10"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown environment id 'safe_env/NoSuchEnv-v0'" in err
    assert A_ID in err and B_ID in err


def test_cli_reports_a_bad_shield_name_clearly(capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--shield", "rdcfb", "--timesteps", "10"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown shield 'rdcfb'" in err and "rdcbf" in err and "none" in err


def test_cli_reports_bad_shield_parameters_with_the_shields_message(capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--shield", "rdcbf", "--shield-param", "gama=2", "--timesteps", "10"])
    assert exc.value.code == 2
    assert "unknown filter parameter `gama`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--shield", "rdcbf", "--shield-param", "alpha=1.0", "--timesteps", "10"])
    assert "RDCBF theorem" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--env-kwarg", "no_such_argument=1", "--timesteps", "10"])
    assert "no_such_argument" in capsys.readouterr().err


def test_shield_names_are_normalised():
    assert (
        check_shield(None) is None and check_shield("none") is None and check_shield("NONE") is None
    )
    assert check_shield("RDCBF") == "rdcbf"


# ------------------------------------------------------------------------------ callback unit


class _FakeModel:
    """What BaseCallback reads from a model: the logger, the env and the step counter."""

    def __init__(self, n_envs: int) -> None:
        self.logger = Logger(folder=None, output_formats=[])
        self.num_timesteps = 0
        self._env = SimpleNamespace(num_envs=n_envs, env_method=lambda name: [None] * n_envs)

    def get_env(self):
        return self._env


def _info(cost, dist, status=None, intervened=False, h=None, collisions=0):
    info = {"cost": cost, "min_distance": dist, "collisions": collisions}
    if status is not None:
        info.update(shield_status=status, shield_intervened=intervened, h_min=h)
    return info


def test_callback_aggregates_a_rollout_exactly():
    model = _FakeModel(2)
    cb = SafetyMetricsCallback()
    cb.init_callback(model)
    cb.on_training_start({}, {})
    cb.on_rollout_start()
    steps = [
        ([_info(0, 0.5, "solved", False, 0.3), _info(1, 0.0, "solved", True, 0.1, 1)], [0, 0]),
        (
            [_info(1, -0.1, "fallback", True, -0.02, 1), _info(0, 0.2, "relaxed", True, 0.05, 1)],
            [1, 0],
        ),
        ([_info(0, 0.9, "solved", False, 0.4), _info(1, 0.1, "braking", True, 0.2, 2)], [0, 1]),
    ]
    for infos, dones in steps:
        cb.update_locals({"infos": infos, "dones": np.array(dones, dtype=bool)})
        assert cb.on_step()
    cb.on_rollout_end()
    values = model.logger.name_to_value
    assert values["safety/cost_rate"] == pytest.approx(3 / 6)
    # env 0 ended after its second step (cost 1, collisions 1); env 1 after its third (cost 2).
    assert values["safety/episode_cost"] == pytest.approx((1 + 2) / 2)
    assert values["safety/collisions"] == pytest.approx((1 + 2) / 2)
    assert values["safety/collision_episodes"] == pytest.approx(1.0)
    assert values["safety/intervention_rate"] == pytest.approx(4 / 6)
    assert values["safety/fallbacks"] == 3
    assert values["safety/status_fallback"] == 1 and values["safety/status_braking"] == 1
    assert values["safety/h_min"] == pytest.approx(-0.02)
    assert values["safety/h_min_mean"] == pytest.approx((0.3 + 0.1 - 0.02 + 0.05 + 0.4 + 0.2) / 6)
    assert values["safety/min_distance"] == pytest.approx(-0.1)


def test_callback_without_a_shield_records_zero_interventions_and_no_h_min():
    model = _FakeModel(1)
    cb = SafetyMetricsCallback()
    cb.init_callback(model)
    cb.on_training_start({}, {})
    cb.on_rollout_start()
    for cost in (0.0, 1.0, 1.0, 0.0):
        cb.update_locals({"infos": [_info(cost, 0.3)], "dones": np.array([False])})
        cb.on_step()
    cb.on_rollout_end()
    values = model.logger.name_to_value
    assert values["safety/cost_rate"] == pytest.approx(0.5)
    assert values["safety/intervention_rate"] == 0.0 and values["safety/fallbacks"] == 0
    assert "safety/h_min" not in values and "safety/episode_cost" not in values


# ------------------------------------------------------------------------------------ wrappers


class _ShieldLikeEnv(gymnasium.Env):
    """Returns scripted shield infos; velocity limits like the robot's base and one joint."""

    observation_space = spaces.Box(-1.0, 1.0, (1,))
    action_space = spaces.Box(-1.0, 1.0, (2,))
    velocity_limits = (np.array([-1.0, -3.0]), np.array([1.0, 3.0]))

    def __init__(self, infos):
        self.infos = list(infos)
        self.k = 0

    def reset(self, *, seed=None, options=None):
        self.k = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        info = dict(self.infos[self.k])
        self.k += 1
        return np.zeros(1, dtype=np.float32), 1.0, False, False, info


def test_intervention_penalty_norm_and_indicator():
    infos = [
        {"u_nom": [0.5, 3.0], "u_safe": [0.5, 3.0], "shield_intervened": False},
        {"u_nom": [0.5, 3.0], "u_safe": [-0.1, 1.5], "shield_intervened": True},
    ]
    env = InterventionPenalty(_ShieldLikeEnv(infos), coef=0.2, mode="norm")
    env.reset()
    assert env.step([0, 0])[1] == pytest.approx(1.0)
    _, reward, _, _, info = env.step([0, 0])
    delta = np.hypot(0.6 / 1.0, 1.5 / 3.0)  # in half-ranges of each joint
    assert reward == pytest.approx(1.0 - 0.2 * delta)
    assert info["reward_intervention"] == pytest.approx(-0.2 * delta)

    env = InterventionPenalty(_ShieldLikeEnv(infos), coef=0.5, mode="indicator")
    env.reset()
    assert [env.step([0, 0])[1] for _ in range(2)] == pytest.approx([1.0, 0.5])
    with pytest.raises(ValueError, match="penalty mode"):
        InterventionPenalty(_ShieldLikeEnv(infos), coef=0.5, mode="square")
    with pytest.raises(ValueError, match="coef must be >= 0"):
        InterventionPenalty(_ShieldLikeEnv(infos), coef=-1.0)


def test_episode_safety_info_sums_cost_and_interventions_per_episode():
    # (the shield reports its status with every intervention flag)
    infos = [
        {"cost": 1.0, "shield_status": "solved", "shield_intervened": True},
        {"cost": 0.0, "shield_status": "relaxed", "shield_intervened": True},
        {"cost": 1.0, "shield_status": "solved", "shield_intervened": False},
    ]
    env = EpisodeSafetyInfo(_ShieldLikeEnv(infos))
    _, info = env.reset()
    assert info["episode_cost"] == 0.0
    totals = [
        (i["episode_cost"], i["episode_interventions"]) for i in (env.step(0)[4] for _ in range(3))
    ]
    assert totals == [(1.0, 1), (1.0, 2), (2.0, 2)]
    _, info = env.reset()
    assert info["episode_cost"] == 0.0 and info["episode_interventions"] == 0
