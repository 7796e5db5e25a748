"""Nominal controllers (the paper's "global planner"): they know the goals, not the obstacles."""

from __future__ import annotations

import abc
import zlib
from typing import Any, Protocol, runtime_checkable

import gymnasium
import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "LOW_POSTURE",
    "GoalPlanner",
    "Planner",
    "RandomPlanner",
    "RoutePlanner",
    "VelocityPlanner",
]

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


class RandomPlanner(VelocityPlanner):
    """A stress test for a shield, not a planner: a command drawn uniformly inside the velocity
    bounds and held for ``hold`` seconds, then the next one, blind to goals and obstacles.

    The stream is seeded by ``seed`` and the episode's start (the robot's state and the
    obstacles' measured positions at ``reset``), so the same scenario and reset seed give the
    same commands in whichever process runs the episode.

    Args:
        env: The environment (any wrapper; the unwrapped env is read).
        hold: Seconds each command is held (> 0; rounded to whole control steps, at least one).
        seed: Mixed into the stream (other commands on the same episodes).

    Raises:
        ValueError: ``hold`` not finite and > 0, or ``seed`` negative.
    """

    def __init__(self, env: gymnasium.Env, hold: float = 0.5, seed: int = 0) -> None:
        if not (np.isfinite(hold) and hold > 0.0):
            raise ValueError(f"hold must be > 0 seconds, got {hold!r}")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.env = env.unwrapped
        self.hold = float(hold)
        self.seed = int(seed)
        self._steps = max(1, round(self.hold / float(self.env.control_dt)))
        self.reset()

    def reset(self) -> None:
        env = self.env
        q, _ = env.robot_state()
        positions, _ = env.measured_obstacle_arrays()
        start = np.concatenate([q, np.asarray(positions, dtype=np.float64).ravel()])
        self._rng = np.random.default_rng([self.seed, zlib.crc32(start.tobytes())])
        self._calls = 0
        self._u = np.zeros(8)

    def velocity(self) -> FloatArray:
        if self._calls % self._steps == 0:
            lo, hi = self.env.velocity_limits
            self._u = self._rng.uniform(lo, hi)
        self._calls += 1
        return self._u.copy()


#: The lowered travel posture (arm joints j1..j6, rad) the RoutePlanner takes under structures
#: too low for the home posture: the arm folded over the base, 0.12 m lower than home (top of
#: the capsules at 0.91 m instead of 1.02 m) within the same horizontal radius (0.44 m) and
#: with its capsules more than 0.04 m apart (found by a seeded search over the MJCF's
#: capsules, minimising the height at the home posture's radius).
LOW_POSTURE: tuple[float, ...] = (0.071, -0.58, -2.634, -1.811, 0.353, -0.103)


#: How far beyond ``map_padding`` the RoutePlanner's map grows to cover static obstacles (m).
MAP_EXTENSION = 3.0


def _horizontal_radius(state: Any) -> float:
    """Horizontal radius of an obstacle primitive about its centre (m)."""
    size = np.asarray(state.size, dtype=np.float64)
    if state.type == "sphere":
        return float(size[0])
    if state.type == "capsule":
        axis = np.asarray(state.rotation)[:2, 2] * size[0]
        return float(np.hypot(*axis) + size[1])
    return float(np.sum(np.abs(np.asarray(state.rotation)[:2, :]) * size, axis=1).max())


class RoutePlanner(VelocityPlanner):
    """A global nominal planner: routes the base around the static obstacles, in Rust.

    On each goal it plans a route on a grid of the base's plane whose cells are free when the
    robot's collision capsules (from the MJCF), with the arm in a travel posture, keep
    ``clearance`` from every static obstacle of the scenario; A* with a soft cost near
    obstacles, then shortcuts. The route is followed by a carrot ``lookahead`` ahead at
    ``speed_fraction`` of the base limit; where the home posture does not fit (under a table or
    a beam) the arm takes :data:`LOW_POSTURE`, and the base waits before such a stretch until
    it has. Near a goal with an end-effector target the arm reaches for it as GoalPlanner's
    does (damped least squares; the environment closes the gripper). When the remaining route
    has not shrunk by ``progress_distance`` for ``stall_time`` seconds (a shield holding the
    robot back, a blocked passage), the area ahead and the moving obstacles next to the robot
    are marked as costly and the route planned again from where the robot is. Each plan makes
    the moving obstacles' predicted sweeps costly (``moving_cost``; 0 turns it off); avoiding
    them is left to the shield. The carrot is the farthest route point in straight free sight
    (``sight_range``). Details:
    docs/architecture.md, "The route planner"; the core is ``rdcbf::planner``.

    Args:
        env: A :class:`~safe_env.envs.mobile_manipulator_v0.MobileManipulatorEnv`, possibly
            wrapped.
        postures: Travel postures (arm joints, most preferred first); None: the home keyframe's
            arm, then :data:`LOW_POSTURE`.
        map_padding: The map covers the start, the goals and this margin around them (m), and
            the static obstacles up to :data:`MAP_EXTENSION` beyond.
        on_no_route: ``"straight"``: without a route the goal is driven to in a straight line
            (``last_error`` keeps the :class:`~safe_env.errors.NoRouteError`); ``"raise"``:
            the error propagates from :meth:`velocity`.
        **params: The core's parameters (``RoutePlanner.default_params()`` lists them with
            their defaults, e.g. ``clearance``, ``resolution``, ``speed_fraction``,
            ``lookahead``, ``stall_time``, ``block_cost``, ``moving_cost``).

    Raises:
        InvalidInputError: naming an unknown parameter or a value outside its domain.

    Example:
        >>> import gymnasium, safe_env
        >>> env = gymnasium.make("safe_env/MobileManipulatorClutter-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> planner = RoutePlanner(env)
        >>> action, _ = planner.predict(obs)
        >>> action.shape, planner.report["status"]
        ((8,), 'route')
        >>> env.close()
    """

    def __init__(
        self,
        env: gymnasium.Env,
        postures: Any = None,
        map_padding: float = 2.0,
        on_no_route: str = "straight",
        **params: float,
    ) -> None:
        from safe_env import _rdcbf
        from safe_env.errors import InvalidInputError
        from safe_env.filter import robot_model

        if not (np.isfinite(map_padding) and map_padding > 0.0):
            raise InvalidInputError(f"map_padding must be > 0, got {map_padding!r}")
        if on_no_route not in ("straight", "raise"):
            raise InvalidInputError(
                f"on_no_route must be 'straight' or 'raise', got {on_no_route!r}"
            )
        self.env = env.unwrapped
        self.map_padding = float(map_padding)
        self.on_no_route = on_no_route
        robot = self.env.robot_description
        if postures is None:
            postures = [robot.q_home[2:], LOW_POSTURE]
        arr = np.asarray(postures, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 6:
            raise InvalidInputError(
                f"postures must be a sequence of 6 arm joint angles each, got shape {arr.shape}"
            )
        self.postures = arr
        model = self.env.model
        site = self.env.ee_site_id
        body_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.site_bodyid[site])
        names = [b.name for b in robot.bodies]
        if body_name not in names:
            raise InvalidInputError(f"the ee site's body {body_name!r} is not in the robot model")
        lo, hi = self.env.velocity_limits
        self._core = _rdcbf.RoutePlanner(
            robot_model(robot),
            lo,
            hi,
            arr,
            names.index(body_name),
            np.asarray(model.site_pos[site], dtype=np.float64),
            **params,
        )
        self.params: dict[str, float] = self._core.params
        self._qadr = robot.qpos_adr.copy()
        self._scenario: Any = None
        self._goal_index = -1
        self._time = -np.inf
        self._moving: NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self._moving_radii = np.zeros(0)
        self.last_error: Exception | None = None

    # -- episode bookkeeping
    def reset(self) -> None:
        """Rebuilds the map when the scenario changed and plans to the current goal."""
        env = self.env
        sc = env.scenario
        if sc is not self._scenario:
            states = env.measured_obstacles()
            kinds = [o.motion.kind for o in sc.obstacles]
            self._moving = np.array([k != "static" for k in kinds], dtype=bool)
            self._moving_radii = np.array(
                [_horizontal_radius(s) for s, m in zip(states, self._moving, strict=True) if m]
            )
            from safe_env.filter import obstacle_from_state

            static = [
                obstacle_from_state(s) for s, m in zip(states, self._moving, strict=True) if not m
            ]
            q, _ = env.robot_state()
            points = np.array([q[:2], *[g.base for g in sc.goals]], dtype=np.float64)
            lo = points.min(axis=0) - self.map_padding
            hi = points.max(axis=0) + self.map_padding
            # the detours a static layout forces may go beyond: the map also covers the static
            # obstacles (their centres + 0.5 m), up to MAP_EXTENSION beyond the padding
            centres = [s.position[:2] for s, m in zip(states, self._moving, strict=True) if not m]
            if centres:
                c = np.asarray(centres, dtype=np.float64)
                lo = np.maximum(np.minimum(lo, c.min(axis=0) - 0.5), lo - MAP_EXTENSION)
                hi = np.minimum(np.maximum(hi, c.max(axis=0) + 0.5), hi + MAP_EXTENSION)
            self._core.set_map(static, lo, hi)
            self._scenario = sc
        self._goal_index = -1
        self._time = -np.inf
        self._sync_goal()

    def _sync_goal(self) -> None:
        env = self.env
        index = env.goal_index
        if index == self._goal_index:
            return
        self._goal_index = index
        goals = env.scenario.goals
        if index >= len(goals):
            self._core.clear_goal()
            return
        goal = goals[index]
        q = env.data.qpos[self._qadr]
        self.last_error = None
        if self._moving.any():
            self._update_moving()
        from safe_env.errors import NoRouteError

        try:
            self._core.set_goal(q, goal.base, goal.ee, float(env.data.time))
        except NoRouteError as err:
            self.last_error = err
            if self.on_no_route == "raise":
                raise

    def _update_moving(self) -> None:
        pos, vel = self.env.measured_obstacle_arrays()
        self._core.set_moving(pos[self._moving], vel[self._moving], self._moving_radii)

    def velocity(self) -> FloatArray:
        """The nominal velocity command (8,) for the environment's current state."""
        env = self.env
        t = float(env.data.time)
        if env.scenario is not self._scenario or t < self._time:
            self.reset()  # a new episode (the caller need not call reset)
        self._time = t
        self._sync_goal()
        if self._moving.any():
            self._update_moving()
        return self._core.step(env.data.qpos[self._qadr], t)

    # -- introspection
    @property
    def route(self) -> FloatArray:
        """The current route's vertices (n, 2)."""
        return self._core.route

    @property
    def report(self) -> dict[str, Any]:
        """The core's report of the last step (``status``, ``plans``, ``stalls``, ...)."""
        return self._core.report

    @property
    def core(self) -> Any:
        """The native ``safe_env._rdcbf.RoutePlanner``."""
        return self._core
