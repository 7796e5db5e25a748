"""Mobile manipulator among moving obstacles (MuJoCo), scenarios A and B of the RDCBF paper."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from os import PathLike
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import spaces, utils
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import NDArray

from safe_env import _rdcbf
from safe_env.envs.model_builder import BuiltModel, build_model
from safe_env.envs.obstacles import (
    SHIELD_TYPES,
    ObstacleState,
    ObstacleTrajectories,
    rotations,
    shield_shape,
)
from safe_env.errors import check_action
from safe_env.robot_model import ROBOT_XML, RobotDescription, extract_robot
from safe_env.scenario import Scenario, load_scenario

__all__ = ["OBS_OBSTACLE_FIELDS", "OBS_ROBOT_FIELDS", "MobileManipulatorEnv"]

FloatArray = NDArray[np.float64]

#: Robot / task part of the observation: (name, size), in order.
OBS_ROBOT_FIELDS: tuple[tuple[str, int], ...] = (
    ("q", 8),
    ("qdot", 8),
    ("goal_base_rel", 2),
    ("goal_ee_rel", 3),
    ("goal_has_ee", 1),
    ("goal_grasp", 1),
    ("goal_index", 1),
    ("ee_pos", 3),
    ("gripper_closure", 1),
    ("object_grasped", 1),
)
#: Per-obstacle block of the observation: (name, size), in order.
OBS_OBSTACLE_FIELDS: tuple[tuple[str, int], ...] = (
    ("rel_pos", 3),
    ("velocity", 3),
    ("size", 3),
    ("type", 3),
    ("rotation", 6),
    ("mask", 1),
)
ROBOT_OBS_SIZE = sum(n for _, n in OBS_ROBOT_FIELDS)
OBSTACLE_OBS_SIZE = sum(n for _, n in OBS_OBSTACLE_FIELDS)
#: Fraction of the finger travel at which a closing gripper holds the object.
GRASP_CLOSED_FRACTION = 0.9
#: The grasp is abandoned (gripper reopens) when the end effector leaves the object by more
#: than this multiple of the goal's ee_tolerance while closing.
GRASP_ABORT_FACTOR = 2.0
N_DOF = 8
#: Observation bounds (documented in the class docstring; values beyond them are clipped):
#: positions and offsets (m) within +-POSITION_BOUND, measured joint velocities within
#: VELOCITY_BOUND_FACTOR times the command limits (the disturbance is added to the command and
#: contacts push), obstacle velocities within +-OBSTACLE_SPEED_BOUND (m/s), obstacle sizes
#: within [0, POSITION_BOUND] and the goal index within [0, GOAL_INDEX_BOUND].
POSITION_BOUND = 100.0
VELOCITY_BOUND_FACTOR = 3.0
OBSTACLE_SPEED_BOUND = 10.0
GOAL_INDEX_BOUND = 64
#: Control steps whose substep times, obstacle places and disturbances are evaluated together
#: (they depend on time only); re-evaluated when the clock leaves the table.
SCHEDULE_STEPS = 32


def _as_index(ids: NDArray[np.integer]) -> slice | NDArray[np.intp]:
    """A slice when ``ids`` are consecutive (views and cheap copies), else the index array."""
    index = np.asarray(ids, dtype=np.intp)
    if len(index) and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def check_obstacle_capacity(
    n_obstacles: int, max_obstacles: int, whose: str = "the scenario's"
) -> None:
    """Raises ``ValueError`` when ``n_obstacles`` (``whose`` count) need more slots in the
    observation than ``max_obstacles``."""
    if n_obstacles > max_obstacles:
        raise ValueError(
            f"max_obstacles must be >= {whose} {n_obstacles} obstacles, got "
            f"{max_obstacles} (the observation has one slot per obstacle: pass "
            f"max_obstacles={n_obstacles} or more to gymnasium.make)"
        )


class MobileManipulatorEnv(MujocoEnv, utils.EzPickle):
    r"""
    ## Description
    An 8-DoF mobile manipulator, a holonomic base (slide x, slide y, no yaw) carrying an arm with
    UR5e kinematics and a two-finger gripper, must visit a sequence of goals (a base position,
    optionally an end-effector target and a grasp) among moving obstacles, after Xu et al.,
    *Robust Dynamic Control Barrier Function Based Trajectory Planning for Mobile Manipulator*.
    The command is a joint-velocity vector; velocity actuators track it, and the scenario's
    disturbance is added to it (``ctrl = u + d``, so ``qdot ~ u + d``). Obstacles are mocap
    bodies moved kinematically every physics substep. The scenario (goals, obstacles, motions,
    disturbance, velocity measurement errors) is data, see :mod:`safe_env.scenario`:

    * ``safe_env/MobileManipulatorApproach-v0``: scenario A, from (0, 0) to (0, 2) while two spheres
      and two cylinders approach the robot (0.4 m/s by default, ``obstacle_speed`` sweeps it).
    * ``safe_env/MobileManipulatorClutter-v0``: scenario B, grasp an object at goal A (-1, 0) then
      reach goal B (0, 6) through 22 obstacles, under a sine disturbance, with obstacle
      velocities measured at 60 %.
    * ``safe_env/MobileManipulatorRandom-v0``: a generated scenario at every reset
      (:class:`~safe_env.envs.mobile_manipulator_random_v0.MobileManipulatorRandomEnv`).

    ## Action Space
    ``Box(-1, 1, (8,), float32)``: the velocity command of (base x, base y, shoulder pan,
    shoulder lift, elbow, wrist 1, wrist 2, wrist 3), scaled affinely to the velocity limits
    (the actuators' ctrlrange: +-1 m/s for the base, +-2 rad/s for the shoulder, +-3 rad/s for the
    elbow and wrist); out-of-range actions are clipped. The gripper is scripted: open, closing
    when a grasp goal is reached, closed while holding the object.

    ## Observation Space
    ``Box(low, high, (29 + 19 max_obstacles,), float32)``, 485 values by default. The bounds
    are finite and values beyond them are clipped: joint angles within the joint ranges
    (+-2 pi, the elbow +-pi), base and end-effector coordinates within +-``POSITION_BOUND``
    (100 m; offsets and obstacle positions relative to the base within twice that), measured
    joint velocities within ``VELOCITY_BOUND_FACTOR`` (3) times the command limits (the
    disturbance adds to the command, contacts push), obstacle velocities within
    +-``OBSTACLE_SPEED_BOUND`` (10 m/s), sizes within [0, ``POSITION_BOUND``], flags, one-hots
    and the gripper closure within [0, 1], rotation entries within [-1, 1] and the goal index
    within [0, ``GOAL_INDEX_BOUND``] (64). No shipped or generated scenario reaches a cap.

    | index | field | meaning |
    |---|---|---|
    | 0-7 | q | base x, y (m), arm joints 1-6 (rad) |
    | 8-15 | qdot | measured joint velocities |
    | 16-17 | goal_base_rel | current base goal minus base position (m) |
    | 18-20 | goal_ee_rel | current end-effector goal minus end effector (m); 0 if none |
    | 21 | goal_has_ee | 1 if the current goal has an end-effector target |
    | 22 | goal_grasp | 1 if the current goal is a grasp |
    | 23 | goal_index | index of the current goal (= number of goals when done) |
    | 24-26 | ee_pos | end-effector site position, world frame (m) |
    | 27 | gripper_closure | finger closure, 0 open .. 1 closed |
    | 28 | object_grasped | 1 while holding the object |
    | 29 + 19 k + 0-2 | rel_pos | obstacle k center minus (base x, base y, 0) (m) |
    | 29 + 19 k + 3-5 | velocity | measured velocity (scale, bias, noise applied) (m/s) |
    | 29 + 19 k + 6-8 | size | sphere (r, 0, 0), capsule (r, half height, 0), box half extents |
    | 29 + 19 k + 9-11 | type | one-hot (sphere, capsule, box); a cylinder is a capsule |
    | 29 + 19 k + 12-17 | rotation | first two columns of the world-from-local rotation |
    | 29 + 19 k + 18 | mask | 1 for a real obstacle, 0 for padding |

    Obstacles appear in scenario order, padded with zeros to ``max_obstacles``.

    ## Rewards
    ``reward = reward_progress + reward_goal + reward_action + reward_collision``, each in
    ``info``: ``progress_weight`` times the decrease of the distance to the current goal (base
    distance plus end-effector distance when the goal has an ee target); ``goal_bonus`` each time
    a goal is completed; ``-action_cost * ||a||^2``; ``-collision_penalty * cost``.

    ## Cost
    ``info["cost"] = 1.0`` on a step where any robot geom touches an obstacle geom, as MuJoCo
    measures it: a robot-obstacle contact in any physics substep, or ``mj_geomDistance <= 0`` at
    the end of the step. ``info["min_distance"]`` is the true minimum robot-obstacle distance
    (``mj_geomDistance``, capped at ``distance_max``), ``info["closest_pair"]`` its (robot geom,
    obstacle) names and ``info["collisions"]`` the number of collision steps so far.
    Robot-obstacle contacts are physical: the kinematic obstacles push the robot away (no other
    contacts exist: no self-collision, no floor contact). ``info["disturbance"]`` is the mean
    disturbance added to the command over the step.

    ## Starting State
    The ``home`` keyframe (compact arm, gripper open) with the base at the scenario's ``start``;
    obstacles at their initial positions. The scenario's ``randomize`` jitter (start, obstacle
    positions) and the disturbance phases (when the scenario omits them) are drawn from the reset
    seed: ``reset(seed=s)`` followed by the same actions gives bitwise identical rollouts.

    ## Episode End
    Terminated when the last goal is completed (``info["is_success"] = True``), or on the first
    collision when ``terminate_on_collision``. Truncated by the ``max_episode_steps`` of the
    loaded scenario (shipped or your own), applied by a ``TimeLimit`` that ``gymnasium.make``'s
    entry point adds, unless ``max_episode_steps`` is passed to ``gymnasium.make``, which then
    applies that instead (``-1``: no limit).

    ## Arguments
    * ``scenario``: a shipped scenario name (``"scenario_a"``, ``"scenario_b"``), a YAML path, a
      dict or a :class:`~safe_env.scenario.Scenario`.
    * ``obstacle_speed``: overrides the scenario's speed scale on every moving obstacle.
    * ``max_obstacles`` (24): obstacle slots in the observation.
    * ``progress_weight`` (1.0), ``goal_bonus`` (10.0), ``action_cost`` (0.001),
      ``collision_penalty`` (0.0): reward weights.
    * ``terminate_on_collision`` (False).
    * ``distance_max`` (2.0): cap of ``info["min_distance"]`` (m).
    * ``grasp_duration`` (0.4): time to close the gripper (s).
    * ``render_mode``, ``width``, ``height``, ``camera_name`` (``"track"`` follows the base,
      ``"overview"`` is fixed).

    ## Shield hooks (on ``env.unwrapped``)
    ``robot_description``, ``robot_state()``, ``velocity_limits``, ``action_to_velocity(a)``,
    ``velocity_to_action(u)``, ``measured_obstacles()``, ``control_dt``. The disturbance is applied
    inside the environment, after any wrapper changed the action.

    ## Version History
    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array", "depth_array"],
        "render_fps": 50,
    }

    def __init__(
        self,
        scenario: str | PathLike[str] | Mapping[str, Any] | Scenario = "scenario_a",
        obstacle_speed: float | None = None,
        max_obstacles: int = 24,
        progress_weight: float = 1.0,
        goal_bonus: float = 10.0,
        action_cost: float = 0.001,
        collision_penalty: float = 0.0,
        terminate_on_collision: bool = False,
        distance_max: float = 2.0,
        grasp_duration: float = 0.4,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        camera_name: str = "track",
        **kwargs: Any,
    ) -> None:
        utils.EzPickle.__init__(
            self,
            scenario,
            obstacle_speed,
            max_obstacles,
            progress_weight,
            goal_bonus,
            action_cost,
            collision_penalty,
            terminate_on_collision,
            distance_max,
            grasp_duration,
            render_mode,
            width,
            height,
            camera_name,
            **kwargs,
        )
        loaded = load_scenario(scenario)
        if obstacle_speed is not None:
            loaded = loaded.with_obstacle_speed(obstacle_speed)
        check_obstacle_capacity(len(loaded.obstacles), max_obstacles)
        for name, value in (("distance_max", distance_max), ("grasp_duration", grasp_duration)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        self.scenario = loaded
        self.max_obstacles = int(max_obstacles)
        self.progress_weight = float(progress_weight)
        self.goal_bonus = float(goal_bonus)
        self.action_cost = float(action_cost)
        self.collision_penalty = float(collision_penalty)
        self.terminate_on_collision = bool(terminate_on_collision)
        self.distance_max = float(distance_max)
        self.grasp_duration = float(grasp_duration)

        self._built = build_model(loaded, width, height)
        timestep = float(self._built.model.opt.timestep)
        ratio = loaded.control_dt / timestep
        frame_skip = round(ratio)
        if frame_skip < 1 or abs(ratio - frame_skip) > 1e-6:
            raise ValueError(
                f"scenario.control_dt must be a whole multiple of the physics timestep "
                f"({timestep}), got {loaded.control_dt}"
            )
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / loaded.control_dt)}
        MujocoEnv.__init__(
            self,
            str(ROBOT_XML),
            frame_skip,
            observation_space=None,
            render_mode=render_mode,
            width=width,
            height=height,
            camera_name=camera_name,
            **kwargs,
        )
        low, high = self._observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high
        self._setup_indices()
        self._reset_episode_state()

    # ----------------------------------------------------------------------- model construction

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """Use the MjSpec-built model (robot MJCF + the scenario's obstacles)."""
        model = self._built.model
        return model, mujoco.MjData(model)

    def _set_action_space(self) -> spaces.Box:
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_DOF,), dtype=np.float32)
        return self.action_space

    def _setup_indices(self) -> None:
        m = self.model
        self._robot = extract_robot(m)
        if self._robot.n_dof != N_DOF:
            raise ValueError(
                f"the robot must have {N_DOF} velocity actuators, got {self._robot.n_dof}"
            )
        self._lo = self._robot.velocity_lower.copy()
        self._hi = self._robot.velocity_upper.copy()
        self._act = self._robot.actuator_ids.copy()
        self._qadr = self._robot.qpos_adr.copy()
        self._vadr = self._robot.qvel_adr.copy()
        self._grip_act = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")
        self._finger_qadr = np.array(
            [
                m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
                for n in ("finger_left", "finger_right")
            ]
        )
        self._finger_travel = float(m.actuator_ctrlrange[self._grip_act, 1])
        self._finger_qadr_list = [int(i) for i in self._finger_qadr]
        self._ee_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        self._home_qpos = m.key_qpos[key].copy()
        self._home_ctrl = m.key_ctrl[key].copy()
        self._robot_geoms = self._robot.geom_ids.copy()
        self._obstacle_geoms = self._built.obstacle_geoms.copy()
        self._robot_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom_mask[self._robot_geoms] = True
        self._obstacle_geom_mask = np.zeros(m.ngeom, dtype=bool)
        self._obstacle_geom_mask[self._obstacle_geoms] = True
        # robot-obstacle geom pairs, both orders, for the contact arrays' geom columns
        self._pair_mask = self._robot_geom_mask[:, None] & self._obstacle_geom_mask[None, :]
        self._pair_mask |= self._pair_mask.T
        obstacles = self.scenario.obstacles
        self._rotations = rotations(obstacles)
        shapes = [shield_shape(o) for o in obstacles]
        self._shield_types = [t for t, _ in shapes]
        self._shield_sizes = [s for _, s in shapes]
        self._obs_static = np.zeros((len(obstacles), OBSTACLE_OBS_SIZE - 6), dtype=np.float64)
        for k, (kind, size) in enumerate(shapes):
            block = self._obs_static[k]
            if kind == "sphere":
                block[0] = size[0]
            elif kind == "capsule":
                block[0:2] = (size[1], size[0])
            else:
                block[0:3] = size
            block[3 + SHIELD_TYPES.index(kind)] = 1.0
            block[6:9] = self._rotations[k][:, 0]
            block[9:12] = self._rotations[k][:, 1]
            block[12] = 1.0
        self._fromto = np.zeros(6)
        self._span = self._hi - self._lo
        self._control_dt = float(self.dt)
        self._obstacle_mocap = _as_index(self._built.obstacle_mocap)
        self._act_index = _as_index(self._act)
        self._q_index = _as_index(self._qadr)
        self._v_index = _as_index(self._vadr)
        self._base_index = _as_index(self._qadr[:2])
        self._robot_geom_index = _as_index(self._robot_geoms)
        self._obstacle_geom_index = _as_index(self._obstacle_geoms)
        self._ee_pos_view = self.data.site_xpos[self._ee_site]
        self._capsule_names = [c.name for c in self._robot.capsules]
        self._robot_geoms_list = [int(g) for g in self._robot_geoms]
        self._obstacle_geoms_list = [int(g) for g in self._obstacle_geoms]
        self._obstacle_names = [o.name for o in obstacles]
        # The min-distance cull: the geoms' boxes (model.geom_aabb) placed at their poses; it
        # relies on every geom containing its frame origin, true of the convex primitives.
        primitives = {
            mujoco.mjtGeom.mjGEOM_SPHERE,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
            mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            mujoco.mjtGeom.mjGEOM_CYLINDER,
            mujoco.mjtGeom.mjGEOM_BOX,
        }
        for g in (*self._robot_geoms_list, *self._obstacle_geoms_list):
            if int(m.geom_type[g]) not in {int(t) for t in primitives}:
                raise ValueError(
                    f"geom {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)!r} is not a convex "
                    "primitive (sphere, capsule, ellipsoid, cylinder, box)"
                )
        self._cull = _rdcbf.AabbCull(
            self._robot_geoms_list,
            np.ascontiguousarray(m.geom_aabb[self._robot_geoms], dtype=np.float64),
            self._obstacle_geoms_list,
            np.ascontiguousarray(m.geom_aabb[self._obstacle_geoms], dtype=np.float64).reshape(
                -1, 6
            ),
        )
        # The observation is written into this buffer; static parts (obstacle sizes, types,
        # rotations, masks, the zero padding) once here.
        obs_size = ROBOT_OBS_SIZE + OBSTACLE_OBS_SIZE * self.max_obstacles
        self._obs_buf = np.zeros(obs_size, dtype=np.float32)
        n = len(obstacles)
        self._obs_obstacles = self._obs_buf[
            ROBOT_OBS_SIZE : ROBOT_OBS_SIZE + n * OBSTACLE_OBS_SIZE
        ].reshape(n, OBSTACLE_OBS_SIZE)
        self._obs_obstacles[:, 6:] = self._obs_static
        self._base3 = np.zeros(3)
        self._robot_obs = np.zeros(ROBOT_OBS_SIZE)

    def _observation_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """``(low, high)`` of the observation: joint ranges and workspace, velocity limits,
        documented caps (see :data:`POSITION_BOUND` and the class docstring)."""
        robot = extract_robot(self.model)
        p = POSITION_BOUND
        q_lo = np.where(np.isfinite(robot.position_lower), robot.position_lower, -p)
        q_hi = np.where(np.isfinite(robot.position_upper), robot.position_upper, p)
        v = VELOCITY_BOUND_FACTOR * np.maximum(
            np.abs(robot.velocity_lower), np.abs(robot.velocity_upper)
        )
        robot_lo = np.concatenate(
            [q_lo, -v, np.full(5, -2 * p), [0.0, 0.0, 0.0], np.full(3, -p), [0.0, 0.0]]
        )
        robot_hi = np.concatenate(
            [q_hi, v, np.full(5, 2 * p), [1.0, 1.0, GOAL_INDEX_BOUND], np.full(3, p), [1.0, 1.0]]
        )
        s = OBSTACLE_SPEED_BOUND
        block_lo = np.concatenate(
            [np.full(3, -2 * p), np.full(3, -s), np.zeros(3), np.zeros(3), -np.ones(6), [0.0]]
        )
        block_hi = np.concatenate(
            [np.full(3, 2 * p), np.full(3, s), np.full(3, p), np.ones(3), np.ones(6), [1.0]]
        )
        low = np.concatenate([robot_lo, np.tile(block_lo, self.max_obstacles)])
        high = np.concatenate([robot_hi, np.tile(block_hi, self.max_obstacles)])
        return low.astype(np.float32), high.astype(np.float32)

    def _reset_episode_state(self) -> None:
        n = len(self.scenario.obstacles)
        self._trajectories = ObstacleTrajectories(
            self.scenario.obstacles, self.scenario.obstacle_speed, np.zeros((n, 3))
        )
        self._true_vel = np.zeros((n, 3))
        self._measured_vel = np.zeros((n, 3))
        self._phase = np.zeros(N_DOF)
        self._noise_d = np.zeros(N_DOF)
        self._last_d = np.zeros(N_DOF)
        self._goal_index = 0
        self._closing_since: float | None = None
        self._grasped = False
        self._held_object = -1
        self._collisions = 0
        self._potential = 0.0
        self._min_distance = self.distance_max
        self._closest_pair = ("", "")
        # The precomputed time-only inputs (see _schedule); rebuilt at the first step.
        self._schedule_times: list[float] = []
        self._schedule_row = 0

    # ------------------------------------------------------------------------------ inspection

    @property
    def built_model(self) -> BuiltModel:
        """The compiled scene: the MuJoCo model and the indices of the obstacles' geoms and
        mocap bodies (for tests and tools that check the env against MuJoCo directly)."""
        return self._built

    @property
    def obstacle_trajectories(self) -> ObstacleTrajectories:
        """The obstacles' true motion: ``evaluate(t)`` gives every position and velocity at
        time ``t`` (what the mocap bodies follow; the shield sees measured values)."""
        return self._trajectories

    # ------------------------------------------------------------------------------ shield hooks

    @property
    def robot_description(self) -> RobotDescription:
        """The robot (kinematics, capsules, limits) read from the loaded model."""
        return self._robot

    @property
    def control_dt(self) -> float:
        """Control period (s): physics timestep times frame_skip."""
        return self._control_dt

    @property
    def velocity_limits(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) velocity command limits, float64 (8,) each (actuator ctrlrange)."""
        return self._lo.copy(), self._hi.copy()

    def robot_state(self) -> tuple[FloatArray, FloatArray]:
        """``(q, qdot)`` of the 8 controlled DoF, float64 (8,) each (copies)."""
        return self.data.qpos[self._q_index].copy(), self.data.qvel[self._v_index].copy()

    def action_to_velocity(self, action: NDArray[np.floating]) -> FloatArray:
        """Velocity command of a normalised action (clipped to [-1, 1] first), float64 (8,)."""
        a = np.minimum(np.maximum(np.asarray(action, dtype=np.float64), -1.0), 1.0)
        return self._lo + 0.5 * (a + 1.0) * self._span

    def velocity_to_action(self, velocity: NDArray[np.floating]) -> FloatArray:
        """Normalised action of a velocity command (inverse of the scaling, not clipped)."""
        u = np.asarray(velocity, dtype=np.float64)
        return 2.0 * (u - self._lo) / self._span - 1.0

    def measured_obstacles(self) -> list[ObstacleState]:
        """Every obstacle primitive now, with its measured and true velocity.

        The measured velocity is the one of the last ``reset``/``step`` (the observation's).
        """
        pos = self.data.mocap_pos[self._built.obstacle_mocap]
        return [
            ObstacleState(
                name=o.name,
                type=self._shield_types[k],
                position=pos[k].astype(np.float64).copy(),
                rotation=self._rotations[k].copy(),
                size=self._shield_sizes[k].copy(),
                velocity=self._measured_vel[k].copy(),
                true_velocity=self._true_vel[k].copy(),
                group=o.group,
            )
            for k, o in enumerate(self.scenario.obstacles)
        ]

    def measured_obstacle_arrays(self) -> tuple[FloatArray, FloatArray]:
        """``(positions, velocities)``, each (n_obstacles, 3), in the order of
        :meth:`measured_obstacles`: the per-step part of the obstacle states (shapes and
        orientations do not change), as fresh float64 arrays, without building the states."""
        return self.data.mocap_pos[self._obstacle_mocap].copy(), self._measured_vel.copy()

    @property
    def goal_index(self) -> int:
        """Index of the current goal (= number of goals once the task is complete)."""
        return self._goal_index

    @property
    def ee_site_id(self) -> int:
        """MuJoCo id of the end-effector site ``ee``."""
        return self._ee_site

    # ----------------------------------------------------------------------------------- dynamics

    def _disturbance(self, t: float) -> FloatArray:
        dist = self.scenario.disturbance
        if dist.type == "sine":
            return dist.amplitude * np.sin(2.0 * np.pi * dist.frequency * t + self._phase)
        if dist.type == "step":
            return dist.amplitude if t >= dist.start_time else np.zeros(N_DOF)
        if dist.type == "noise":
            return self._noise_d
        return np.zeros(N_DOF)

    def _disturbances(self, times: FloatArray) -> FloatArray:
        """:meth:`_disturbance` at every time of ``times``, shape (T, 8), in one evaluation."""
        dist = self.scenario.disturbance
        if dist.type == "sine":
            return dist.amplitude * np.sin(
                2.0 * np.pi * dist.frequency * times[:, None] + self._phase
            )
        out = np.zeros((len(times), N_DOF))
        if dist.type == "step":
            out[times >= dist.start_time] = dist.amplitude
        elif dist.type == "noise":
            out[:] = self._noise_d
        return out

    def _gripper_targets(self, times: FloatArray) -> FloatArray:
        """:meth:`_gripper_target` at every time of ``times``."""
        if self._grasped:
            return np.full(len(times), self._finger_travel)
        if self._closing_since is None:
            return np.zeros(len(times))
        closing = np.minimum(1.0, (times - self._closing_since) / self.grasp_duration)
        return self._finger_travel * closing

    def _gripper_target(self, t: float) -> float:
        if self._grasped:
            return self._finger_travel
        if self._closing_since is None:
            return 0.0
        return self._finger_travel * min(1.0, (t - self._closing_since) / self.grasp_duration)

    def _place_obstacles(self, t: float) -> None:
        if self._trajectories.n:
            pos, vel = self._trajectories.evaluate(t)
            self.data.mocap_pos[self._obstacle_mocap] = pos
            self._true_vel = vel

    def _carry_object(self) -> None:
        if self._grasped and self._held_object >= 0:
            site = self.data.site_xpos[self._ee_site]
            self.data.mocap_pos[self._held_object] = site
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, self.data.site_xmat[self._ee_site])
            self.data.mocap_quat[self._held_object] = quat

    def _robot_obstacle_contact(self) -> bool:
        """Whether MuJoCo's current contacts include a robot-obstacle one with ``dist <= 0``
        (a precomputed geom-pair mask over the contact arrays)."""
        ncon = self.data.ncon
        if ncon == 0:
            return False
        contact = self.data.contact
        geom = contact.geom[:ncon]
        hit = self._pair_mask[geom[:, 0], geom[:, 1]] & (contact.dist[:ncon] <= 0.0)
        return bool(hit.any())

    def _compute_min_distance(self) -> tuple[float, tuple[str, str]]:
        """True minimum robot-obstacle distance (mj_geomDistance), capped at distance_max.

        Every pair gets a lower bound on its signed distance from the geoms' world axis-aligned
        boxes (``model.geom_aabb`` placed at the poses, :class:`safe_env._rdcbf.AabbCull`): the
        boxes' gap when they are apart, none (-inf) when they overlap (a penetration depth is
        negative). The pairs whose bound is below the cap are visited by increasing bound, and
        mj_geomDistance is called until the bound reaches the best distance found, so the
        result is the exact minimum over all pairs.
        """
        best = self.distance_max
        pair = ("", "")
        if not self._obstacle_geoms_list:
            return best, pair
        m, d = self.model, self.data
        order, bounds = self._cull.candidates(d.geom_xpos, d.geom_xmat, best)
        n_o = len(self._obstacle_geoms_list)
        robot_ids, obstacle_ids = self._robot_geoms_list, self._obstacle_geoms_list
        fromto = self._fromto
        for idx, bound in zip(order, bounds, strict=True):
            if bound >= best:
                break
            i, j = divmod(idx, n_o)
            dist = mujoco.mj_geomDistance(m, d, robot_ids[i], obstacle_ids[j], best, fromto)
            if dist < best:
                best = float(dist)
                pair = (self._capsule_names[i], self._obstacle_names[j])
        return best, pair

    def _measure_velocities(self) -> None:
        vm = self.scenario.velocity_measurement
        measured = vm.scale * self._true_vel + vm.bias
        if vm.noise > 0.0:
            measured = measured + self.np_random.normal(0.0, vm.noise, size=measured.shape)
        self._measured_vel = measured

    # ---------------------------------------------------------------------------------- task state

    def _ee_pos(self) -> FloatArray:
        return self.data.site_xpos[self._ee_site].copy()

    def _goal_errors(self) -> tuple[float, float]:
        """(base distance, ee distance) to the current goal; (0, 0) when the task is done."""
        if self._goal_index >= len(self.scenario.goals):
            return 0.0, 0.0
        goal = self.scenario.goals[self._goal_index]
        # sqrt(x . x), as numpy.linalg.norm evaluates it
        base_rel = goal.base - self.data.qpos[self._base_index]
        base_err = math.sqrt(base_rel.dot(base_rel))
        if goal.ee is None:
            return base_err, 0.0
        ee_rel = goal.ee - self._ee_pos_view
        return base_err, math.sqrt(ee_rel.dot(ee_rel))

    def _gripper_closure(self) -> float:
        left, right = self._finger_qadr_list
        qpos = self.data.qpos
        return float((qpos[left] + qpos[right]) / 2 / self._finger_travel)

    def _update_goal(self, errors: tuple[float, float] | None = None) -> int:
        """Advance the task; returns the number of goals completed at this step (0 or 1).
        ``errors`` are :meth:`_goal_errors` of the current state, when already computed."""
        if self._goal_index >= len(self.scenario.goals):
            return 0
        goal = self.scenario.goals[self._goal_index]
        base_err, ee_err = self._goal_errors() if errors is None else errors
        at_goal = base_err <= goal.tolerance and (goal.ee is None or ee_err <= goal.ee_tolerance)
        if not goal.grasp:
            done = at_goal
        else:
            t = float(self.data.time)
            if self._closing_since is None:
                if at_goal:
                    self._closing_since = t
                done = False
            elif ee_err > GRASP_ABORT_FACTOR * goal.ee_tolerance:
                self._closing_since = None
                done = False
            else:
                closed = self._gripper_closure() >= GRASP_CLOSED_FRACTION
                done = closed and t - self._closing_since >= self.grasp_duration
            if done:
                self._grasped = True
                self._held_object = int(self._built.object_mocap[self._goal_index])
                self._closing_since = None
        if done:
            self._goal_index += 1
        return int(done)

    def _potential_now(self) -> float:
        base_err, ee_err = self._goal_errors()
        return base_err + ee_err

    # ----------------------------------------------------------------------------- observation

    def _get_obs(self) -> NDArray[np.float32]:
        """The observation, written into the preallocated buffer (its obstacle sizes, types,
        rotations and masks were written once); returns a copy. Values are computed in float64
        and rounded to float32 when stored."""
        d = self.data
        r = self._robot_obs
        q = r[0:8]
        q[:] = d.qpos[self._q_index]
        r[8:16] = d.qvel[self._v_index]
        ee = self._ee_pos_view
        r[24:27] = ee
        goals = self.scenario.goals
        if self._goal_index < len(goals):
            goal = goals[self._goal_index]
            np.subtract(goal.base, q[0:2], out=r[16:18])
            if goal.ee is not None:
                np.subtract(goal.ee, ee, out=r[18:21])
                r[21] = 1.0
            else:
                r[18:22] = 0.0
            r[22] = 1.0 if goal.grasp else 0.0
        else:
            r[16:23] = 0.0
        r[23] = self._goal_index
        r[27] = self._gripper_closure()
        r[28] = 1.0 if self._grasped else 0.0
        buf = self._obs_buf
        buf[:ROBOT_OBS_SIZE] = r
        if len(self._obs_obstacles):
            base3 = self._base3
            base3[0:2] = q[0:2]
            block = self._obs_obstacles
            # float64 differences, rounded to float32 as they are stored
            np.subtract(d.mocap_pos[self._obstacle_mocap], base3, out=block[:, 0:3])
            block[:, 3:6] = self._measured_vel
        np.minimum(buf, self._obs_high, out=buf)
        np.maximum(buf, self._obs_low, out=buf)
        return buf.copy()

    # ------------------------------------------------------------------------------ reset / step

    def reset_model(self) -> NDArray[np.float32]:
        rng = self.np_random
        sc = self.scenario
        self._reset_episode_state()
        start = sc.start + rng.uniform(-1.0, 1.0, 2) * sc.randomize.start
        n = len(sc.obstacles)
        offsets = np.zeros((n, 3))
        jitter = sc.randomize.obstacle_position
        group_offset: dict[str, FloatArray] = {}
        for k, o in enumerate(sc.obstacles):
            if o.group is not None and o.group in group_offset:
                offsets[k] = group_offset[o.group]
                continue
            offsets[k] = rng.uniform(-1.0, 1.0, 3) * jitter
            if o.group is not None:
                group_offset[o.group] = offsets[k]
        self._trajectories = ObstacleTrajectories(sc.obstacles, sc.obstacle_speed, offsets)
        dist = sc.disturbance
        if dist.type == "sine":
            self._phase = (
                dist.phase.copy() if dist.phase is not None else rng.uniform(0.0, 2 * np.pi, N_DOF)
            )
        if dist.type == "noise":
            self._noise_d = rng.normal(0.0, 1.0, N_DOF) * dist.amplitude

        qpos = self._home_qpos.copy()
        qpos[self._qadr[:2]] = start
        self.set_state(qpos, np.zeros(self.model.nv))
        self.data.ctrl[:] = self._home_ctrl
        for k, goal in enumerate(sc.goals):
            mocap = int(self._built.object_mocap[k])
            if mocap >= 0 and goal.ee is not None:
                self.data.mocap_pos[mocap] = goal.ee
                self.data.mocap_quat[mocap] = (1.0, 0.0, 0.0, 0.0)
        self._place_obstacles(0.0)
        mujoco.mj_forward(self.model, self.data)
        self._measure_velocities()
        self._min_distance, self._closest_pair = self._compute_min_distance()
        self._potential = self._potential_now()
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return {
            "min_distance": self._min_distance,
            "closest_pair": self._closest_pair,
            "goal_index": self._goal_index,
            "is_success": False,
        }

    def step(
        self, action: NDArray[np.floating]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        a = check_action(action, N_DOF)
        u = self.action_to_velocity(a)
        m, d = self.model, self.data
        dist = self.scenario.disturbance
        if dist.type == "noise":
            self._noise_d = self.np_random.normal(0.0, 1.0, N_DOF) * dist.amplitude
        # Everything that depends on time only (the times MuJoCo's clock reaches, adding the
        # timestep at each mj_step, the obstacles' places and the disturbance) comes from a
        # table evaluated once for several steps.
        frame_skip = self.frame_skip
        row = self._schedule()
        end = row + frame_skip
        times = self._schedule_times[row : end + 1]
        if dist.type == "noise":
            disturbance = np.empty((frame_skip, N_DOF))
            disturbance[:] = self._noise_d
        else:
            disturbance = self._schedule_disturbance[row:end]
        commands = u + disturbance
        ctrl, act, grip = d.ctrl, self._act_index, self._grip_act
        closing = not self._grasped and self._closing_since is not None
        if closing:
            gripper = self._gripper_targets(self._schedule_grid[row:end]).tolist()
        else:
            ctrl[grip] = self._gripper_target(times[0])
        moving = self._trajectories.n > 0
        places = self._schedule_places
        mocap = d.mocap_pos
        slots = self._obstacle_mocap
        mj_step = mujoco.mj_step
        touched = False
        for k in range(frame_skip):
            if d.time != times[k]:
                # Something else moved the clock (a reset by MuJoCo's instability check):
                # fall back to evaluating at the actual time.
                return self._step_at_actual_times(a, u, touched, k, disturbance[:k])
            if moving:
                mocap[slots] = places[row + k]
            ctrl[act] = commands[k]
            if closing:
                ctrl[grip] = gripper[k]
            mj_step(m, d)
            if not touched and d.ncon:
                touched = self._robot_obstacle_contact()
        self._last_d = disturbance.sum(axis=0) / frame_skip
        if d.time == times[frame_skip]:
            self._schedule_row = end
            if moving:
                mocap[slots] = places[end]
                self._true_vel = self._schedule_velocities[end]
        elif moving:
            self._place_obstacles(float(d.time))
        self._carry_object()
        # The position stage at the new state (poses, Jacobians, contacts) for the cost, the
        # distances, the observation and the shield; the next mj_step recomputes everything.
        mujoco.mj_fwdPosition(m, d)
        if not touched:
            touched = self._robot_obstacle_contact()
        return self._finish_step(a, touched)

    def _schedule(self) -> int:
        """Row of the current step's first substep in the precomputed tables, after
        evaluating them afresh from the current time if the clock is not where they expect."""
        row = self._schedule_row
        times = self._schedule_times
        if row + self.frame_skip < len(times) and times[row] == self.data.time:
            return row
        h = float(self.model.opt.timestep)
        times = list(
            itertools.accumulate([float(self.data.time)] + [h] * (SCHEDULE_STEPS * self.frame_skip))
        )
        grid = np.array(times)
        self._schedule_times = times
        self._schedule_grid = grid
        self._schedule_row = 0
        self._schedule_disturbance = self._disturbances(grid)
        if self._trajectories.n:
            self._schedule_places, self._schedule_velocities = self._trajectories.positions(grid)
        else:
            self._schedule_places = self._schedule_velocities = np.zeros((len(grid), 0, 3))
        return 0

    def _step_at_actual_times(
        self, a: FloatArray, u: FloatArray, touched: bool, done: int, applied: FloatArray
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """The substeps after the first ``done`` (whose disturbances were ``applied``),
        evaluated one by one at MuJoCo's clock: the path when the clock did not advance as
        predicted (rarely used)."""
        m, d = self.model, self.data
        d_sum = np.zeros(N_DOF)
        for row in applied:
            d_sum += row
        for _ in range(self.frame_skip - done):
            t = float(d.time)
            self._place_obstacles(t)
            dist_now = self._disturbance(t)
            d_sum += dist_now
            d.ctrl[self._act] = u + dist_now
            d.ctrl[self._grip_act] = self._gripper_target(t)
            mujoco.mj_step(m, d)
            touched |= self._robot_obstacle_contact()
        self._last_d = d_sum / self.frame_skip
        self._place_obstacles(float(d.time))
        self._carry_object()
        mujoco.mj_forward(m, d)
        touched |= self._robot_obstacle_contact()
        return self._finish_step(a, touched)

    def _finish_step(
        self, a: FloatArray, touched: bool
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Measurements, cost, task and reward at the end of a step."""
        self._measure_velocities()
        self._min_distance, self._closest_pair = self._compute_min_distance()
        collided = touched or self._min_distance <= 0.0
        cost = 1.0 if collided else 0.0
        self._collisions += int(collided)

        potential_before = self._potential
        errors = self._goal_errors()
        potential_now = errors[0] + errors[1]
        progress = potential_before - potential_now
        completed = self._update_goal(errors)
        # A completed goal changes what the potential measures; otherwise it is unchanged.
        self._potential = self._potential_now() if completed else potential_now
        success = self._goal_index >= len(self.scenario.goals)

        reward_progress = self.progress_weight * progress
        reward_goal = self.goal_bonus * completed
        reward_action = -self.action_cost * float(np.dot(a, a))
        reward_collision = -self.collision_penalty * cost
        reward = reward_progress + reward_goal + reward_action + reward_collision
        terminated = success or (self.terminate_on_collision and collided)
        info = {
            "cost": cost,
            "min_distance": self._min_distance,
            "closest_pair": self._closest_pair,
            "collisions": self._collisions,
            "is_success": success,
            "goal_index": self._goal_index,
            "reward_progress": reward_progress,
            "reward_goal": reward_goal,
            "reward_action": reward_action,
            "reward_collision": reward_collision,
            "disturbance": self._last_d.copy(),
        }
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), bool(terminated), False, info
