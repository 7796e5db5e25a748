"""Scenarios are data: goals, obstacles, disturbance and measurement errors, read from YAML.

A scenario is a YAML file (or the same structure as a dict). The two scenarios of the paper ship
with the package (``safe_env/scenarios/scenario_a.yaml``, ``scenario_b.yaml``); pass your own file
path or dict as ``gymnasium.make(id, scenario=...)``. Schema (every unknown key is an error, and
every error is a ``ValueError`` naming the field path, e.g. ``scenario.obstacles[2].radius``)::

    name: str                                 # optional
    description: str                          # optional
    control_dt: 0.02                          # s, control period; a multiple of physics_dt
    physics_dt: 0.002                         # s, optional (default: the MJCF timestep)
    max_episode_steps: 500                    # control steps (registration / TimeLimit)
    start: [x, y]                             # base start position (m)
    goals:                                    # visited in order
      - base: [x, y]                          # base goal (m)
        ee: [x, y, z] | null                  # end-effector goal (m), optional
        grasp: false                          # close the gripper on an object at `ee`
        tolerance: 0.1                        # base goal radius (m), optional
        ee_tolerance: 0.04                    # end-effector goal radius (m), optional
    obstacle_speed: 1.0                       # scale on every moving obstacle's speed, optional
    obstacles:
      - name: str                             # unique
        type: sphere | cylinder | box
        radius: r                             # sphere, cylinder
        half_height: h                        # cylinder (along its local z)
        half_extents: [hx, hy, hz]            # box
        position: [x, y, z]                   # at t = 0 (m)
        orientation: [w, x, y, z]             # optional, normalised on load
        group: str                            # optional: composite obstacles share a group
        rgba: [r, g, b, a]                    # optional colour
        motion:                               # optional: no motion = static
          velocity: [vx, vy, vz]              #   constant velocity (m/s),
          anchor_time: t_a                    #   optional: `position` is where it is at t_a (s,
                                              #   default 0), so an obstacle_speed sweep keeps
                                              #   the place and time it crosses the path; or
          waypoints: [[x, y, z], ...]         #   piecewise-linear path from `position` through
          speed: s                            #   the waypoints at speed s (m/s);
          mode: loop | pingpong               #   loop: back to `position` and again (default);
                                              #   pingpong: back along the same path, or
          oscillate:                          #   p(t) = position + amplitude sin(2 pi t / period
            amplitude: [ax, ay, az]           #          + phase)
            period: T
            phase: 0.0                        #   optional (rad)
    disturbance:                              # optional (default none), added to the command
      type: sine | step | noise | none        #   (ctrl = u + d)
      amplitude: [8 values]                   # m/s (base x, y), rad/s (joints)
      frequency: f | [8 values]               # sine: Hz
      phase: p | [8 values]                   # sine: rad; drawn from the reset seed if omitted
      start_time: t0                          # step: d = amplitude for t >= t0 (default 0)
                                              # noise: d ~ N(0, amplitude^2) per control step
    velocity_measurement:                     # what the shield and the observation are told
      scale: 1.0                              #   v_measured = scale v + bias + N(0, noise^2)
      bias: [bx, by, bz]                      #   optional
      noise: std                              #   optional
    randomize:                                # optional, drawn from the reset seed
      start: [dx, dy]                         #   uniform jitter of the start (m)
      obstacle_position: [dx, dy, dz]         #   uniform jitter of every obstacle's position;
                                              #   the members of a group move together
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

__all__ = [
    "SCENARIO_DIR",
    "Disturbance",
    "Goal",
    "Motion",
    "Obstacle",
    "Randomize",
    "Scenario",
    "VelocityMeasurement",
    "load_scenario",
]

FloatArray = NDArray[np.float64]

#: Folder of the scenario files shipped with the package.
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

#: Number of controlled DoF (length of disturbance vectors).
N_DOF = 8

OBSTACLE_TYPES = ("sphere", "cylinder", "box")
MOTION_TYPES = ("velocity", "waypoints", "oscillate")
WAYPOINT_MODES = ("loop", "pingpong")
DISTURBANCE_TYPES = ("none", "sine", "step", "noise")
#: Quaternions shorter than this are rejected (cannot be normalised).
QUAT_NORM_EPS = 1e-9
#: Consecutive waypoints closer than this are rejected (zero-length path segment).
WAYPOINT_EPS = 1e-9


@dataclass(frozen=True)
class Goal:
    """One goal: a base position, optionally an end-effector target and a grasp."""

    base: FloatArray
    ee: FloatArray | None
    grasp: bool
    tolerance: float
    ee_tolerance: float


@dataclass(frozen=True)
class Motion:
    """Kinematic motion of an obstacle (``kind == "static"`` for none).

    Attributes:
        kind: ``static``, ``velocity``, ``waypoints`` or ``oscillate``.
        velocity: Constant velocity (``velocity``), shape (3,).
        anchor_time: Time (s) at which a constant-velocity obstacle is at its ``position``:
            ``p(t) = position + (t - anchor_time) * obstacle_speed * velocity``. With 0 (the
            default) ``position`` is the start; with the time the obstacle crosses the robot's
            path, changing ``obstacle_speed`` changes how fast it comes, not where or when it
            meets the robot.
        waypoints: Path points after the start position (``waypoints``), shape (n, 3).
        speed: Path speed (``waypoints``).
        mode: ``loop`` or ``pingpong`` (``waypoints``).
        amplitude: Oscillation amplitude (``oscillate``), shape (3,).
        period: Oscillation period (``oscillate``).
        phase: Oscillation phase (``oscillate``).
    """

    kind: str
    velocity: FloatArray
    anchor_time: float
    waypoints: FloatArray
    speed: float
    mode: str
    amplitude: FloatArray
    period: float
    phase: float

    def angular_frequency(self, obstacle_speed: float = 1.0) -> float:
        """The angular frequency (rad/s) of an oscillation at the speed scale
        ``obstacle_speed``, ``2 pi s / T`` (the scale shortens the period); 0 for every other
        motion. The env's trajectories, the generator's peak speeds and the shield's
        acceleration bounds all take it from here."""
        if self.kind != "oscillate":
            return 0.0
        return 2.0 * math.pi * float(obstacle_speed) / float(self.period)

    def turn_share(self) -> float:
        """How much of its speed this motion may turn with at any time, as the shield is told
        it: 1 for a waypoint path (it turns at a corner, or reverses at a ping-pong end,
        instantly, which no acceleration bound describes: only the share 1, every direction at
        the path's speed, contains such a turn), 0 for the others (a constant velocity keeps
        it; an oscillation is described by its acceleration bound). The backup check uses the
        larger of this and ``backup_turn`` (docs/architecture.md §6)."""
        return 1.0 if self.kind == "waypoints" else 0.0

    def acceleration_bound(self, obstacle_speed: float = 1.0) -> float:
        """The largest acceleration (m/s²) of this motion at the speed scale
        ``obstacle_speed``: ``|A| (2 pi s / T)²`` for an oscillation, 0 for standing still and
        for a constant velocity. A waypoint path turns at its corners instantly, which no finite
        bound describes: 0 here, and its :meth:`turn_share` of 1 describes it instead. What the
        shield is told of each obstacle (docs/architecture.md §6)."""
        omega = self.angular_frequency(obstacle_speed)
        return float(np.linalg.norm(self.amplitude)) * omega * omega


@dataclass(frozen=True)
class Obstacle:
    """One obstacle primitive (several with one ``group`` form a composite)."""

    name: str
    type: str
    radius: float
    half_height: float
    half_extents: FloatArray
    position: FloatArray
    orientation: FloatArray
    motion: Motion
    group: str | None
    rgba: FloatArray | None


@dataclass(frozen=True)
class Disturbance:
    """Disturbance added to the velocity command.

    Attributes:
        type: ``none``, ``sine``, ``step`` or ``noise``.
        amplitude: Per-DoF amplitude, shape (8,).
        frequency: Per-DoF frequency in Hz (sine), shape (8,).
        phase: Per-DoF phase in rad (sine), shape (8,), or None to draw it at reset.
        start_time: Onset of a step disturbance (s).
    """

    type: str
    amplitude: FloatArray
    frequency: FloatArray
    phase: FloatArray | None
    start_time: float


@dataclass(frozen=True)
class VelocityMeasurement:
    """Measured obstacle velocity: ``scale * v + bias + N(0, noise^2)``."""

    scale: float
    bias: FloatArray
    noise: float


@dataclass(frozen=True)
class Randomize:
    """Uniform jitter (half-widths) drawn from the reset seed."""

    start: FloatArray
    obstacle_position: FloatArray


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the schema)."""

    name: str
    description: str
    control_dt: float
    physics_dt: float | None
    max_episode_steps: int
    start: FloatArray
    goals: tuple[Goal, ...]
    obstacles: tuple[Obstacle, ...]
    disturbance: Disturbance
    velocity_measurement: VelocityMeasurement
    obstacle_speed: float
    randomize: Randomize

    def without_obstacles(self) -> Scenario:
        """The same scenario with every obstacle removed."""
        return _replace(self, obstacles=())

    def with_obstacle_speed(self, obstacle_speed: float) -> Scenario:
        """The same scenario with another ``obstacle_speed`` scale.

        Raises:
            ValueError: when ``obstacle_speed`` is negative or not finite.
        """
        value = _number(obstacle_speed, "obstacle_speed", minimum=0.0)
        return _replace(self, obstacle_speed=value)


def _replace(scenario: Scenario, **changes: Any) -> Scenario:
    fields = {k: getattr(scenario, k) for k in scenario.__dataclass_fields__}
    fields.update(changes)
    return Scenario(**fields)


# ----------------------------------------------------------------------------- validation helpers


def _check_keys(
    data: Any, path: str, required: Sequence[str], optional: Sequence[str] = ()
) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} must be a mapping, got {data!r}")
    allowed = set(required) | set(optional)
    for key in data:
        if key not in allowed:
            raise ValueError(
                f"{path}.{key} is not a known key (allowed: {', '.join(sorted(allowed))})"
            )
    for key in required:
        if key not in data:
            raise ValueError(f"{path}.{key} is required")
    return data


def _number(
    value: Any,
    path: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{path} must be a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{path} must be finite, got {value!r}")
    if positive and out <= 0.0:
        raise ValueError(f"{path} must be > 0, got {value!r}")
    if minimum is not None and out < minimum:
        raise ValueError(f"{path} must be >= {minimum:g}, got {value!r}")
    return out


def _vector(
    value: Any,
    path: str,
    length: int,
    *,
    minimum: float | None = None,
    positive: bool = False,
) -> FloatArray:
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{path} must be a list of {length} numbers, got {value!r}")
    items = list(value)
    if len(items) != length:
        raise ValueError(f"{path} must have {length} values, got {len(items)}: {value!r}")
    return np.array(
        [
            _number(v, f"{path}[{i}]", minimum=minimum, positive=positive)
            for i, v in enumerate(items)
        ],
        dtype=np.float64,
    )


def _per_dof(value: Any, path: str, *, minimum: float | None = None, positive: bool = False):
    if isinstance(value, Sequence | np.ndarray) and not isinstance(value, str):
        return _vector(value, path, N_DOF, minimum=minimum, positive=positive)
    return np.full(N_DOF, _number(value, path, minimum=minimum, positive=positive))


def _string(value: Any, path: str) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{path} must be a non-empty string, got {value!r}")
    return value


def _choice(value: Any, path: str, choices: Sequence[str], what: str) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{path}: unknown {what} {value!r}; expected one of {', '.join(choices)}")
    return value


# ------------------------------------------------------------------------------------ sections


def _parse_goal(data: Any, path: str) -> Goal:
    data = _check_keys(data, path, ["base"], ["ee", "grasp", "tolerance", "ee_tolerance"])
    ee = data.get("ee")
    grasp = data.get("grasp", False)
    if not isinstance(grasp, bool):
        raise ValueError(f"{path}.grasp must be true or false, got {grasp!r}")
    ee_vec = None if ee is None else _vector(ee, f"{path}.ee", 3)
    if grasp and ee_vec is None:
        raise ValueError(f"{path}.ee is required when {path}.grasp is true (the object's position)")
    return Goal(
        base=_vector(data["base"], f"{path}.base", 2),
        ee=ee_vec,
        grasp=grasp,
        tolerance=_number(data.get("tolerance", 0.1), f"{path}.tolerance", positive=True),
        ee_tolerance=_number(data.get("ee_tolerance", 0.04), f"{path}.ee_tolerance", positive=True),
    )


def _parse_motion(data: Any, path: str) -> Motion:
    static = Motion(
        kind="static",
        velocity=np.zeros(3),
        anchor_time=0.0,
        waypoints=np.zeros((0, 3)),
        speed=0.0,
        mode="loop",
        amplitude=np.zeros(3),
        period=1.0,
        phase=0.0,
    )
    if data is None:
        return static
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} must be a mapping, got {data!r}")
    kinds = [k for k in data if k in MOTION_TYPES]
    if len(kinds) != 1:
        unknown = [k for k in data if k not in (*MOTION_TYPES, "speed", "mode", "anchor_time")]
        if unknown:
            raise ValueError(
                f"{path}: unknown motion type {unknown[0]!r}; expected one of "
                f"{', '.join(MOTION_TYPES)}"
            )
        raise ValueError(f"{path} needs exactly one of {', '.join(MOTION_TYPES)}, got {data!r}")
    kind = kinds[0]
    if kind == "velocity":
        _check_keys(data, path, ["velocity"], ["anchor_time"])
        return _replace_motion(
            static,
            kind=kind,
            velocity=_vector(data["velocity"], f"{path}.velocity", 3),
            anchor_time=_number(data.get("anchor_time", 0.0), f"{path}.anchor_time"),
        )
    if kind == "waypoints":
        _check_keys(data, path, ["waypoints", "speed"], ["mode"])
        raw = data["waypoints"]
        if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) == 0:
            raise ValueError(f"{path}.waypoints must be a non-empty list of [x, y, z], got {raw!r}")
        points = np.array([_vector(p, f"{path}.waypoints[{i}]", 3) for i, p in enumerate(raw)])
        mode = _choice(data.get("mode", "loop"), f"{path}.mode", WAYPOINT_MODES, "waypoint mode")
        return _replace_motion(
            static,
            kind=kind,
            waypoints=points,
            speed=_number(data["speed"], f"{path}.speed", positive=True),
            mode=mode,
        )
    osc = _check_keys(data["oscillate"], f"{path}.oscillate", ["amplitude", "period"], ["phase"])
    _check_keys(data, path, ["oscillate"])
    return _replace_motion(
        static,
        kind=kind,
        amplitude=_vector(osc["amplitude"], f"{path}.oscillate.amplitude", 3),
        period=_number(osc["period"], f"{path}.oscillate.period", positive=True),
        phase=_number(osc.get("phase", 0.0), f"{path}.oscillate.phase"),
    )


def _replace_motion(motion: Motion, **changes: Any) -> Motion:
    fields = {k: getattr(motion, k) for k in motion.__dataclass_fields__}
    fields.update(changes)
    return Motion(**fields)


def _parse_obstacle(data: Any, path: str) -> Obstacle:
    sizes = {"sphere": ("radius",), "cylinder": ("radius", "half_height"), "box": ("half_extents",)}
    common = ["orientation", "motion", "group", "rgba"]
    data = _check_keys(
        data, path, ["name", "type", "position"], [*common, "radius", "half_height", "half_extents"]
    )
    name = _string(data["name"], f"{path}.name")
    kind = _choice(data["type"], f"{path}.type", OBSTACLE_TYPES, "obstacle type")
    for key in ("radius", "half_height", "half_extents"):
        if key in data and key not in sizes[kind]:
            raise ValueError(
                f"{path}.{key} is not used by a {kind} (it takes {', '.join(sizes[kind])})"
            )
        if key not in data and key in sizes[kind]:
            raise ValueError(f"{path}.{key} is required for a {kind}")
    radius = _number(data["radius"], f"{path}.radius", positive=True) if "radius" in data else 0.0
    half_height = (
        _number(data["half_height"], f"{path}.half_height", positive=True)
        if "half_height" in data
        else 0.0
    )
    half_extents = (
        _vector(data["half_extents"], f"{path}.half_extents", 3, positive=True)
        if "half_extents" in data
        else np.zeros(3)
    )
    quat = _vector(data.get("orientation", [1.0, 0.0, 0.0, 0.0]), f"{path}.orientation", 4)
    norm = float(np.linalg.norm(quat))
    if norm < QUAT_NORM_EPS:
        raise ValueError(f"{path}.orientation must be a nonzero quaternion, got {quat.tolist()}")
    motion = _parse_motion(data.get("motion"), f"{path}.motion")
    position = _vector(data["position"], f"{path}.position", 3)
    if motion.kind == "waypoints":
        path_points = np.vstack([position, motion.waypoints])
        if np.any(np.linalg.norm(np.diff(path_points, axis=0), axis=1) < WAYPOINT_EPS):
            raise ValueError(f"{path}.motion.waypoints repeats a point (zero-length segment)")
    group = data.get("group")
    rgba = data.get("rgba")
    return Obstacle(
        name=name,
        type=kind,
        radius=radius,
        half_height=half_height,
        half_extents=half_extents,
        position=position,
        orientation=quat / norm,
        motion=motion,
        group=None if group is None else _string(group, f"{path}.group"),
        rgba=None if rgba is None else _vector(rgba, f"{path}.rgba", 4, minimum=0.0),
    )


def _parse_disturbance(data: Any, path: str) -> Disturbance:
    if data is None:
        data = {"type": "none"}
    data = _check_keys(data, path, ["type"], ["amplitude", "frequency", "phase", "start_time"])
    kind = _choice(data["type"], f"{path}.type", DISTURBANCE_TYPES, "disturbance type")
    allowed = {
        "none": (),
        "sine": ("amplitude", "frequency", "phase"),
        "step": ("amplitude", "start_time"),
        "noise": ("amplitude",),
    }[kind]
    for key in ("amplitude", "frequency", "phase", "start_time"):
        if key in data and key not in allowed:
            raise ValueError(f"{path}.{key} is not used by a {kind} disturbance")
    if kind != "none" and "amplitude" not in data:
        raise ValueError(f"{path}.amplitude is required for a {kind} disturbance")
    if kind == "sine" and "frequency" not in data:
        raise ValueError(f"{path}.frequency is required for a sine disturbance")
    minimum = None if kind == "step" else 0.0
    amplitude = (
        _vector(data["amplitude"], f"{path}.amplitude", N_DOF, minimum=minimum)
        if kind != "none"
        else np.zeros(N_DOF)
    )
    frequency = (
        _per_dof(data["frequency"], f"{path}.frequency", positive=True)
        if "frequency" in data
        else np.zeros(N_DOF)
    )
    phase = _per_dof(data["phase"], f"{path}.phase") if "phase" in data else None
    return Disturbance(
        type=kind,
        amplitude=amplitude,
        frequency=frequency,
        phase=phase,
        start_time=_number(data.get("start_time", 0.0), f"{path}.start_time", minimum=0.0),
    )


def _parse_velocity_measurement(data: Any, path: str) -> VelocityMeasurement:
    if data is None:
        data = {}
    data = _check_keys(data, path, [], ["scale", "bias", "noise"])
    return VelocityMeasurement(
        scale=_number(data.get("scale", 1.0), f"{path}.scale", minimum=0.0),
        bias=_vector(data.get("bias", [0.0, 0.0, 0.0]), f"{path}.bias", 3),
        noise=_number(data.get("noise", 0.0), f"{path}.noise", minimum=0.0),
    )


def _parse_randomize(data: Any, path: str) -> Randomize:
    if data is None:
        data = {}
    data = _check_keys(data, path, [], ["start", "obstacle_position"])
    return Randomize(
        start=_vector(data.get("start", [0.0, 0.0]), f"{path}.start", 2, minimum=0.0),
        obstacle_position=_vector(
            data.get("obstacle_position", [0.0, 0.0, 0.0]),
            f"{path}.obstacle_position",
            3,
            minimum=0.0,
        ),
    )


def parse_scenario(data: Any, path: str = "scenario") -> Scenario:
    """Validate a scenario given as a mapping (the parsed YAML).

    Args:
        data: The scenario mapping.
        path: Name of the root in error messages.

    Returns:
        The validated scenario.

    Raises:
        ValueError: naming the field path and the bad value.
    """
    data = _check_keys(
        data,
        path,
        ["control_dt", "max_episode_steps", "start", "goals"],
        [
            "name",
            "description",
            "physics_dt",
            "obstacles",
            "disturbance",
            "velocity_measurement",
            "obstacle_speed",
            "randomize",
        ],
    )
    steps = data["max_episode_steps"]
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps <= 0:
        raise ValueError(f"{path}.max_episode_steps must be a positive integer, got {steps!r}")
    control_dt = _number(data["control_dt"], f"{path}.control_dt", positive=True)
    physics_dt = (
        _number(data["physics_dt"], f"{path}.physics_dt", positive=True)
        if data.get("physics_dt") is not None
        else None
    )
    if physics_dt is not None:
        ratio = control_dt / physics_dt
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                f"{path}.control_dt must be a whole multiple of {path}.physics_dt "
                f"({physics_dt}), got {control_dt}"
            )
    goals_raw = data["goals"]
    if not isinstance(goals_raw, Sequence) or isinstance(goals_raw, str) or not goals_raw:
        raise ValueError(f"{path}.goals must be a non-empty list, got {goals_raw!r}")
    obstacles_raw = data.get("obstacles") or []
    if not isinstance(obstacles_raw, Sequence) or isinstance(obstacles_raw, str):
        raise ValueError(f"{path}.obstacles must be a list, got {obstacles_raw!r}")
    obstacles = tuple(
        _parse_obstacle(o, f"{path}.obstacles[{i}]") for i, o in enumerate(obstacles_raw)
    )
    names: set[str] = set()
    for i, obstacle in enumerate(obstacles):
        if obstacle.name in names:
            raise ValueError(f"{path}.obstacles[{i}].name {obstacle.name!r} is used twice")
        names.add(obstacle.name)
    name = data.get("name", "custom")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ValueError(f"{path}.description must be a string, got {description!r}")
    return Scenario(
        name=_string(name, f"{path}.name"),
        description=description,
        control_dt=control_dt,
        physics_dt=physics_dt,
        max_episode_steps=int(steps),
        start=_vector(data["start"], f"{path}.start", 2),
        goals=tuple(_parse_goal(g, f"{path}.goals[{i}]") for i, g in enumerate(goals_raw)),
        obstacles=obstacles,
        disturbance=_parse_disturbance(data.get("disturbance"), f"{path}.disturbance"),
        velocity_measurement=_parse_velocity_measurement(
            data.get("velocity_measurement"), f"{path}.velocity_measurement"
        ),
        obstacle_speed=_number(
            data.get("obstacle_speed", 1.0), f"{path}.obstacle_speed", minimum=0.0
        ),
        randomize=_parse_randomize(data.get("randomize"), f"{path}.randomize"),
    )


def load_scenario(source: str | os.PathLike[str] | Mapping[str, Any] | Scenario) -> Scenario:
    """Load and validate a scenario.

    Args:
        source: A :class:`Scenario` (returned as is), a mapping with the schema of the module
            docstring, the name of a shipped scenario (``"scenario_a"``, ``"scenario_b"``) or the
            path of a YAML file.

    Returns:
        The validated scenario.

    Raises:
        FileNotFoundError: when the file does not exist (the message names the path).
        ValueError: when the content is invalid (the message names the field path and value).

    Example:
        >>> from safe_env.scenario import load_scenario
        >>> s = load_scenario("scenario_a")
        >>> s.start.tolist(), s.goals[0].base.tolist()
        ([0.0, 0.0], [0.0, 2.0])
    """
    if isinstance(source, Scenario):
        return source
    if isinstance(source, Mapping):
        return parse_scenario(source)
    if not isinstance(source, str | os.PathLike):
        raise ValueError(f"scenario must be a path, a mapping or a Scenario, got {source!r}")
    path = Path(source)
    shipped = SCENARIO_DIR / f"{source}.yaml"
    if isinstance(source, str) and not path.suffix and shipped.is_file():
        path = shipped
    if not path.is_file():
        raise FileNotFoundError(f"scenario file not found: {str(path)!r}")
    with path.open(encoding="utf-8") as stream:
        try:
            data = yaml.safe_load(stream)
        except yaml.YAMLError as err:
            raise ValueError(f"scenario file {str(path)!r} is not valid YAML: {err}") from err
    return parse_scenario(data)
