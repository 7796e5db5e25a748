"""Domain randomization: the mobile manipulator in a new generated scenario at every reset."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer
from numpy.typing import NDArray

from safe_env.envs.mobile_manipulator_v0 import MobileManipulatorEnv, check_obstacle_capacity
from safe_env.envs.model_builder import build_model
from safe_env.generator import (
    DIFFICULTIES,
    FAMILIES,
    MAX_OBSTACLES,
    envelope_scenario,
    generate_scenario,
)
from safe_env.scenario import Scenario, load_scenario

__all__ = ["SCENARIO_SEED_BOUND", "MobileManipulatorRandomEnv"]

#: ``reset()`` without a seed draws the next scenario seed in ``[0, SCENARIO_SEED_BOUND)``.
SCENARIO_SEED_BOUND = 2**31 - 1


class MobileManipulatorRandomEnv(MobileManipulatorEnv):
    """``safe_env/MobileManipulatorRandom-v0``: a new generated scenario at every reset.

    ``reset(seed=s)`` loads ``safe_env.generate_scenario(s, difficulty, family)`` (so a seed
    replays its scenario exactly, and the scenario's name ``gen-<difficulty>-<family>-<s>``
    tells how to rebuild it); ``reset()`` without a seed draws the next scenario seed from the
    env's RNG (``np_random``), so a seeded sequence of resets is reproducible too. Everything
    else is :class:`~safe_env.envs.mobile_manipulator_v0.MobileManipulatorEnv`: the same
    observation and action spaces (obstacles padded to ``max_obstacles``), rewards, cost and
    shield hooks. The MuJoCo model (and the renderer, which holds it) is rebuilt at each reset
    whose scenario differs from the current one.

    Attributes (on ``env.unwrapped``):
        scenario: The current :class:`~safe_env.scenario.Scenario`, replaced at each reset
            (before the reset returns; a shield reads its uncertainty bounds from it). Before the
            first reset it is :func:`safe_env.generator.envelope_scenario`: seed 0's layout with
            the tier's largest disturbance and velocity error and the id's longest episode.
        scenario_seed: The seed of the current scenario (None before the first reset); also in
            the reset ``info`` as ``"scenario_seed"``.
        difficulty, family: The constructor's arguments.

    Episode length: a ``TimeLimit`` is fixed when the env is made, but each scenario has its own
    ``max_episode_steps``, so this env truncates itself: ``truncated`` is True at the step where
    the episode reaches the current scenario's ``max_episode_steps`` (``scenario_time_limit``,
    on by default). ``gymnasium.make`` wraps it in a ``TimeLimit`` of
    :data:`safe_env.generator.MAX_EPISODE_STEPS`, the longest generated episode (so
    ``env.spec.max_episode_steps`` is that bound; it never truncates first); passing
    ``max_episode_steps`` to ``gymnasium.make`` replaces both by that fixed limit.

    Args:
        difficulty: ``"easy"``, ``"hard"`` (default: the paper's uncertainty levels, the tier
            for training and held-out tests) or ``"extreme"``.
        family: One of :data:`safe_env.generator.FAMILIES`, or None (default) to draw it from
            each scenario seed.
        scenario_time_limit: Truncate at each scenario's ``max_episode_steps``.
        obstacle_speed: If given, overrides every drawn scenario's speed scale (the generator's
            speed rule then no longer holds).
        **kwargs: The other arguments of ``MobileManipulatorEnv`` (``max_obstacles``, reward
            weights, ``render_mode``, ...), except ``scenario``.

    Raises:
        ValueError: for an unknown difficulty or family, a ``scenario`` argument, or a
            ``max_obstacles`` below :data:`safe_env.generator.MAX_OBSTACLES` (a reset may draw
            that many).
    """

    def __init__(
        self,
        difficulty: str = "hard",
        family: str | None = None,
        scenario_time_limit: bool = True,
        obstacle_speed: float | None = None,
        **kwargs: Any,
    ) -> None:
        if not isinstance(difficulty, str) or difficulty not in DIFFICULTIES:
            raise ValueError(f"difficulty must be one of {DIFFICULTIES}, got {difficulty!r}")
        if family is not None and (not isinstance(family, str) or family not in FAMILIES):
            raise ValueError(f"family must be one of {FAMILIES} or None, got {family!r}")
        if "scenario" in kwargs:
            raise ValueError(
                "scenario cannot be given to MobileManipulatorRandom-v0 (it generates one at "
                f"every reset), got {kwargs['scenario']!r}"
            )
        if "max_obstacles" in kwargs:
            # Any reset may draw the generator's largest count: fail now, not at some reset.
            check_obstacle_capacity(
                MAX_OBSTACLES, kwargs["max_obstacles"], "the generator's largest count,"
            )
        self.difficulty = difficulty
        self.family = family
        self.scenario_time_limit = bool(scenario_time_limit)
        self._obstacle_speed = obstacle_speed
        self.scenario_seed: int | None = None
        self._elapsed_steps = 0
        super().__init__(
            scenario=envelope_scenario(difficulty, family), obstacle_speed=obstacle_speed, **kwargs
        )
        # After the parent's EzPickle call: a pickled copy is rebuilt with these arguments.
        utils.EzPickle.__init__(
            self,
            difficulty=difficulty,
            family=family,
            scenario_time_limit=scenario_time_limit,
            obstacle_speed=obstacle_speed,
            **kwargs,
        )

    # --------------------------------------------------------------------------- scenarios

    def _load(self, scenario: Scenario) -> None:
        """Makes ``scenario`` current, rebuilding the MuJoCo model and the renderer."""
        if self._obstacle_speed is not None:
            scenario = scenario.with_obstacle_speed(self._obstacle_speed)
        check_obstacle_capacity(len(scenario.obstacles), self.max_obstacles)
        built = build_model(scenario, self.width, self.height)
        ratio = scenario.control_dt / float(built.model.opt.timestep)
        if abs(ratio - self.frame_skip) > 1e-6:
            raise ValueError(
                f"scenario.control_dt must be {self.dt} s like the first scenario's, got "
                f"{scenario.control_dt}"
            )
        self.scenario = scenario
        self._built = built
        self.model = built.model
        self.data = mujoco.MjData(self.model)
        self.init_qpos = self.data.qpos.ravel().copy()
        self.init_qvel = self.data.qvel.ravel().copy()
        old = self.mujoco_renderer
        old.close()
        self.mujoco_renderer = MujocoRenderer(
            self.model,
            self.data,
            old.default_cam_config,
            old.width,
            old.height,
            old.max_geom,
            self.camera_id,
            self.camera_name,
            old._vopt,
        )
        self._setup_indices()
        self._reset_episode_state()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        if seed is None:
            scenario_seed = int(self.np_random.integers(SCENARIO_SEED_BOUND))
        else:
            scenario_seed = int(seed)
        if scenario_seed != self.scenario_seed:
            data = generate_scenario(scenario_seed, self.difficulty, self.family)
            self._load(load_scenario(data))
            self.scenario_seed = scenario_seed
        self._elapsed_steps = 0
        obs, info = super().reset(seed=seed, options=options)
        info["scenario_seed"] = scenario_seed
        return obs, info

    def step(
        self, action: NDArray[np.floating]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        self._elapsed_steps += 1
        if self.scenario_time_limit and self._elapsed_steps >= self.scenario.max_episode_steps:
            truncated = True
        return obs, reward, terminated, truncated, info

    @property
    def elapsed_steps(self) -> int:
        """Steps since the last reset (what ``scenario_time_limit`` compares)."""
        return self._elapsed_steps
