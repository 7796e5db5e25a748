"""Train SB3 PPO on a safe_env environment, with or without the safety shield in the loop.

A thin CLI over importable functions (:func:`resolve_config`, :func:`train`)::

    python -m training.train --env safe_env/MobileManipulatorApproach-v0 --shield rdcbf \\
        --timesteps 100000 --seed 0
    python -m training.train --env safe_env/MobileManipulatorApproach-v0 --shield none \\
        --set ppo.learning_rate=1e-4 --set n_envs=4 --run-dir runs/a_plain

Hyperparameters come from ``training/hyperparams/ppo.yml`` (keyed by env id); command-line flags
override them. The run folder holds:

* ``config.yaml``: the resolved configuration (everything needed to rebuild the env and PPO),
* ``command.txt``: the command line,
* ``model.zip`` and ``vecnormalize.pkl`` (VecNormalize statistics, needed to evaluate),
* ``monitor/<rank>.monitor.csv``: one line per episode (return ``r``, length ``l``, time ``t``,
  ``is_success``, ``episode_cost``, ``episode_interventions``, ``collisions``),
* ``logs/``: TensorBoard events and ``progress.csv`` (PPO's keys and the ``safety/*`` keys of
  :class:`training.callbacks.SafetyMetricsCallback`),
* ``checkpoints/``: periodic model and VecNormalize snapshots,
* ``train_summary.json``: steps, wall time, steps/s and the shield's statistics.

With the shield in the loop the policy's action is the nominal command and the environment
applies the filtered one; PPO stores the policy's action (the shield is part of the environment).
The optional intervention penalty (``--intervention-penalty K``) makes training shield-aware, see
:class:`training.common.InterventionPenalty`.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

from training.bc import check_bc, warm_start
from training.callbacks import PhaseTimer, SafetyMetricsCallback
from training.common import (
    APPROACH_ID,
    PENALTY_MODES,
    EpisodeSafetyInfo,
    InterventionPenalty,
    check_env_id,
    check_shield,
    make_env,
    shield_label,
)
from training.rollout import PLANNERS, finite_or_null, parse_assignment, wrap_residual

__all__ = [
    "DEFAULT_HYPERPARAMS",
    "MONITOR_KEYWORDS",
    "TrainResult",
    "build_vec_env",
    "check_env_config",
    "load_hyperparams",
    "main",
    "ppo_kwargs",
    "resolve_config",
    "train",
]

#: The shipped hyperparameter file.
DEFAULT_HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams" / "ppo.yml"
#: Entry used for an env id the file does not list.
DEFAULTS_KEY = "defaults"
#: Keys an entry may have (ours, plus ``ppo`` for PPO's keyword arguments).
CONFIG_KEYS = frozenset(
    {
        "shield",
        "shield_params",
        "n_envs",
        "n_timesteps",
        "env_kwargs",
        "intervention_penalty",
        "residual",
        "bc",
        "init_from",
        "critic_warmup",
        "normalize",
        "checkpoint_freq",
        "torch_threads",
        "ppo",
    }
)
#: ``info`` keys written to the monitor files at the end of each episode.
MONITOR_KEYWORDS = ("is_success", "episode_cost", "episode_interventions", "collisions")
#: ``policy_kwargs.activation_fn`` names (YAML holds data, never code).
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
    "elu": torch.nn.ELU,
    "leaky_relu": torch.nn.LeakyReLU,
    "gelu": torch.nn.GELU,
    "silu": torch.nn.SiLU,
}


# ------------------------------------------------------------------------------------ config


def load_hyperparams(env_id: str, path: str | Path = DEFAULT_HYPERPARAMS) -> dict[str, Any]:
    """The entry of ``env_id`` in a hyperparameter YAML file (``defaults`` when not listed).

    Raises:
        ValueError: when the file has neither, or an entry has an unknown key.
    """
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f) or {}
    if env_id in data:
        entry = data[env_id]
    elif DEFAULTS_KEY in data:
        entry = data[DEFAULTS_KEY]
    else:
        raise ValueError(f"{path}: no entry for {env_id!r} and no {DEFAULTS_KEY!r} entry")
    entry = copy.deepcopy(entry)
    unknown = set(entry) - CONFIG_KEYS
    if unknown:
        raise ValueError(
            f"{path}: unknown keys {sorted(unknown)} in the entry of {env_id!r}; "
            f"allowed: {sorted(CONFIG_KEYS)} (PPO arguments go under 'ppo')"
        )
    return entry


def set_path(config: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``config[a][b] = value`` for ``dotted = "a.b"``, creating dicts on the way."""
    parts = dotted.split(".")
    node = config
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ValueError(f"cannot set {dotted!r}: {part!r} is not a mapping")
        node = child
    node[parts[-1]] = value


def resolve_config(
    env_id: str,
    *,
    hyperparams: str | Path = DEFAULT_HYPERPARAMS,
    seed: int = 0,
    shield: str | None = None,
    n_timesteps: int | None = None,
    n_envs: int | None = None,
    shield_params: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    intervention_penalty: float | None = None,
    penalty_mode: str | None = None,
    residual: str | None = None,
    residual_scale: float | None = None,
    bc: str | None = None,
    init_from: str | Path | None = None,
    overrides: Sequence[str] = (),
) -> dict[str, Any]:
    """The full configuration of a run: the file's entry, then ``overrides``, then the flags.

    Args:
        env_id: Registered environment id.
        hyperparams: YAML file keyed by env id.
        seed: Seed of PPO, torch, numpy and the environments (env ``k`` gets ``seed + k``).
        shield: ``"none"`` or a variant; None keeps the file's value.
        n_timesteps, n_envs: Override the file's values when given.
        shield_params, env_kwargs: Merged over the file's values.
        intervention_penalty, penalty_mode: Override ``intervention_penalty.coef`` / ``.mode``.
        residual, residual_scale: Override ``residual.planner`` / ``.scale`` (a planner name
            makes the policy a correction to that planner's command; ``"none"``: plain PPO).
        bc: Override ``bc.planner``: a planner name warm-starts the policy by cloning that
            planner (:mod:`training.bc`); ``"none"``: from scratch.
        init_from: Override ``init_from``: a run folder whose weights and normalisation
            statistics start this run (its spaces and network must match).
        overrides: ``"dotted.key=value"`` strings (values parsed as YAML).

    Returns:
        A plain dict (YAML-serialisable) with ``env_id``, ``seed`` and every key of the entry.

    Raises:
        ValueError: for an unknown env id or shield, an invalid value, or an override of an
            unknown key.
    """
    check_env_id(env_id)
    config = load_hyperparams(env_id, hyperparams)
    for text in overrides:
        key, value = parse_assignment(text)
        if key.split(".")[0] not in CONFIG_KEYS:
            raise ValueError(f"unknown config key {key!r}; allowed roots: {sorted(CONFIG_KEYS)}")
        set_path(config, key, value)
    if shield is not None:
        config["shield"] = shield
    if n_timesteps is not None:
        config["n_timesteps"] = n_timesteps
    if n_envs is not None:
        config["n_envs"] = n_envs
    config["shield_params"] = {**(config.get("shield_params") or {}), **(shield_params or {})}
    config["env_kwargs"] = {**(config.get("env_kwargs") or {}), **(env_kwargs or {})}
    penalty = dict(config.get("intervention_penalty") or {})
    if intervention_penalty is not None:
        penalty["coef"] = intervention_penalty
    if penalty_mode is not None:
        penalty["mode"] = penalty_mode
    config["intervention_penalty"] = {
        "coef": float(penalty.get("coef", 0.0)),
        "mode": str(penalty.get("mode", "norm")),
    }
    res = dict(config.get("residual") or {})
    if residual is not None:
        res["planner"] = residual
    if residual_scale is not None:
        res["scale"] = residual_scale
    planner = res.get("planner")
    config["residual"] = {
        "planner": None if planner in (None, "none") else str(planner),
        "scale": float(res.get("scale", 0.3)),
        "options": dict(res.get("options") or {}),
    }
    bc_entry = dict(config.get("bc") or {})
    if bc is not None:
        bc_entry["planner"] = bc
    config["bc"] = check_bc(bc_entry)
    if init_from is not None:
        config["init_from"] = str(init_from)
    config["init_from"] = config.get("init_from") or None
    config["critic_warmup"] = config.get("critic_warmup", 0)
    config["shield"] = shield_label(check_shield(config.get("shield")))
    config["env_id"] = env_id
    config["seed"] = int(seed)
    config["hyperparams"] = str(Path(hyperparams).resolve())
    _validate(config)
    return config


def _validate(config: Mapping[str, Any]) -> None:
    for key in ("n_envs", "n_timesteps"):
        value = config.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{key} must be a positive integer, got {value!r}")
    ckpt = config.get("checkpoint_freq", 0)
    if not isinstance(ckpt, int) or ckpt < 0:
        raise ValueError(f"checkpoint_freq must be an integer >= 0, got {ckpt!r}")
    penalty = config["intervention_penalty"]
    if not (np.isfinite(penalty["coef"]) and penalty["coef"] >= 0.0):
        raise ValueError(f"intervention_penalty.coef must be >= 0, got {penalty['coef']!r}")
    if penalty["mode"] not in PENALTY_MODES:
        raise ValueError(f"intervention_penalty.mode must be one of {PENALTY_MODES}")
    if penalty["coef"] > 0.0 and check_shield(config["shield"]) is None:
        raise ValueError("an intervention penalty needs a shield (--shield <variant>)")
    res = config["residual"]
    if res["planner"] is not None and res["planner"] not in PLANNERS:
        raise ValueError(
            f"residual.planner must be one of {sorted(PLANNERS)} or none, got {res['planner']!r}"
        )
    if not (np.isfinite(res["scale"]) and 0.0 < res["scale"] <= 2.0):
        raise ValueError(f"residual.scale must be in (0, 2], got {res['scale']!r}")
    if config["bc"]["planner"] is not None and res["planner"] is not None:
        raise ValueError(
            "bc and residual exclude each other: a residual policy starts at its planner"
        )
    if config["init_from"] is not None:
        source = Path(config["init_from"])
        for name in ("model.zip", "vecnormalize.pkl"):
            if not (source / name).is_file():
                raise ValueError(f"init_from {str(source)!r} has no {name}")
        if config["bc"]["planner"] is not None:
            raise ValueError("bc and init_from exclude each other: both set the initial weights")
    warmup = config["critic_warmup"]
    if not isinstance(warmup, int) or isinstance(warmup, bool) or warmup < 0:
        raise ValueError(f"critic_warmup must be an integer >= 0, got {warmup!r}")
    if warmup >= config["n_timesteps"]:
        raise ValueError(
            f"critic_warmup ({warmup}) must be below n_timesteps ({config['n_timesteps']})"
        )
    if config["shield_params"] and check_shield(config["shield"]) is None:
        raise ValueError("shield_params were given but the shield is 'none'")
    if not isinstance(config.get("ppo"), dict) or "policy" not in config["ppo"]:
        raise ValueError("the config needs a 'ppo' mapping with a 'policy'")
    unknown_norm = set(config.get("normalize") or {}) - {
        "norm_obs",
        "norm_reward",
        "clip_obs",
        "clip_reward",
        "epsilon",
        "training",
    }
    if unknown_norm:
        raise ValueError(f"unknown normalize keys {sorted(unknown_norm)}")


def check_env_config(config: Mapping[str, Any]) -> None:
    """Build (and close) one environment of ``config`` in this process, so that a bad env
    argument or shield parameter fails here with its message, not in a worker process.

    Raises:
        ValueError: the environment's or the shield's own error (e.g. an unknown filter
            parameter, or parameters that break the RDCBF theorem's conditions).
    """
    try:
        env = make_env(
            config["env_id"],
            shield=config["shield"],
            shield_params=config["shield_params"],
            env_kwargs=config["env_kwargs"],
        )
    except TypeError as err:
        raise ValueError(f"invalid environment argument in env_kwargs: {err}") from err
    wrap_residual(env, config["residual"]).close()


def ppo_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    """PPO's keyword arguments from ``config["ppo"]`` (activation names mapped to classes)."""
    kwargs = copy.deepcopy(dict(config["ppo"]))
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    activation = policy_kwargs.get("activation_fn")
    if activation is not None:
        if activation not in ACTIVATIONS:
            raise ValueError(
                f"unknown activation_fn {activation!r}; choose one of {sorted(ACTIVATIONS)}"
            )
        policy_kwargs["activation_fn"] = ACTIVATIONS[activation]
    kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


# ------------------------------------------------------------------------------ environments


def _env_factory(config: Mapping[str, Any], rank: int, monitor_dir: str | None) -> Any:
    """One training environment: env (+ shield) (-> residual on a planner) -> episode totals
    -> Monitor -> penalty."""
    env = make_env(
        config["env_id"],
        shield=config["shield"],
        shield_params=config["shield_params"],
        env_kwargs=config["env_kwargs"],
    )
    env = wrap_residual(env, config["residual"])
    env = EpisodeSafetyInfo(env)
    filename = None if monitor_dir is None else str(Path(monitor_dir) / str(rank))
    env = Monitor(env, filename=filename, info_keywords=MONITOR_KEYWORDS)
    penalty = config["intervention_penalty"]
    if penalty["coef"] > 0.0:
        env = InterventionPenalty(env, penalty["coef"], penalty["mode"])
    env.action_space.seed(int(config["seed"]) + rank)
    return env


def build_vec_env(config: Mapping[str, Any], monitor_dir: str | Path | None = None) -> VecEnv:
    """``n_envs`` monitored environments: a SubprocVecEnv, or a DummyVecEnv when ``n_envs == 1``.

    Environment ``k`` is seeded with ``seed + k`` at its first reset.
    """
    n_envs = int(config["n_envs"])
    plain = {k: v for k, v in config.items()}
    mdir = None if monitor_dir is None else str(monitor_dir)
    fns = [partial(_env_factory, plain, rank, mdir) for rank in range(n_envs)]
    venv: VecEnv = DummyVecEnv(fns) if n_envs == 1 else SubprocVecEnv(fns)
    venv.seed(int(config["seed"]))
    return venv


# ------------------------------------------------------------------------------------ train


@dataclass(frozen=True)
class TrainResult:
    """Where a run wrote its files and how long it took."""

    run_dir: Path
    model_path: Path
    vecnormalize_path: Path
    timesteps: int
    wall_seconds: float
    #: Of ``wall_seconds``, the time spent collecting rollouts (the rest: updates, logging).
    collect_seconds: float = math.nan

    @property
    def steps_per_second(self) -> float:
        """Training throughput (environment steps per wall-clock second, updates included)."""
        return self.timesteps / self.wall_seconds if self.wall_seconds > 0 else float("nan")


def default_run_dir(config: Mapping[str, Any], root: str | Path = "runs") -> Path:
    """``runs/<EnvName>_<shield>_s<seed>_<YYYYmmdd-HHMMSS>``."""
    name = str(config["env_id"]).split("/")[-1]
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{name}_{config['shield']}_s{config['seed']}_{stamp}"


def train(
    config: Mapping[str, Any],
    run_dir: str | Path,
    progress_bar: bool = True,
    command: Sequence[str] | None = None,
    verbose: int = 0,
) -> TrainResult:
    """Train PPO as ``config`` says (see :func:`resolve_config`) and write the run folder.

    Args:
        config: Resolved configuration.
        run_dir: Output folder (created; existing files are overwritten).
        progress_bar: SB3's progress bar (tqdm + rich).
        command: The command line to record (default: ``sys.argv``).
        verbose: SB3 verbosity (0: quiet).

    Returns:
        The paths of the model and the normalisation statistics, steps and wall time.
    """
    check_env_config(config)
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    config = copy.deepcopy(dict(config))
    with open(run / "config.yaml", "w", encoding="utf-8") as f:
        yaml.safe_dump(config, f, sort_keys=False)
    cmd = list(command) if command is not None else [sys.executable, *sys.argv]
    (run / "command.txt").write_text(shlex.join(cmd) + "\n", encoding="utf-8")

    seed = int(config["seed"])
    set_random_seed(seed)
    # Same command, same seed, same machine: the same model (tests/test_training.py checks
    # it). Deterministic kernels where torch has a choice; a fixed thread count, since the
    # order of a parallel reduction changes its float result.
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.set_num_threads(int(config.get("torch_threads") or 1))
    kwargs = ppo_kwargs(config)
    policy = kwargs.pop("policy")
    # torch.distributions checks every Normal's arguments by default: about a third of the
    # batch-of-n_envs forward pass of each collected step, for arguments the policy makes
    # finite by construction (the results are the same with or without the checks).
    validate = torch.distributions.Distribution._validate_args
    torch.distributions.Distribution.set_default_validate_args(False)
    venv = build_vec_env(config, run / "monitor")
    try:
        venv = VecNormalize(venv, gamma=float(kwargs.get("gamma", 0.99)), **config["normalize"])
        try:
            model = PPO(policy, venv, seed=seed, verbose=verbose, **kwargs)
        except TypeError as err:
            raise ValueError(f"invalid PPO argument in config['ppo']: {err}") from err
        model.set_logger(configure(str(run / "logs"), ["csv", "tensorboard"]))
        bc_rounds = None
        if config["bc"]["planner"] is not None:
            start = time.perf_counter()
            bc_rounds = warm_start(model, venv, config, progress=progress_bar)
            bc_seconds = time.perf_counter() - start
            # The warm start alone, a run folder of its own (`training.evaluate RUN/bc`).
            (run / "bc").mkdir(exist_ok=True)
            model.save(run / "bc" / "model.zip")
            venv.save(str(run / "bc" / "vecnormalize.pkl"))
            for name in ("config.yaml", "command.txt"):
                (run / "bc" / name).write_bytes((run / name).read_bytes())
            with open(run / "bc" / "bc.json", "w", encoding="utf-8") as f:
                json.dump(finite_or_null({"seconds": bc_seconds, "rounds": bc_rounds}), f, indent=2)
        timer = PhaseTimer()
        callbacks = [SafetyMetricsCallback(), timer]
        ckpt = int(config.get("checkpoint_freq") or 0)
        if ckpt > 0:
            callbacks.append(
                CheckpointCallback(
                    save_freq=max(ckpt // int(config["n_envs"]), 1),
                    save_path=str(run / "checkpoints"),
                    name_prefix="ppo",
                    save_vecnormalize=True,
                )
            )
        if config["init_from"] is not None:
            load_initial_weights(model, venv, config["init_from"])
        start = time.perf_counter()
        callback = CallbackList(callbacks)

        warmup = int(config["critic_warmup"])
        if warmup > 0:
            # The critic learns the policy it starts from before the actor moves: PPO's first
            # advantages then come from a critic of this policy, not of the one that made the
            # initial weights (a planner's demonstrations, another run).
            actor = _actor_parameters(model.policy)
            for p in actor:
                p.requires_grad_(False)
            model.learn(total_timesteps=warmup, callback=callback, progress_bar=progress_bar)
            for p in actor:
                p.requires_grad_(True)
        model.learn(
            total_timesteps=int(config["n_timesteps"]) - warmup,
            callback=callback,
            progress_bar=progress_bar,
            reset_num_timesteps=warmup == 0,
        )
        wall = time.perf_counter() - start
        model_path = run / "model.zip"
        vecnorm_path = run / "vecnormalize.pkl"
        model.save(model_path)
        venv.save(str(vecnorm_path))
        summaries = venv.env_method("shield_summary")
        summary = {
            "env_id": config["env_id"],
            "shield": config["shield"],
            "seed": seed,
            "timesteps": int(model.num_timesteps),
            "wall_seconds": wall,
            "steps_per_second": model.num_timesteps / wall if wall > 0 else None,
            # Where the wall time went: collecting rollouts, and the rest (PPO's updates,
            # logging, checkpoints).
            "collect_seconds": timer.collect_seconds,
            "update_seconds": wall - timer.collect_seconds,
            "shield_stats": summaries if any(s is not None for s in summaries) else None,
            "bc": bc_rounds,
        }
        with open(run / "train_summary.json", "w", encoding="utf-8") as f:
            json.dump(finite_or_null(summary), f, indent=2)
    finally:
        venv.close()
        torch.distributions.Distribution.set_default_validate_args(validate)
    return TrainResult(
        run, model_path, vecnorm_path, int(model.num_timesteps), wall, timer.collect_seconds
    )


def _actor_parameters(policy: Any) -> list[torch.nn.Parameter]:
    """The parameters that shape the action distribution (not the critic's)."""
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    if not policy.share_features_extractor:
        params += list(policy.pi_features_extractor.parameters())
    return [*params, policy.log_std]


def load_initial_weights(model: Any, venv: VecNormalize, run_dir: str | Path) -> None:
    """Start ``model`` and ``venv`` from the run folder ``run_dir``: every network weight and
    the normalisation statistics. The log standard deviation stays the configured
    ``log_std_init`` (exploration is this run's choice).

    Raises:
        ValueError: when the folder's network or observations do not match this run's.
    """
    import pickle

    source = Path(run_dir)
    loaded = PPO.load(source / "model.zip", device="cpu")
    state = loaded.policy.state_dict()
    own = model.policy.state_dict()
    state["log_std"] = own["log_std"]
    mismatched = sorted(k for k in own if k not in state or state[k].shape != own[k].shape)
    if mismatched or set(state) != set(own):
        raise ValueError(
            f"init_from {str(source)!r}: its network does not match this run's "
            f"(parameters {mismatched or sorted(set(state) ^ set(own))})"
        )
    model.policy.load_state_dict(state)
    with open(source / "vecnormalize.pkl", "rb") as f:
        stats = pickle.load(f)
    if stats.obs_rms.mean.shape != venv.obs_rms.mean.shape:
        raise ValueError(
            f"init_from {str(source)!r}: observations of shape {stats.obs_rms.mean.shape}, "
            f"this run's are {venv.obs_rms.mean.shape}"
        )
    venv.obs_rms = stats.obs_rms
    venv.ret_rms = stats.ret_rms


# -------------------------------------------------------------------------------------- CLI


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of :func:`main`."""
    p = argparse.ArgumentParser(
        prog="python -m training.train",
        description="Train PPO on a safe_env environment, with or without the safety shield.",
    )
    p.add_argument("--env", default=APPROACH_ID, help="env id")
    p.add_argument(
        "--shield",
        default=None,
        help="none | cbf | dcbf | r1cbf | r2cbf | rdcbf (default: the hyperparameter file's)",
    )
    p.add_argument("--timesteps", type=int, default=None, help="total env steps")
    p.add_argument("--n-envs", type=int, default=None, help="parallel environments")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hyperparams", default=str(DEFAULT_HYPERPARAMS), help="YAML file")
    p.add_argument("--run-dir", default=None, help="output folder (default: under --runs-root)")
    p.add_argument("--runs-root", default="runs")
    p.add_argument(
        "--shield-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="shield parameter (repeatable), e.g. gamma=2.0",
    )
    p.add_argument(
        "--env-kwarg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="environment argument (repeatable), e.g. collision_penalty=1.0",
    )
    p.add_argument(
        "--intervention-penalty",
        type=float,
        default=None,
        metavar="K",
        help="shield-aware reward: subtract K * ||a_safe - a_nom|| (or K per intervention)",
    )
    p.add_argument("--penalty-mode", choices=PENALTY_MODES, default=None)
    p.add_argument(
        "--residual",
        default=None,
        metavar="PLANNER",
        help=f"residual policy: a correction to this planner's command ({', '.join(PLANNERS)}; "
        "none: plain PPO)",
    )
    p.add_argument(
        "--residual-scale",
        type=float,
        default=None,
        metavar="S",
        help="largest correction per action component, in normalised units (default 0.3)",
    )
    p.add_argument(
        "--bc",
        default=None,
        metavar="PLANNER",
        help=f"warm start: clone this planner ({', '.join(PLANNERS)}) with DAgger rounds before "
        "PPO (training.bc; bc.* keys set the sizes); none: from scratch",
    )
    p.add_argument(
        "--init-from",
        default=None,
        metavar="RUN_DIR",
        help="start from this run folder's weights and normalisation statistics "
        "(e.g. RUN/bc, a warm start)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config entry (repeatable), e.g. ppo.learning_rate=1e-4",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0)
    return p


def main(argv: Sequence[str] | None = None) -> TrainResult:
    """Parse the command line, train, print where the run went."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = resolve_config(
            args.env,
            hyperparams=args.hyperparams,
            seed=args.seed,
            shield=args.shield,
            n_timesteps=args.timesteps,
            n_envs=args.n_envs,
            shield_params=dict(parse_assignment(a) for a in args.shield_param),
            env_kwargs=dict(parse_assignment(a) for a in args.env_kwarg),
            intervention_penalty=args.intervention_penalty,
            penalty_mode=args.penalty_mode,
            residual=args.residual,
            residual_scale=args.residual_scale,
            bc=args.bc,
            init_from=args.init_from,
            overrides=args.set,
        )
        check_env_config(config)
        ppo_kwargs(config)
    except (ValueError, OSError) as err:
        parser.error(str(err))
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(config, args.runs_root)
    command = [
        sys.executable,
        "-m",
        "training.train",
        *(argv if argv is not None else sys.argv[1:]),
    ]
    result = train(
        config, run_dir, progress_bar=not args.no_progress, command=command, verbose=args.verbose
    )
    print(
        f"trained {result.timesteps} steps in {result.wall_seconds:.1f} s "
        f"({result.steps_per_second:.0f} steps/s); run folder: {result.run_dir}"
    )
    return result


if __name__ == "__main__":
    main()
