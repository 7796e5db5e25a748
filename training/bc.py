"""A warm start for PPO: behaviour cloning of a planner, refined by DAgger rounds.

PPO from a random network does not find scenario B's task (the grasp, then the drive through
the clutter) in the steps this machine can give it. :func:`warm_start` gives it a start: the
policy network is fitted to a planner's commands before PPO trains it. The result is still a
plain PPO policy (the network outputs the command itself; no planner runs at evaluation).

1. **Demonstrations.** The planner (``--bc route``, any name of
   :data:`training.rollout.PLANNERS`) drives ``episodes`` episodes of the training
   environment (the same shield, parameters and env arguments). Every step records the
   observation, the planner's normalised command (the label) and the env's reward.
2. **DAgger rounds** (Ross, Gordon, Bagnell, AISTATS 2011). The cloned network drives, the
   planner's command at each visited state is recorded as its label (the planner reads the
   environment's state, as in :class:`safe_env.residual.ResidualWrapper`); in round ``k`` each
   step follows the planner with probability ``beta ** k`` instead. Labels from the states the
   network itself reaches are what plain cloning lacks.
3. **The fit.** The observation normaliser (VecNormalize's ``obs_rms``) and the reward
   normaliser (``ret_rms``, from the running discounted returns VecNormalize itself tracks)
   are set from the recorded data, then the actor's mean is fitted to the labels (squared
   error, labels clipped to the action bounds) and the critic to the recorded discounted
   returns of the normalised reward, so that PPO starts with a critic of the policy it trains.
   The log standard deviation keeps its configured initial value.

Episode ``i`` of demonstration round ``k`` is reset with seed
``BC_SEED_BASE + 100_000 * k + 1000 * seed + i`` (disjoint from the evaluation's held-out
seeds 1000-1099 and the generated held-out ones from 100000).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.running_mean_std import RunningMeanStd

from training.common import make_env
from training.executor import Job, run_jobs
from training.rollout import PLANNERS, make_planner

__all__ = [
    "BC_DEFAULTS",
    "BC_SEED_BASE",
    "Demonstrations",
    "check_bc",
    "collect",
    "fit",
    "warm_start",
]

#: First reset seed of the demonstrations (see the module docstring).
BC_SEED_BASE = 500_000
#: The ``bc`` entry of a training configuration, its defaults (``planner: null``: no warm start).
BC_DEFAULTS: dict[str, Any] = {
    "planner": None,
    "options": {},
    "episodes": 40,
    "dagger_rounds": 2,
    "dagger_episodes": 20,
    "beta": 0.5,
    "epochs": 30,
    "batch_size": 256,
    "learning_rate": 1.0e-3,
}


def check_bc(bc: Mapping[str, Any] | None) -> dict[str, Any]:
    """The ``bc`` entry with its defaults filled in, checked.

    Raises:
        ValueError: naming the key and its value, for an unknown key, planner or a bad number.
    """
    given = dict(bc or {})
    unknown = set(given) - set(BC_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown bc keys {sorted(unknown)}; allowed: {sorted(BC_DEFAULTS)}")
    out = {**copy.deepcopy(BC_DEFAULTS), **given}
    if out["planner"] in (None, "none"):
        out["planner"] = None
    elif out["planner"] not in PLANNERS:
        raise ValueError(
            f"bc.planner must be one of {sorted(PLANNERS)} or none, got {out['planner']!r}"
        )
    out["options"] = dict(out["options"] or {})
    for key, low in (
        ("episodes", 1),
        ("dagger_rounds", 0),
        ("dagger_episodes", 1),
        ("epochs", 1),
        ("batch_size", 1),
    ):
        value = out[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise ValueError(f"bc.{key} must be an integer >= {low}, got {value!r}")
    for key in ("beta", "learning_rate"):
        value = out[key]
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise ValueError(f"bc.{key} must be a number, got {value!r}")
        out[key] = float(value)
    if not 0.0 <= out["beta"] <= 1.0:
        raise ValueError(f"bc.beta must be in [0, 1], got {out['beta']!r}")
    if not (np.isfinite(out["learning_rate"]) and out["learning_rate"] > 0.0):
        raise ValueError(f"bc.learning_rate must be > 0, got {out['learning_rate']!r}")
    return out


@dataclass
class Demonstrations:
    """Recorded steps of every episode, concatenated in episode order.

    Attributes:
        obs: Observations (N, obs_dim), as the environment returned them (not normalised).
        actions: The planner's normalised commands at those states, the labels (N, 8).
        rewards: The environment's reward of each step (N,).
        starts: Index of each episode's first step (episodes,).
        success, collided: Per episode.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    starts: np.ndarray
    success: np.ndarray
    collided: np.ndarray

    @classmethod
    def concat(cls, parts: list[Demonstrations]) -> Demonstrations:
        offsets = np.cumsum([0] + [len(p.rewards) for p in parts[:-1]])
        return cls(
            np.concatenate([p.obs for p in parts]),
            np.concatenate([p.actions for p in parts]),
            np.concatenate([p.rewards for p in parts]),
            np.concatenate([p.starts + o for p, o in zip(parts, offsets, strict=True)]),
            np.concatenate([p.success for p in parts]),
            np.concatenate([p.collided for p in parts]),
        )

    def episode_slices(self) -> list[slice]:
        """Each episode's steps."""
        ends = [*self.starts[1:].tolist(), len(self.rewards)]
        return [slice(int(s), int(e)) for s, e in zip(self.starts, ends, strict=True)]


class _Actor:
    """The policy's deterministic action, as SB3 computes it: the VecNormalize wrapper's
    ``normalize_obs``, then the policy's own ``predict``. Pickled (for the worker processes) it
    carries copies of both, VecNormalize's statistics without its environments; in this process
    it reads them as they are, which the warm start leaves alone while a round runs."""

    def __init__(self, policy: Any, venv: Any) -> None:
        self.policy = policy
        self.normalizer = venv

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.policy.predict(self.normalizer.normalize_obs(obs), deterministic=True)
        return np.clip(action, -1.0, 1.0).astype(np.float32)


def _episode(
    config: Mapping[str, Any],
    planner: str,
    options: Mapping[str, Any],
    seed: int,
    actor: _Actor | None,
    beta: float,
) -> Demonstrations:
    """One episode: the planner labels every state; ``actor`` (when given) drives each step
    with probability ``1 - beta``, the planner otherwise."""
    torch.set_num_threads(1)
    env = make_env(
        config["env_id"],
        shield=config["shield"],
        shield_params=config["shield_params"],
        env_kwargs=config["env_kwargs"],
    )
    try:
        expert = make_planner(planner, env.unwrapped, **dict(options))
        obs, _ = env.reset(seed=int(seed))
        expert.reset()
        rng = np.random.default_rng(int(seed))
        observations, labels, rewards = [], [], []
        collided = success = done = False
        while not done:
            label, _ = expert.predict(obs)
            drive = label if actor is None or rng.random() < beta else actor(obs)
            observations.append(np.asarray(obs, dtype=np.float32))
            labels.append(np.asarray(label, dtype=np.float32))
            obs, reward, terminated, truncated, info = env.step(drive)
            rewards.append(float(reward))
            collided |= float(info.get("cost", 0.0)) > 0.0
            success = bool(info.get("is_success", False))
            done = bool(terminated or truncated)
    finally:
        env.close()
    return Demonstrations(
        np.stack(observations),
        np.stack(labels),
        np.asarray(rewards),
        np.zeros(1, dtype=np.int64),
        np.asarray([success]),
        np.asarray([collided]),
    )


def collect(
    config: Mapping[str, Any],
    bc: Mapping[str, Any],
    seeds: list[int],
    actor: _Actor | None = None,
    beta: float = 1.0,
    workers: int | None = None,
    desc: str = "demonstrations",
    progress: bool = True,
) -> Demonstrations:
    """Episodes of ``bc["planner"]`` (or of ``actor`` mixed with it) on ``config``'s env.

    Raises:
        RuntimeError: when an episode failed (its error and seed).
    """
    jobs = [
        Job((dict(config), bc["planner"], bc["options"], s, actor, beta), seed=s, label=desc)
        for s in seeds
    ]
    batch = run_jobs(_episode, jobs, workers=workers, desc=desc, progress=progress)
    batch.raise_failures()
    if batch.interrupted:
        raise KeyboardInterrupt
    return Demonstrations.concat(batch.done)


def _running_returns(demos: Demonstrations, gamma: float) -> np.ndarray:
    """The accumulator VecNormalize's reward normaliser tracks: ``ret = gamma * ret + r``,
    restarted at each episode."""
    out = np.empty_like(demos.rewards)
    for sl in demos.episode_slices():
        acc = 0.0
        for i in range(sl.start, sl.stop):
            acc = gamma * acc + demos.rewards[i]
            out[i] = acc
    return out


def _returns_to_go(rewards: np.ndarray, demos: Demonstrations, gamma: float) -> np.ndarray:
    out = np.empty_like(rewards)
    for sl in demos.episode_slices():
        acc = 0.0
        for i in range(sl.stop - 1, sl.start - 1, -1):
            acc = rewards[i] + gamma * acc
            out[i] = acc
    return out


def fit(
    model: Any,
    venv: Any,
    demos: Demonstrations,
    bc: Mapping[str, Any],
    seed: int,
) -> dict[str, float]:
    """Set ``venv``'s normalisers from ``demos`` and fit ``model``'s actor mean to the labels
    and its critic to the discounted returns (see the module docstring).

    Returns:
        The final epoch's mean actor and critic losses.
    """
    gamma = float(model.gamma)
    norm_obs = bool(getattr(venv, "norm_obs", False))
    norm_reward = bool(getattr(venv, "norm_reward", False))
    if norm_obs:
        rms = RunningMeanStd(shape=demos.obs.shape[1:])
        rms.update(demos.obs.astype(np.float64))
        venv.obs_rms = rms
        obs = venv.normalize_obs(demos.obs)
    else:
        obs = demos.obs
    rewards = demos.rewards
    if norm_reward:
        ret_rms = RunningMeanStd(shape=())
        ret_rms.update(_running_returns(demos, gamma))
        venv.ret_rms = ret_rms
        rewards = venv.normalize_reward(rewards)
    targets_v = _returns_to_go(np.asarray(rewards, dtype=np.float64), demos, gamma)

    policy = model.policy
    policy.set_training_mode(True)
    device = policy.device
    x = torch.as_tensor(obs, dtype=torch.float32, device=device)
    y = torch.as_tensor(np.clip(demos.actions, -1.0, 1.0), dtype=torch.float32, device=device)
    v = torch.as_tensor(targets_v, dtype=torch.float32, device=device)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    optimizer = torch.optim.Adam(params, lr=float(bc["learning_rate"]))
    gen = torch.Generator().manual_seed(int(seed))
    n = len(x)
    batch = int(bc["batch_size"])
    losses = {"actor": float("nan"), "critic": float("nan")}
    for _ in range(int(bc["epochs"])):
        order = torch.randperm(n, generator=gen)
        sums = [0.0, 0.0]
        for start in range(0, n, batch):
            idx = order[start : start + batch]
            features = policy.extract_features(x[idx])
            pi_features, vf_features = (
                features if isinstance(features, tuple) else (features, features)
            )
            mean = policy.action_net(policy.mlp_extractor.forward_actor(pi_features))
            value = policy.value_net(policy.mlp_extractor.forward_critic(vf_features)).flatten()
            loss_pi = torch.nn.functional.mse_loss(mean, y[idx])
            loss_v = torch.nn.functional.mse_loss(value, v[idx])
            optimizer.zero_grad()
            (loss_pi + loss_v).backward()
            optimizer.step()
            sums[0] += loss_pi.item() * len(idx)
            sums[1] += loss_v.item() * len(idx)
        losses = {"actor": sums[0] / n, "critic": sums[1] / n}
    policy.set_training_mode(False)
    return losses


def _seeds(seed: int, round_index: int, count: int) -> list[int]:
    base = BC_SEED_BASE + 100_000 * round_index + 1000 * int(seed)
    return [base + i for i in range(count)]


def warm_start(
    model: Any,
    venv: Any,
    config: Mapping[str, Any],
    workers: int | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Clone ``config["bc"]["planner"]`` into ``model`` (and ``venv``'s normalisers), with the
    configured DAgger rounds (see the module docstring).

    Returns:
        One record per round: episodes, steps, planner-driven share, success and collision
        counts of the round's episodes, and the losses after refitting.
    """
    bc = check_bc(config.get("bc"))
    if bc["planner"] is None:
        raise ValueError("warm_start needs bc.planner")
    seed = int(config["seed"])
    data = collect(config, bc, _seeds(seed, 0, bc["episodes"]), workers=workers, progress=progress)
    records = []
    losses = fit(model, venv, data, bc, seed)
    records.append(_record(0, 1.0, data, data, losses))
    for k in range(1, bc["dagger_rounds"] + 1):
        beta = bc["beta"] ** k
        new = collect(
            config,
            bc,
            _seeds(seed, k, bc["dagger_episodes"]),
            actor=_Actor(model.policy, venv),
            beta=beta,
            workers=workers,
            desc=f"DAgger round {k}",
            progress=progress,
        )
        data = Demonstrations.concat([data, new])
        losses = fit(model, venv, data, bc, seed + k)
        records.append(_record(k, beta, new, data, losses))
    return records


def _record(
    k: int, beta: float, new: Demonstrations, data: Demonstrations, losses: dict[str, float]
) -> dict[str, Any]:
    return {
        "round": k,
        "beta": beta,
        "episodes": len(new.starts),
        "steps": len(new.rewards),
        "success": int(new.success.sum()),
        "collided": int(new.collided.sum()),
        "total_steps": len(data.rewards),
        "loss_actor": losses["actor"],
        "loss_critic": losses["critic"],
    }
