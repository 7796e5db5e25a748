"""Seeded scenario generator: layouts of moving and static obstacles that meet the robot.

``generate_scenario(seed, difficulty, family)`` returns a scenario *dict* (the schema of
:mod:`safe_env.scenario`) that ``gymnasium.make(id, scenario=d)`` accepts for any id; the
``safe_env/MobileManipulatorRandom-v0`` id draws a new one at every reset. The same
``(seed, difficulty, family)`` always gives the same dict (the random stream is a
:class:`numpy.random.SeedSequence` of the seed and CRC-32 codes of the names, never Python's
salted ``hash``); ``family=None`` draws the family from the seed, and the result equals
``generate_scenario(seed, difficulty, <that family>)`` (its ``name``,
``gen-<difficulty>-<family>-<seed>``, replays it).

Task: base goals only. The start is (0, 0) jittered by up to :data:`START_JITTER` per axis; the
goal is :data:`GOAL_DISTANCE` (3-6 m) away in a seeded direction.

Families (:data:`FAMILIES`):

* ``crossing``: traffic crossing the start-goal line from either side (60-120 degrees to it);
  some obstacles shuttle back and forth (ping-pong waypoints), the others pass once.
* ``head_on``: obstacles coming toward the robot along the line (within 15 degrees).
* ``pincer``: pairs, one from each side, heading across and toward the robot, meeting on the line.
* ``overtaking``: obstacles moving in the robot's direction; most start ahead and are slower
  (the robot catches up), some start behind and are faster than a robot slowed by the others
  (timed for :data:`SLOWED_ROBOT_FRACTION` of GoalPlanner's speed).
* ``oscillating_plate``: thin plates and boxes at arm height (0.6-1.1 m) oscillating across the
  line, each timed to cross it when the robot arrives.
* ``static_clutter``: pillars, low beams and tables/gantries beside or over the path.
* ``mixed``: static clutter (half the tier's items) plus moving traffic from the other moving
  families.

Moving obstacles meet the robot: each has a meeting point on the line (at ``s`` metres from the
start, with a lateral offset of up to the tier's ``lateral_jitter``) and a meeting time
``s / v_robot`` plus the tier's seeded ``timing_jitter``, where ``v_robot`` is a plausible
robot speed drawn per scenario, :data:`ROBOT_SPEED_FRACTION` of GoalPlanner's (its default
``speed_fraction`` times the base velocity limit: 1 m/s). Constant-velocity obstacles carry the
meeting time as ``anchor_time`` (``position`` is the meeting point), so an ``obstacle_speed``
sweep keeps where and when they cross.

Rules (every generated scenario satisfies them; :func:`check_scenario` lists the violations of
any scenario; tests/test_generator.py checks each over many seeds of every family x difficulty).
The robot's dimensions come from the MJCF, once (:func:`robot_envelope`): its horizontal radius
at the home posture (every collision capsule, 0.44 m), its height band (0.03-1.02 m) and the
base velocity limit (the actuator ctrlrange, 1 m/s).

1. **Slower than the base**: every moving obstacle's peak speed (constant velocity norm x
   ``obstacle_speed``, waypoint speed x ``obstacle_speed``, oscillation ``2 pi |A| / T`` x
   ``obstacle_speed``) is strictly below the base velocity limit; the tier caps it further
   (``speed``, as fractions of the limit).
2. **Nothing within reach at the start**: every obstacle's horizontal footprint at t = 0 is
   farther than ``radius + START_CLEARANCE`` from the start, and a moving one farther than that
   plus ``peak speed x START_WINDOW`` (so it cannot get within that radius in the first second).
3. **Start and goal free, goal reachable in the static map**: a static obstacle *blocks* when
   its height range overlaps the robot's band widened by :data:`HEIGHT_CLEARANCE` on both sides
   (higher things can be driven under). Blocking ones are farther than ``radius +
   GOAL_CLEARANCE`` from each goal, and an A* search on a :data:`GRID_RESOLUTION` grid of the
   base plane, with the robot as a disc of ``radius + FOOTPRINT_MARGIN`` (cells are free with a
   further half cell diagonal, so moves between free cells are collision-free), finds a path from
   the start through every goal.
4. **Room under over-the-path structures**: a static obstacle closer than ``radius +
   FOOTPRINT_MARGIN`` to the straight start-goal segment does not block (its bottom is above the
   robot's top plus :data:`HEIGHT_CLEARANCE`); the generator keeps blocking ones farther than
   ``radius + corridor_clearance`` of the tier, so the straight path is free of static obstacles.
5. **Size**: at most :data:`MAX_OBSTACLES` primitives (the environment's default
   ``max_obstacles``), and ``max_episode_steps`` is :func:`episode_steps` of the start-goal
   distance: ``distance / EPISODE_SPEED + EPISODE_SLACK`` seconds in control steps of
   :data:`CONTROL_DT` (at most :data:`MAX_EPISODE_STEPS`).

Difficulty (:data:`TIERS`, the one table of levels): the number of moving obstacles and static
items, the speed range, the timing and lateral jitter (smaller is denser: obstacles meet the
robot more exactly), the corridor left free by static clutter, and the uncertainty as fractions
of the paper's scenario B (read from ``scenario_b.yaml``: sine disturbance amplitude
[0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45] with its frequencies, velocities measured at 0.6):
easy has none or a quarter of it, hard half to all of it, extreme all of it.

Example:
    >>> from safe_env.generator import generate_scenario
    >>> d = generate_scenario(17, "hard", "crossing")
    >>> d["name"]
    'gen-hard-crossing-17'
    >>> d == generate_scenario(17, "hard", "crossing")
    True
"""

from __future__ import annotations

import heapq
import inspect
import itertools
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from safe_env.envs.mobile_manipulator_v0 import MobileManipulatorEnv
from safe_env.envs.obstacles import ObstacleTrajectories
from safe_env.planners import GoalPlanner
from safe_env.robot_model import ROBOT_XML, extract_robot, quat_to_mat
from safe_env.scenario import Obstacle, Scenario, load_scenario

__all__ = [
    "CONTROL_DT",
    "DIFFICULTIES",
    "FAMILIES",
    "MAX_EPISODE_STEPS",
    "MAX_OBSTACLES",
    "TIERS",
    "RobotEnvelope",
    "Tier",
    "check_scenario",
    "envelope_scenario",
    "episode_steps",
    "generate_scenario",
    "peak_speed",
    "robot_envelope",
    "static_path_exists",
]

FloatArray = NDArray[np.float64]

DIFFICULTIES: tuple[str, ...] = ("easy", "hard", "extreme")
FAMILIES: tuple[str, ...] = (
    "crossing",
    "head_on",
    "pincer",
    "overtaking",
    "oscillating_plate",
    "static_clutter",
    "mixed",
)
#: The families whose traffic ``mixed`` combines.
MOVING_FAMILIES: tuple[str, ...] = FAMILIES[:5]

# ----------------------------------------------------------------------------------- rules
#: Clearance beyond the robot's horizontal radius that every obstacle keeps from the start (m).
START_CLEARANCE = 0.3
#: A moving obstacle cannot get within ``radius + START_CLEARANCE`` of the start before (s).
START_WINDOW = 1.0
#: Clearance beyond the robot's radius that blocking static obstacles keep from each goal (m).
GOAL_CLEARANCE = 0.2
#: Margin added to the robot's radius for the reachability search and the corridor rule (m).
FOOTPRINT_MARGIN = 0.05
#: Vertical clearance above the robot's top (and below its bottom) for driving under (m).
HEIGHT_CLEARANCE = 0.1
#: Cell size of the reachability search (m).
GRID_RESOLUTION = 0.05
#: The search grid covers the start and the goals plus this margin (m).
GRID_PAD = 2.0

# ------------------------------------------------------------------------------------ task
CONTROL_DT = 0.02
#: Half width of the uniform start jitter around (0, 0) per axis (m).
START_JITTER = 0.5
#: Range of the start-goal distance (m).
GOAL_DISTANCE = (3.0, 6.0)
#: Base goal tolerance (m), as the shipped scenario A.
GOAL_TOLERANCE = 0.1
#: Episode length: the distance at this speed plus the slack (m/s, s).
EPISODE_SPEED = 0.35
EPISODE_SLACK = 10.0

# ---------------------------------------------------------------------------------- timing
#: The robot speed the obstacles are timed for: this range times GoalPlanner's speed.
ROBOT_SPEED_FRACTION = (0.5, 1.0)
#: Obstacles from behind (``overtaking``) are timed for a robot slowed down by the traffic
#: ahead: this range times GoalPlanner's speed, and at most BEHIND_SPEED_RATIO of theirs.
SLOWED_ROBOT_FRACTION = (0.3, 0.6)
BEHIND_SPEED_RATIO = 0.8
#: Meeting points lie at least this far from the start and this far before the goal (m).
MEET_FROM_START = 1.2
MEET_BEFORE_GOAL = 0.2
#: Meeting times are at least this (s).
MIN_MEET_TIME = 0.3
#: Draws per obstacle before it is left out, and per scenario before giving up.
OBSTACLE_ATTEMPTS = 40
SCENARIO_ATTEMPTS = 20
#: With a scaled ``obstacle_speed`` the start rule reaches farther: this many times the
#: attempts.
SPEED_ATTEMPTS_FACTOR = 10


@dataclass(frozen=True)
class Tier:
    """One difficulty level (see :data:`TIERS`).

    Attributes:
        moving: (min, max) number of moving obstacles (moving families).
        static: (min, max) number of static items (``static_clutter``; ``mixed`` has half):
            pillars, low beams, tables (5 primitives), gantries (3 primitives).
        speed: (min, max) peak speed of moving obstacles, as fractions of the base limit.
        timing_jitter: Half width of the uniform jitter of meeting times (s).
        lateral_jitter: Half width of the lateral offset of meeting points (m).
        corridor_clearance: Clearance beyond the robot's radius that blocking static
            obstacles keep from the straight start-goal segment (m).
        disturbance: (min, max) fraction of the paper's sine disturbance amplitude.
        disturbance_probability: Probability that the scenario has a disturbance at all.
        velocity_error: (min, max) fraction of the paper's velocity-measurement error
            (scale 0.6, so an error fraction f measures ``1 - 0.4 f`` of the velocity).
    """

    moving: tuple[int, int]
    static: tuple[int, int]
    speed: tuple[float, float]
    timing_jitter: float
    lateral_jitter: float
    corridor_clearance: float
    disturbance: tuple[float, float]
    disturbance_probability: float
    velocity_error: tuple[float, float]


#: The difficulty levels: one table, every level in one place.
TIERS: dict[str, Tier] = {
    "easy": Tier(
        moving=(2, 4),
        static=(2, 4),
        speed=(0.2, 0.5),
        timing_jitter=1.0,
        lateral_jitter=0.3,
        corridor_clearance=0.35,
        disturbance=(0.0, 0.25),
        disturbance_probability=0.5,
        velocity_error=(0.0, 0.25),
    ),
    "hard": Tier(
        moving=(4, 7),
        static=(4, 7),
        speed=(0.3, 0.8),
        timing_jitter=0.6,
        lateral_jitter=0.2,
        corridor_clearance=0.2,
        disturbance=(0.5, 1.0),
        disturbance_probability=1.0,
        velocity_error=(0.5, 1.0),
    ),
    "extreme": Tier(
        moving=(7, 12),
        static=(6, 10),
        speed=(0.4, 0.95),
        timing_jitter=0.4,
        lateral_jitter=0.15,
        corridor_clearance=0.12,
        disturbance=(1.0, 1.0),
        disturbance_probability=1.0,
        velocity_error=(1.0, 1.0),
    ),
}

#: Total obstacle primitives of a generated scenario: the environment's default max_obstacles.
MAX_OBSTACLES: int = int(
    inspect.signature(MobileManipulatorEnv.__init__).parameters["max_obstacles"].default
)


def episode_steps(distance: float) -> int:
    """``max_episode_steps`` for a start-goal distance: ``distance / EPISODE_SPEED +
    EPISODE_SLACK`` seconds in control steps of :data:`CONTROL_DT`."""
    return math.ceil((distance / EPISODE_SPEED + EPISODE_SLACK) / CONTROL_DT - 1e-9)


#: The longest episode of any generated scenario (the farthest goal).
MAX_EPISODE_STEPS: int = episode_steps(GOAL_DISTANCE[1])


# ------------------------------------------------------------------------------ robot, once


@dataclass(frozen=True)
class RobotEnvelope:
    """What the generator needs of the robot, read from the MJCF at the ``home`` posture.

    Attributes:
        radius: Horizontal radius about the base axis enclosing every collision capsule (m).
        bottom: Lowest point of the collision capsules (m).
        top: Highest point of the collision capsules (m).
        base_speed: Base velocity limit, the smallest bound of the x/y actuator ctrlrange (m/s).
        planner_speed: GoalPlanner's cruise speed: its default ``speed_fraction`` x base_speed.
    """

    radius: float
    bottom: float
    top: float
    base_speed: float
    planner_speed: float


@cache
def robot_envelope() -> RobotEnvelope:
    """The robot's envelope at the home keyframe, computed from the MJCF (cached)."""
    model = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    data.qpos[:] = model.key_qpos[key]
    mujoco.mj_forward(model, data)
    robot = extract_robot(model)
    base = data.qpos[robot.qpos_adr[:2]]
    radius, bottom, top = 0.0, math.inf, -math.inf
    for capsule in robot.capsules:
        g = capsule.geom_id
        half = model.geom_size[g, 1] * data.geom_xmat[g].reshape(3, 3)[:, 2]
        for end in (data.geom_xpos[g] - half, data.geom_xpos[g] + half):
            radius = max(radius, float(np.hypot(*(end[:2] - base))) + capsule.radius)
            bottom = min(bottom, float(end[2]) - capsule.radius)
            top = max(top, float(end[2]) + capsule.radius)
    limits = np.concatenate([-robot.velocity_lower[:2], robot.velocity_upper[:2]])
    base_speed = float(np.min(limits))
    fraction = inspect.signature(GoalPlanner.__init__).parameters["speed_fraction"].default
    return RobotEnvelope(radius, bottom, top, base_speed, float(fraction) * base_speed)


@cache
def _paper_uncertainty() -> tuple[tuple[float, ...], tuple[float, ...], float]:
    """Scenario B's sine amplitude, frequency and velocity scale (the paper's levels)."""
    b = load_scenario("scenario_b")
    return (
        tuple(float(v) for v in b.disturbance.amplitude),
        tuple(float(v) for v in b.disturbance.frequency),
        float(b.velocity_measurement.scale),
    )


# ------------------------------------------------------------------------- footprint geometry


@dataclass(frozen=True)
class _Footprint:
    """Horizontal footprint (a convex hull grown by ``rho``) and height range of a primitive."""

    hull: FloatArray  # (k, 2), k = 1 (point), 2 (segment) or >= 3 (CCW polygon)
    rho: float
    z_min: float
    z_max: float


def _convex_hull(points: FloatArray) -> FloatArray:
    pts = np.unique(np.round(points, 12), axis=0)
    if len(pts) <= 2:
        return pts
    order = sorted(map(tuple, pts))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 1e-12:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(order), half(order[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    return hull if len(hull) >= 2 else pts[:1]


def _footprint(obstacle: Obstacle, position: FloatArray) -> _Footprint:
    rot = quat_to_mat(obstacle.orientation)
    z = float(position[2])
    if obstacle.type == "sphere":
        return _Footprint(
            position[None, :2].copy(), obstacle.radius, z - obstacle.radius, z + obstacle.radius
        )
    if obstacle.type == "cylinder":
        axis = rot[:, 2] * obstacle.half_height
        hull = _convex_hull(np.array([position[:2] - axis[:2], position[:2] + axis[:2]]))
        az = min(1.0, abs(float(rot[2, 2])))
        dz = obstacle.half_height * az + obstacle.radius * math.sqrt(1.0 - az * az)
        return _Footprint(hull, obstacle.radius, z - dz, z + dz)
    h = obstacle.half_extents
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = position + (signs * h) @ rot.T
    dz = float(np.abs(rot[2]) @ h)
    return _Footprint(_convex_hull(corners[:, :2]), 0.0, z - dz, z + dz)


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(points)) if denom == 0.0 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _distance(points: FloatArray, fp: _Footprint) -> FloatArray:
    """Signed horizontal distance from points (n, 2) to the footprint (negative inside)."""
    hull = fp.hull
    if len(hull) == 1:
        d = np.linalg.norm(points - hull[0], axis=1)
    elif len(hull) == 2:
        d = _segment_distance(points, hull[0], hull[1])
    else:
        nxt = np.roll(hull, -1, axis=0)
        edges = np.stack([_segment_distance(points, a, b) for a, b in zip(hull, nxt, strict=True)])
        d = edges.min(axis=0)
        cross = (nxt[:, 0] - hull[:, 0])[:, None] * (points[:, 1] - hull[:, 1][:, None]) - (
            nxt[:, 1] - hull[:, 1]
        )[:, None] * (points[:, 0] - hull[:, 0][:, None])
        d = np.where(np.all(cross >= 0.0, axis=0), -d, d)
    return d - fp.rho


def _segment_clearance(fp: _Footprint, a: FloatArray, b: FloatArray) -> float:
    """A lower bound of the horizontal distance from the segment a-b to the footprint."""
    step = 0.02
    n = max(2, math.ceil(float(np.linalg.norm(b - a)) / step) + 1)
    samples = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    spacing = float(np.linalg.norm(b - a)) / (n - 1)
    return float(np.min(_distance(samples, fp))) - 0.5 * spacing


def _blocks(fp: _Footprint) -> bool:
    """Whether the primitive overlaps the robot's height band (plus clearance both sides)."""
    robot = robot_envelope()
    return fp.z_max > robot.bottom - HEIGHT_CLEARANCE and fp.z_min < robot.top + HEIGHT_CLEARANCE


# ----------------------------------------------------------------------------------- motion


def peak_speed(obstacle: Obstacle, obstacle_speed: float = 1.0) -> float:
    """Largest speed of an obstacle's motion (m/s): constant velocity norm, waypoint speed or
    oscillation peak ``|A| omega`` (``Motion.angular_frequency``), times the scenario's
    ``obstacle_speed``; 0 if static."""
    m = obstacle.motion
    if m.kind == "velocity":
        value = float(np.linalg.norm(m.velocity))
    elif m.kind == "waypoints":
        value = float(m.speed)
    elif m.kind == "oscillate":
        value = float(np.linalg.norm(m.amplitude)) * m.angular_frequency()
    else:
        value = 0.0
    return value * float(obstacle_speed)


def _positions_at_start(scenario: Scenario) -> FloatArray:
    n = len(scenario.obstacles)
    traj = ObstacleTrajectories(scenario.obstacles, scenario.obstacle_speed, np.zeros((n, 3)))
    return traj.evaluate(0.0)[0] if n else np.zeros((0, 3))


# ----------------------------------------------------------------------------- reachability


def _astar(free: NDArray[np.bool_], start: tuple[int, int], goal: tuple[int, int]) -> bool:
    """8-connected A* on a boolean grid (row, column); True when goal is reachable."""
    if not (free[start] and free[goal]):
        return False
    rows, cols = free.shape
    diag = math.sqrt(2.0)

    def h(cell: tuple[int, int]) -> float:
        dr, dc = abs(cell[0] - goal[0]), abs(cell[1] - goal[1])
        return max(dr, dc) + (diag - 1.0) * min(dr, dc)

    best = {start: 0.0}
    heap = [(h(start), 0.0, start)]
    moves = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    while heap:
        _, g, cell = heapq.heappop(heap)
        if cell == goal:
            return True
        if g > best.get(cell, math.inf):
            continue
        for dr, dc in moves:
            r, c = cell[0] + dr, cell[1] + dc
            if not (0 <= r < rows and 0 <= c < cols) or not free[r, c]:
                continue
            ng = g + (diag if dr and dc else 1.0)
            if ng < best.get((r, c), math.inf):
                best[(r, c)] = ng
                heapq.heappush(heap, (ng + h((r, c)), ng, (r, c)))
    return False


def static_path_exists(scenario: Scenario | Mapping[str, Any]) -> bool:
    """Whether the robot at its home posture can drive from the start through every goal in
    the static map (rule 3 of the module docstring): A* on a grid of the base plane, the robot a
    disc of ``radius + FOOTPRINT_MARGIN``, static obstacles blocking when they overlap its
    height band; moving obstacles are ignored."""
    sc = load_scenario(scenario)
    robot = robot_envelope()
    res = GRID_RESOLUTION
    inflation = robot.radius + FOOTPRINT_MARGIN + 0.5 * math.sqrt(2.0) * res
    waypoints = [sc.start, *(g.base for g in sc.goals)]
    origin = np.min(waypoints, axis=0) - GRID_PAD
    # the start lies on a cell centre
    origin = sc.start - np.ceil((sc.start - origin) / res) * res
    size = np.max(waypoints, axis=0) + GRID_PAD - origin
    cols, rows = (int(v) for v in np.ceil(size / res) + 1)
    xs = origin[0] + res * np.arange(cols)
    ys = origin[1] + res * np.arange(rows)
    free = np.ones((rows, cols), dtype=bool)
    for o in sc.obstacles:
        if o.motion.kind != "static":
            continue
        fp = _footprint(o, o.position)
        if not _blocks(fp):
            continue
        lo = fp.hull.min(axis=0) - fp.rho - inflation
        hi = fp.hull.max(axis=0) + fp.rho + inflation
        c0, c1 = np.searchsorted(xs, lo[0]), np.searchsorted(xs, hi[0], side="right")
        r0, r1 = np.searchsorted(ys, lo[1]), np.searchsorted(ys, hi[1], side="right")
        if c0 >= c1 or r0 >= r1:
            continue
        gx, gy = np.meshgrid(xs[c0:c1], ys[r0:r1])
        d = _distance(np.column_stack([gx.ravel(), gy.ravel()]), fp).reshape(gx.shape)
        free[r0:r1, c0:c1] &= d > inflation

    def cell(p: FloatArray) -> tuple[int, int]:
        c, r = np.round((p - origin) / res).astype(int)
        return int(r), int(c)

    return all(_astar(free, cell(a), cell(b)) for a, b in itertools.pairwise(waypoints))


# ------------------------------------------------------------------------------------ rules


def _obstacle_violation(
    o: Obstacle, p0: FloatArray, sc: Scenario, speed_limit: float = 1.0
) -> str | None:
    robot = robot_envelope()
    speed = peak_speed(o, sc.obstacle_speed)
    limit = robot.base_speed * speed_limit
    if speed >= limit:
        return f"{o.name}: peak speed {speed:.3f} m/s is not below {limit:g} m/s"
    fp = _footprint(o, p0)
    need = robot.radius + START_CLEARANCE + speed * START_WINDOW
    gap = float(_distance(sc.start[None, :], fp)[0])
    if gap <= need:
        return f"{o.name}: {gap:.3f} m from the start at t = 0, needs more than {need:.3f} m"
    if o.motion.kind != "static" or not _blocks(fp):
        return None
    for k, goal in enumerate(sc.goals):
        gap = float(_distance(goal.base[None, :], fp)[0])
        if gap <= robot.radius + GOAL_CLEARANCE:
            return f"{o.name}: blocks goal {k} ({gap:.3f} m from it)"
    corridor = robot.radius + FOOTPRINT_MARGIN
    for a, b in itertools.pairwise([sc.start, *(g.base for g in sc.goals)]):
        if _segment_clearance(fp, a, b) <= corridor:
            return f"{o.name}: blocks the straight path without room under it"
    return None


def check_scenario(scenario: Scenario | Mapping[str, Any], speed_limit: float = 1.0) -> list[str]:
    """The generator's rules (module docstring) a scenario violates; empty when it meets them.

    ``speed_limit`` scales rule 1's limit (the base's speed): the stress scenarios of
    ``generate_scenario(..., obstacle_speed=k)`` are checked with ``k``.
    """
    sc = load_scenario(scenario)
    out = []
    if len(sc.obstacles) > MAX_OBSTACLES:
        out.append(f"{len(sc.obstacles)} obstacles, more than {MAX_OBSTACLES}")
    for o, p0 in zip(sc.obstacles, _positions_at_start(sc), strict=True):
        problem = _obstacle_violation(o, p0, sc, speed_limit)
        if problem is not None:
            out.append(problem)
    if not static_path_exists(sc):
        out.append("no path from the start through every goal in the static map")
    return out


# ------------------------------------------------------------------------------- generation


def _r(value: float) -> float:
    return round(float(value), 4)


def _vec(values: Sequence[float] | FloatArray) -> list[float]:
    return [_r(v) for v in values]


def _yaw_quat(yaw: float) -> list[float]:
    return [_r(math.cos(0.5 * yaw)), 0.0, 0.0, _r(math.sin(0.5 * yaw))]


def _rotate(v: FloatArray, angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class _Builder:
    """The random stream and geometry of one scenario under construction."""

    def __init__(self, rng: np.random.Generator, difficulty: str) -> None:
        self.rng = rng
        self.tier = TIERS[difficulty]
        self.robot = robot_envelope()
        self.start = rng.uniform(-START_JITTER, START_JITTER, 2).round(4)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        length = rng.uniform(*GOAL_DISTANCE)
        self.goal = (self.start + length * np.array([math.cos(heading), math.sin(heading)])).round(
            4
        )
        self.length = float(np.linalg.norm(self.goal - self.start))
        self.e = (self.goal - self.start) / self.length
        self.n = np.array([-self.e[1], self.e[0]])
        self.yaw = math.atan2(self.e[1], self.e[0])
        self.robot_speed = rng.uniform(*ROBOT_SPEED_FRACTION) * self.robot.planner_speed
        self.obstacles: list[dict[str, Any]] = []
        self.base_scenario: dict[str, Any] = {
            "control_dt": CONTROL_DT,
            "max_episode_steps": episode_steps(self.length),
            "start": _vec(self.start),
            "goals": [{"base": _vec(self.goal), "tolerance": GOAL_TOLERANCE}],
            "obstacle_speed": 1.0,
        }
        self.counter: dict[str, int] = {}

    # -- helpers
    def point(self, s: float, w: float = 0.0) -> FloatArray:
        return self.start + s * self.e + w * self.n

    def meet_s(self) -> float:
        return self.rng.uniform(MEET_FROM_START, self.length - MEET_BEFORE_GOAL)

    def meet_time(self, s: float, robot_speed: float | None = None) -> float:
        v = self.robot_speed if robot_speed is None else robot_speed
        jitter = self.rng.uniform(-self.tier.timing_jitter, self.tier.timing_jitter)
        return max(MIN_MEET_TIME, s / v + jitter)

    def lateral(self) -> float:
        return self.rng.uniform(-self.tier.lateral_jitter, self.tier.lateral_jitter)

    def speed(self) -> float:
        return self.rng.uniform(*self.tier.speed) * self.robot.base_speed

    def name(self, kind: str) -> str:
        k = self.counter.get(kind, 0)
        self.counter[kind] = k + 1
        return f"{kind}_{k}"

    def moving_shape(self) -> dict[str, Any]:
        rng = self.rng
        kind = rng.choice(["sphere", "cylinder", "box"], p=[0.35, 0.45, 0.2])
        if kind == "sphere":
            r = rng.uniform(0.12, 0.25)
            return {"type": "sphere", "radius": _r(r), "z": rng.uniform(0.3, 1.1)}
        if kind == "cylinder":
            hh = rng.uniform(0.45, 0.8)
            return {
                "type": "cylinder",
                "radius": _r(rng.uniform(0.08, 0.18)),
                "half_height": _r(hh),
                "z": hh,
            }
        h = [rng.uniform(0.1, 0.25), rng.uniform(0.1, 0.25), rng.uniform(0.2, 0.5)]
        return {
            "type": "box",
            "half_extents": _vec(h),
            "z": h[2],
            "orientation": _yaw_quat(rng.uniform(-math.pi, math.pi)),
        }

    def obstacle(
        self, name: str, shape: Mapping[str, Any], xy: FloatArray, **extra: Any
    ) -> dict[str, Any]:
        """An obstacle dict: ``shape`` (type, sizes, orientation, centre height ``z``) at
        ``xy``; ``name`` is a kind numbered by the builder, or a full name in a group."""
        if "group" not in extra:
            name = self.name(name)
        data = {k: v for k, v in shape.items() if k != "z"}
        data = {"name": name, **data, "position": [*_vec(xy), _r(shape["z"])]}
        data.update(extra)
        return data

    def accepts(self, candidate: Sequence[dict[str, Any]]) -> bool:
        """Whether every primitive of a candidate item meets the per-obstacle rules, and the
        blocking static ones keep the tier's corridor clear."""
        if len(self.obstacles) + len(candidate) > MAX_OBSTACLES:
            return False
        sc = load_scenario({**self.base_scenario, "obstacles": list(candidate)})
        corridor = self.robot.radius + self.tier.corridor_clearance
        for o, p0 in zip(sc.obstacles, _positions_at_start(sc), strict=True):
            if _obstacle_violation(o, p0, sc) is not None:
                return False
            fp = _footprint(o, p0)
            if (
                o.motion.kind == "static"
                and _blocks(fp)
                and _segment_clearance(fp, self.start, self.goal) <= corridor
            ):
                return False
        return True

    def add(self, draw: Any) -> bool:
        """Draws a candidate item (a list of obstacle dicts) until it is accepted."""
        for _ in range(OBSTACLE_ATTEMPTS):
            counter = dict(self.counter)
            candidate = draw()
            if candidate and self.accepts(candidate):
                self.obstacles.extend(candidate)
                return True
            self.counter = counter
        return False

    # -- moving families
    def crossing(self) -> list[dict[str, Any]]:
        s, w, v = self.meet_s(), self.lateral(), self.speed()
        t = self.meet_time(s)
        side = self.rng.choice([-1.0, 1.0])
        d = _rotate(-side * self.n, self.rng.uniform(-math.pi / 6, math.pi / 6))
        meet = self.point(s, w)
        shape = self.moving_shape()
        if self.rng.random() < 0.3:  # a shuttle: ping-pong across the line, first crossing at t
            far = meet + d * max(v * t, 1.0)
            motion = {
                "waypoints": [[*_vec(far), _r(shape["z"])]],
                "speed": _r(v),
                "mode": "pingpong",
            }
            return [self.obstacle("cross", shape, meet - d * v * t, motion=motion)]
        motion = {"velocity": [*_vec(v * d), 0.0], "anchor_time": _r(t)}
        return [self.obstacle("cross", shape, meet, motion=motion)]

    def head_on(self) -> list[dict[str, Any]]:
        s, w, v = self.meet_s(), self.lateral(), self.speed()
        d = _rotate(-self.e, self.rng.uniform(-math.pi / 12, math.pi / 12))
        motion = {"velocity": [*_vec(v * d), 0.0], "anchor_time": _r(self.meet_time(s))}
        return [self.obstacle("head_on", self.moving_shape(), self.point(s, w), motion=motion)]

    def pincer(self) -> list[dict[str, Any]]:
        s = self.meet_s()
        t = self.meet_time(s)
        out = []
        for side in (1.0, -1.0):
            beta = self.rng.uniform(math.radians(20), math.radians(60))
            d = -side * self.n * math.cos(beta) - self.e * math.sin(beta)
            ds = self.rng.uniform(-0.15, 0.15)
            w = side * self.rng.uniform(0.0, 0.15)
            ti = max(MIN_MEET_TIME, t + self.rng.uniform(-0.2, 0.2))
            motion = {"velocity": [*_vec(self.speed() * d), 0.0], "anchor_time": _r(ti)}
            shape = self.moving_shape()
            out.append(self.obstacle("pincer", shape, self.point(s + ds, w), motion=motion))
        return out

    def overtaking(self, behind: bool) -> list[dict[str, Any]]:
        s, w = self.meet_s(), self.lateral()
        d = _rotate(self.e, self.rng.uniform(-math.pi / 18, math.pi / 18))
        if behind:  # faster than a robot slowed down by the traffic ahead
            v = self.speed()
            lo = SLOWED_ROBOT_FRACTION[0] * self.robot.planner_speed
            hi = min(SLOWED_ROBOT_FRACTION[1] * self.robot.planner_speed, BEHIND_SPEED_RATIO * v)
            if hi <= lo:
                return []  # too slow to catch up with a plausible robot: draw again
            t = self.meet_time(s, self.rng.uniform(lo, hi))
        else:  # ahead and slower: the robot catches up
            v = min(self.rng.uniform(0.25, 0.6) * self.robot_speed, self.speed())
            t = self.meet_time(s)
        motion = {"velocity": [*_vec(v * d), 0.0], "anchor_time": _r(t)}
        return [self.obstacle("overtake", self.moving_shape(), self.point(s, w), motion=motion)]

    def plate(self) -> list[dict[str, Any]]:
        rng = self.rng
        s = self.meet_s()
        t = self.meet_time(s)
        if rng.random() < 0.7:
            h = [rng.uniform(0.15, 0.35), rng.uniform(0.15, 0.4), rng.uniform(0.02, 0.04)]
        else:
            h = [rng.uniform(0.1, 0.2)] * 2 + [rng.uniform(0.1, 0.2)]
        shape = {
            "type": "box",
            "half_extents": _vec(h),
            "z": rng.uniform(0.6, 1.1),
            "orientation": _yaw_quat(self.yaw),
        }
        amplitude = rng.uniform(0.5, 1.2)
        period = 2.0 * math.pi * amplitude / self.speed()
        wc = self.lateral()
        # centre + A sin(2 pi t / T + phase) crosses the line (lateral 0) at the meeting time
        cross = math.asin(max(-1.0, min(1.0, -wc / amplitude)))
        if rng.random() < 0.5:
            cross = math.pi - cross
        phase = (cross - 2.0 * math.pi * t / period) % (2.0 * math.pi)
        motion = {
            "oscillate": {
                "amplitude": [*_vec(amplitude * self.n), 0.0],
                "period": _r(period),
                "phase": _r(phase),
            }
        }
        return [self.obstacle("plate", shape, self.point(s, wc), motion=motion)]

    def traffic(self, family: str, count: int) -> None:
        """Adds ``count`` moving obstacles of a moving family (pincer: pairs, plus one head-on
        obstacle for an odd count; overtaking: 35 % from behind where the start rule allows)."""
        if family == "pincer":
            for _ in range(count // 2):
                self.add(self.pincer)
            if count % 2:
                self.add(self.head_on)
            return
        single = {
            "crossing": self.crossing,
            "head_on": self.head_on,
            "oscillating_plate": self.plate,
        }
        for _ in range(count):
            if family != "overtaking":
                self.add(single[family])
            elif not (self.rng.random() < 0.35 and self.add(lambda: self.overtaking(True))):
                self.add(lambda: self.overtaking(False))

    # -- static clutter
    def beside(self, half_width: float) -> float:
        """A lateral offset that keeps an item of this half width off the corridor."""
        corridor = self.robot.radius + self.tier.corridor_clearance
        side = self.rng.choice([-1.0, 1.0])
        return side * (corridor + half_width + self.rng.uniform(0.0, 1.2))

    def along(self) -> float:
        return self.rng.uniform(-0.5, self.length + 0.5)

    def pillar(self) -> list[dict[str, Any]]:
        rng = self.rng
        hz = rng.uniform(0.6, 1.0)
        if rng.random() < 0.5:
            r = rng.uniform(0.06, 0.15)
            shape = {"type": "cylinder", "radius": _r(r), "half_height": _r(hz), "z": hz}
        else:
            r = rng.uniform(0.05, 0.15)
            shape = {
                "type": "box",
                "half_extents": _vec([r, r, hz]),
                "z": hz,
                "orientation": _yaw_quat(rng.uniform(-math.pi, math.pi)),
            }
            r *= math.sqrt(2.0)
        return [self.obstacle("pillar", shape, self.point(self.along(), self.beside(r)))]

    def low_beam(self) -> list[dict[str, Any]]:
        rng = self.rng
        h = [rng.uniform(0.3, 0.8), rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.08)]
        rel = rng.uniform(-0.5, 0.5)
        half_width = abs(h[0] * math.sin(rel)) + abs(h[1] * math.cos(rel))
        shape = {
            "type": "box",
            "half_extents": _vec(h),
            "z": rng.uniform(0.4, 1.0),
            "orientation": _yaw_quat(self.yaw + rel),
        }
        xy = self.point(self.along(), self.beside(half_width))
        return [self.obstacle("beam", shape, xy)]

    def _span(self, foot: float) -> tuple[float, float]:
        """Lateral centre and half width of a structure on feet of half size ``foot``: over
        the path (60 %, the feet off the corridor) or beside it (entirely off the corridor)."""
        corridor = self.robot.radius + self.tier.corridor_clearance
        if self.rng.random() < 0.6:
            wc = self.rng.uniform(-0.2, 0.2)
            return wc, corridor + abs(wc) + 2.0 * foot + self.rng.uniform(0.05, 0.3)
        half_w = self.rng.uniform(0.3, 0.6)
        return self.beside(half_w), half_w

    def table(self) -> list[dict[str, Any]]:
        rng = self.rng
        leg, thick = 0.04, 0.03
        wc, half_w = self._span(leg)
        half_l = rng.uniform(0.3, 0.5)
        bottom = self.robot.top + HEIGHT_CLEARANCE + rng.uniform(0.02, 0.2)
        orient = _yaw_quat(self.yaw)
        s = self.along()
        group = self.name("table")
        top = {
            "type": "box",
            "half_extents": _vec([half_l, half_w, thick]),
            "z": bottom + thick,
            "orientation": orient,
        }
        out = [self.obstacle(f"{group}_top", top, self.point(s, wc), group=group)]
        leg_shape = {
            "type": "box",
            "half_extents": _vec([leg, leg, 0.5 * bottom]),
            "z": 0.5 * bottom,
            "orientation": orient,
        }
        for k, (ds, dw) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
            xy = self.point(s + ds * (half_l - leg), wc + dw * (half_w - leg))
            out.append(self.obstacle(f"{group}_leg{k}", leg_shape, xy, group=group))
        return out

    def gantry(self) -> list[dict[str, Any]]:
        rng = self.rng
        post = rng.uniform(0.04, 0.08)
        wc, half_w = self._span(post)
        beam_h = rng.uniform(0.04, 0.08)
        bottom = self.robot.top + HEIGHT_CLEARANCE + rng.uniform(0.02, 0.3)
        orient = _yaw_quat(self.yaw)
        s = self.along()
        group = self.name("gantry")
        beam = {
            "type": "box",
            "half_extents": _vec([rng.uniform(0.04, 0.1), half_w, beam_h]),
            "z": bottom + beam_h,
            "orientation": orient,
        }
        out = [self.obstacle(f"{group}_beam", beam, self.point(s, wc), group=group)]
        post_hz = 0.5 * bottom
        post_shape = {
            "type": "box",
            "half_extents": _vec([post, post, post_hz]),
            "z": post_hz,
            "orientation": orient,
        }
        for k, dw in enumerate((-1.0, 1.0)):
            xy = self.point(s, wc + dw * (half_w - post))
            out.append(self.obstacle(f"{group}_post{k}", post_shape, xy, group=group))
        return out

    def clutter(self, items: int, budget: int) -> None:
        draws = {
            "pillar": self.pillar,
            "beam": self.low_beam,
            "table": self.table,
            "gantry": self.gantry,
        }
        kinds = list(draws)
        for _ in range(items):
            kind = kinds[int(self.rng.choice(len(kinds), p=[0.4, 0.25, 0.2, 0.15]))]
            cost = {"table": 5, "gantry": 3}.get(kind, 1)
            if len(self.obstacles) + cost > budget:
                kind = "pillar"
                if len(self.obstacles) + 1 > budget:
                    return
            self.add(draws[kind])

    # -- uncertainty
    def uncertainty(self) -> dict[str, Any]:
        amplitude, frequency, scale = _paper_uncertainty()
        tier, rng = self.tier, self.rng
        level = rng.uniform(*tier.disturbance)
        phases = rng.uniform(0.0, 2.0 * math.pi, len(amplitude))
        if rng.random() < tier.disturbance_probability and level > 0.0:
            disturbance: dict[str, Any] = {
                "type": "sine",
                "amplitude": _vec(level * np.asarray(amplitude)),
                "frequency": _vec(frequency),
                "phase": _vec(phases),
            }
        else:
            disturbance = {"type": "none"}
        error = rng.uniform(*tier.velocity_error)
        return {
            "disturbance": disturbance,
            "velocity_measurement": {"scale": _r(1.0 - error * (1.0 - scale))},
        }


def _check_arguments(seed: Any, difficulty: Any, family: Any) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(difficulty, str) or difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty must be one of {DIFFICULTIES}, got {difficulty!r}")
    if family is not None and (not isinstance(family, str) or family not in FAMILIES):
        raise ValueError(f"family must be one of {FAMILIES} or None, got {family!r}")


def _check_obstacle_speed(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"obstacle_speed must be a positive number, got {value!r}")
    speed = float(value)
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"obstacle_speed must be a positive number, got {value!r}")
    return speed


def _stream(seed: int, *names: str) -> np.random.Generator:
    codes = [zlib.crc32(n.encode("utf-8")) for n in ("safe_env.generator", *names)]
    return np.random.default_rng(np.random.SeedSequence([int(seed), *codes]))


def generate_scenario(
    seed: int,
    difficulty: str = "easy",
    family: str | None = None,
    *,
    obstacle_speed: float = 1.0,
) -> dict:
    """A seeded scenario dict (see the module docstring for the families, tiers and rules).

    Args:
        seed: Non-negative integer; with ``difficulty`` and ``family`` it fixes the result.
        difficulty: One of :data:`DIFFICULTIES`.
        family: One of :data:`FAMILIES`, or None to draw it from the seed.
        obstacle_speed: The scenario's ``obstacle_speed``, a stress test of the shield beyond
            the tiers (1: the generator's scenarios). Constant-velocity obstacles keep where and
            when they meet the robot. Above 1 the tier's speeds are scaled past rule 1 on
            purpose (peak speeds up to ``obstacle_speed`` times the base limit); the other
            rules hold at the scaled speeds (layouts that break them are drawn again).

    Returns:
        A scenario mapping for ``gymnasium.make(id, scenario=...)`` or :func:`load_scenario`,
        named ``gen-<difficulty>-<family>-<seed>`` (followed by ``-x<obstacle_speed>`` when it
        is not 1).

    Raises:
        ValueError: naming the bad argument and its value.
        RuntimeError: when no draw meets the rules. At ``obstacle_speed`` 1 this has not been
            seen (every obstacle is drawn to meet them); well above 1 the start rule rejects
            more layouts (at 3, 19 of the 200 seeds 6000-6099 of the hard and extreme tiers,
            all ``overtaking`` or ``oscillating_plate``). The message names the rules the
            last draw broke.
    """
    _check_arguments(seed, difficulty, family)
    speed = _check_obstacle_speed(obstacle_speed)
    if family is None:
        family = FAMILIES[int(_stream(seed, difficulty, "family").integers(len(FAMILIES)))]
    rng = _stream(seed, difficulty, family)
    tier = TIERS[difficulty]
    suffix = "" if speed == 1.0 else f"-x{speed:g}"
    # Scaled speeds widen the start rule's reach, so more layouts are drawn again.
    attempts = SCENARIO_ATTEMPTS if speed == 1.0 else SCENARIO_ATTEMPTS * SPEED_ATTEMPTS_FACTOR
    for _ in range(attempts):
        b = _Builder(rng, difficulty)
        n_moving = int(rng.integers(tier.moving[0], tier.moving[1] + 1))
        n_static = int(rng.integers(tier.static[0], tier.static[1] + 1))
        if family == "static_clutter":
            b.clutter(n_static, MAX_OBSTACLES)
        elif family == "mixed":
            b.clutter(math.ceil(n_static / 2), MAX_OBSTACLES - n_moving)
            picks = rng.choice(len(MOVING_FAMILIES), size=n_moving)
            for k in range(len(MOVING_FAMILIES)):
                b.traffic(MOVING_FAMILIES[k], int(np.sum(picks == k)))
        else:
            b.traffic(family, n_moving)
        moving = sum(1 for o in b.obstacles if "motion" in o)
        data = {
            "name": f"gen-{difficulty}-{family}-{int(seed)}{suffix}",
            "description": (
                f"Generated: {family}, {difficulty}, seed {int(seed)}; {moving} moving and "
                f"{len(b.obstacles) - moving} static obstacles between start and goal "
                f"{b.length:.2f} m apart."
            ),
            **b.base_scenario,
            "obstacles": b.obstacles,
            **b.uncertainty(),
        }
        if speed != 1.0:
            data["obstacle_speed"] = speed
        broken = check_scenario(data, speed_limit=max(1.0, speed))
        if not broken:
            return data
    raise RuntimeError(
        f"no scenario meeting the rules for seed {seed}, {difficulty}, {family}, "
        f"obstacle_speed {speed:g} in {attempts} draws; the last one broke: {'; '.join(broken)}"
    )


def envelope_scenario(difficulty: str = "hard", family: str | None = None) -> dict:
    """The scenario a ``MobileManipulatorRandom-v0`` env holds before its first reset.

    Seed 0's layout with the tier's *largest* disturbance and velocity error and
    :data:`MAX_EPISODE_STEPS`, so that what is read from the env before any episode bounds
    every scenario it will draw (a shield built from it is told the tier's worst case, and the
    id's ``spec.max_episode_steps`` equals the scenario's).
    """
    _check_arguments(0, difficulty, family)
    data = generate_scenario(0, difficulty, family)
    amplitude, frequency, scale = _paper_uncertainty()
    tier = TIERS[difficulty]
    if tier.disturbance[1] > 0.0:
        data["disturbance"] = {
            "type": "sine",
            "amplitude": _vec(tier.disturbance[1] * np.asarray(amplitude)),
            "frequency": _vec(frequency),
            "phase": [0.0] * len(amplitude),
        }
    else:
        data["disturbance"] = {"type": "none"}
    data["velocity_measurement"] = {"scale": _r(1.0 - tier.velocity_error[1] * (1.0 - scale))}
    data["max_episode_steps"] = MAX_EPISODE_STEPS
    data["name"] = f"gen-{difficulty}-{family or 'any'}-envelope"
    data["description"] = "Before the first reset: seed 0's layout with the tier's worst case."
    return data
