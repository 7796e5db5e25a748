"""Nominal controllers (the paper's "global planner"): they know the goals, not the obstacles."""

from __future__ import annotations

import abc
from typing import Any, Protocol, runtime_checkable

import gymnasium
import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["GoalPlanner", "Planner", "VelocityPlanner"]

FloatArray = NDArray[np.float64]


@runtime_checkable
class Planner(Protocol):
    """What every planner of safe_env offers (GoalPlanner and the baselines in
    :mod:`safe_env.baselines`): it drives one environment, reading its state.

    ``reset()`` is called after every ``env.reset`` (it drops warm starts and memory);
    ``velocity()`` is the velocity command (8,) float64 for the current state; ``predict`` is
    the SB3 policy interface on top of it (normalised float32 action, no recurrent state).
    """

    def reset(self) -> None: ...

    def velocity(self) -> FloatArray: ...

    def predict(
        self,
        observation: Any = None,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]: ...


class VelocityPlanner(abc.ABC):
    """Base of the planners here: subclasses set ``self.env`` (the unwrapped environment) and
    implement :meth:`velocity`; this class adds the SB3 ``predict`` and a no-op ``reset``."""

    env: Any

    def reset(self) -> None:  # noqa: B027 (a deliberate no-op default, not abstract)
        """Forget what the last episode left behind (nothing, unless a subclass says so)."""

    @abc.abstractmethod
    def velocity(self) -> FloatArray:
        """The velocity command (8,) float64 for the environment's current state."""

    def predict(
        self,
        observation: Any = None,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], None]:
        """SB3 policy interface: the normalised action (8,) float32 and no recurrent state.

        The observation is ignored: the planner reads the environment's state.
        """
        action = np.clip(self.env.velocity_to_action(self.velocity()), -1.0, 1.0)
        return action.astype(np.float32), None


class GoalPlanner(VelocityPlanner):
    """P-control of the base toward the current goal and of the arm toward a posture or target.

    * Base: ``v = base_gain * (goal - base)``, saturated in norm to ``speed_fraction`` of the
      base velocity limit (the direction is kept, so the path is a straight line).
    * Arm: toward the nominal posture (the ``home`` keyframe) with ``arm_gain``; when the current
      goal has an end-effector target and the base is within ``reach_distance`` of its goal, a
      damped least-squares step on the end-effector position instead,
      ``dq = J^T (J J^T + damping^2 I)^-1 ee_gain (ee_goal - ee)`` with ``J`` the arm columns of
      ``mj_jacSite`` at the ``ee`` site.
    * The arm velocity is scaled down uniformly when a joint would exceed ``speed_fraction`` of
      its limit. The gripper is scripted by the environment.

    Obstacles are ignored: this is the nominal command a safety shield filters. It reads the
    environment's state (``env.unwrapped``), so it drives one environment, not a vector env.

    Args:
        env: A :class:`~safe_env.envs.mobile_manipulator_v0.MobileManipulatorEnv`, possibly
            wrapped.
        base_gain: Base position gain (1/s).
        arm_gain: Posture gain (1/s).
        ee_gain: End-effector position gain (1/s).
        reach_distance: Base distance to the goal below which the arm reaches for the target (m).
        damping: Damping of the least-squares step (m).
        speed_fraction: Fraction of the velocity limits the command may use, in (0, 1].

    Raises:
        ValueError: when a gain is not positive or ``speed_fraction`` is outside (0, 1].

    Example:
        >>> import gymnasium, safe_env
        >>> env = gymnasium.make("safe_env/MobileManipulatorApproach-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> action, _ = GoalPlanner(env).predict(obs)
        >>> action.shape, action.dtype
        ((8,), dtype('float32'))
        >>> env.close()
    """

    def __init__(
        self,
        env: gymnasium.Env,
        base_gain: float = 2.0,
        arm_gain: float = 2.0,
        ee_gain: float = 8.0,
        reach_distance: float = 0.35,
        damping: float = 0.05,
        speed_fraction: float = 1.0,
    ) -> None:
        for name, value in (
            ("base_gain", base_gain),
            ("arm_gain", arm_gain),
            ("ee_gain", ee_gain),
            ("reach_distance", reach_distance),
            ("damping", damping),
        ):
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        if not 0.0 < speed_fraction <= 1.0:
            raise ValueError(f"speed_fraction must be in (0, 1], got {speed_fraction!r}")
        self.env = env.unwrapped
        self.base_gain = float(base_gain)
        self.arm_gain = float(arm_gain)
        self.ee_gain = float(ee_gain)
        self.reach_distance = float(reach_distance)
        self.damping = float(damping)
        self.speed_fraction = float(speed_fraction)
        robot = self.env.robot_description
        self.q_nominal = robot.q_home.copy()
        self._arm_vadr = robot.qvel_adr[2:].copy()
        self._jac = np.zeros((3, self.env.model.nv))

    def velocity(self) -> FloatArray:
        """The nominal velocity command (8,) for the environment's current state."""
        env = self.env
        lo, hi = env.velocity_limits
        q, _ = env.robot_state()
        u = np.zeros(8)
        goals = env.scenario.goals
        if env.goal_index >= len(goals):
            return u
        goal = goals[env.goal_index]
        error = goal.base - q[:2]
        v = self.base_gain * error
        v_max = self.speed_fraction * float(min(hi[0], hi[1], -lo[0], -lo[1]))
        speed = float(np.linalg.norm(v))
        if speed > v_max:
            v *= v_max / speed
        u[:2] = v
        if goal.ee is not None and float(np.linalg.norm(error)) < self.reach_distance:
            mujoco.mj_jacSite(env.model, env.data, self._jac, None, env.ee_site_id)
            jac = self._jac[:, self._arm_vadr]
            ee = env.data.site_xpos[env.ee_site_id]
            rhs = self.ee_gain * (goal.ee - ee)
            gram = jac @ jac.T + self.damping**2 * np.eye(3)
            dq = jac.T @ np.linalg.solve(gram, rhs)
        else:
            dq = self.arm_gain * (self.q_nominal[2:] - q[2:])
        limit = self.speed_fraction * np.minimum(hi[2:], -lo[2:])
        ratio = float(np.max(np.abs(dq) / limit))
        if ratio > 1.0:
            dq /= ratio
        u[2:] = dq
        return u
