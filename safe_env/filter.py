"""Builds the native RDCBF filter from the robot's MJCF description and the env's obstacles.

Everything the filter knows about the robot comes from :class:`~safe_env.robot_model.
RobotDescription` (read off the compiled MuJoCo model): the kinematic tree, the collision
capsules, the velocity limits (actuator ctrlrange) and the joint position limits.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from safe_env import _rdcbf
from safe_env.envs.obstacles import ObstacleState
from safe_env.errors import InvalidInputError
from safe_env.robot_model import RobotDescription
from safe_env.scenario import Scenario

__all__ = [
    "PAPER_FILTER",
    "VARIANTS",
    "make_filter",
    "make_params",
    "obstacle_from_state",
    "robot_model",
    "self_collision_pairs",
    "turn_shares",
]

#: The shield variants, in the paper's order.
VARIANTS = ("cbf", "dcbf", "r1cbf", "r2cbf", "rdcbf")

#: The ``shield_params`` that make a variant the paper's filter exactly (safe_env's default
#: shield adds the least-violation relaxation and the backup gatekeeper).
PAPER_FILTER: Mapping[str, Any] = MappingProxyType({"feasibility": "none"})


def robot_model(description: RobotDescription) -> _rdcbf.RobotModel:
    """The native kinematic model of the robot (frozen joints are already folded in)."""
    bodies = [
        {
            "name": b.name,
            "parent": int(b.parent),
            "pos": [float(v) for v in b.pos],
            "quat": [float(v) for v in b.quat],
            "joints": [
                {
                    "kind": j.kind,
                    "axis": [float(v) for v in j.axis],
                    "anchor": [float(v) for v in j.anchor],
                    "qpos0": float(j.qpos0),
                    "dof": int(j.dof),
                }
                for j in b.joints
                if j.dof >= 0
            ],
        }
        for b in description.bodies
    ]
    capsules = [
        {
            "name": c.name,
            "body": int(c.body),
            "p0": [float(v) for v in c.p0],
            "p1": [float(v) for v in c.p1],
            "radius": float(c.radius),
        }
        for c in description.capsules
    ]
    return _rdcbf.RobotModel(bodies, capsules)


def self_collision_pairs(
    model: _rdcbf.RobotModel, q_reference: np.ndarray, margin: float, exclude_within: int = 2
) -> list[tuple[int, int]]:
    """Capsule pairs more than ``exclude_within`` links apart that are clear of each other by
    more than ``margin`` at ``q_reference`` (pairs that already touch at the nominal posture are
    a modelling artefact of the capsule cover, not something the filter can keep apart)."""
    segments = model.capsule_segments(np.asarray(q_reference, dtype=np.float64))
    radii = model.capsule_radii
    pairs = model.self_collision_pairs(exclude_within)
    if not pairs:
        return []
    i, j = np.array(pairs).T
    from safe_env import geometry

    d2, _, _ = geometry.segment_segment(
        segments[i, 0], segments[i, 1], segments[j, 0], segments[j, 1]
    )
    clear = np.sqrt(d2) - np.asarray(radii)[i] - np.asarray(radii)[j] > margin
    return [p for p, ok in zip(pairs, clear, strict=True) if ok]


def make_params(
    variant: str = "rdcbf", params: Mapping[str, Any] | _rdcbf.FilterParams | None = None
) -> _rdcbf.FilterParams:
    """Filter parameters for ``variant`` with ``params`` (a dict or FilterParams) applied."""
    if variant not in VARIANTS:
        raise InvalidInputError(f"shield variant must be one of {VARIANTS}, got {variant!r}")
    if isinstance(params, _rdcbf.FilterParams):
        return params.replace(variant=variant)
    extra = dict(params or {})
    if "variant" in extra and extra["variant"] != variant:
        raise InvalidInputError(
            f"shield_params['variant'] = {extra['variant']!r} contradicts shield={variant!r}"
        )
    extra["variant"] = variant
    return _rdcbf.FilterParams(**extra)


def make_filter(
    description: RobotDescription,
    params: _rdcbf.FilterParams,
    workspace: tuple[float, float, float, float] | None = None,
) -> _rdcbf.Filter:
    """The native filter for the robot: velocity bounds from ctrlrange, position limits of the
    limited joints, self-collision pairs clear at the home posture."""
    model = robot_model(description)
    position = np.stack([description.position_lower, description.position_upper], axis=1)
    pairs = self_collision_pairs(model, description.q_home, params.self_margin)
    return _rdcbf.Filter(
        model,
        description.velocity_lower,
        description.velocity_upper,
        params=params,
        position_limits=position,
        workspace=workspace,
        self_pairs=pairs,
    )


def obstacle_from_state(
    state: ObstacleState, exact_cuboids: bool = False, accel_bound: float = 0.0, turn: float = 0.0
) -> _rdcbf.Obstacle:
    """The filter's obstacle for one measured obstacle state (measured velocity), with the
    bound on its acceleration the backup check assumes (m/s², 0: it keeps its velocity) and
    the share of its speed it may turn with at any time (1: a path's corners)."""
    v = [float(x) for x in state.velocity]
    c = [float(x) for x in state.position]
    known = {"accel_bound": float(accel_bound), "turn": float(turn)}
    if state.type == "sphere":
        return _rdcbf.Obstacle.sphere(c, state.radius, v, **known)
    if state.type == "capsule":
        axis = np.asarray(state.rotation)[:, 2] * state.half_height
        a = (np.asarray(state.position) - axis).tolist()
        b = (np.asarray(state.position) + axis).tolist()
        return _rdcbf.Obstacle.capsule(a, b, state.radius, v, **known)
    if state.type == "box":
        size = [float(x) for x in state.size]
        rotation = np.asarray(state.rotation)
        return _rdcbf.Obstacle.cuboid(c, rotation, size, v, exact=exact_cuboids, **known)
    raise InvalidInputError(f"obstacle {state.name!r} has unknown type {state.type!r}")


def acceleration_bounds(scenario: Scenario) -> list[float]:
    """Per obstacle of ``scenario``, in its order, the bound on its acceleration (m/s²) the
    backup check is told: ``Motion.acceleration_bound`` at the scenario's speed scale."""
    return [o.motion.acceleration_bound(scenario.obstacle_speed) for o in scenario.obstacles]


def turn_shares(scenario: Scenario) -> list[float]:
    """Per obstacle of ``scenario``, in its order, the share of its speed it may turn with at
    any time that the backup check is told: ``Motion.turn_share`` (1 for a waypoint path)."""
    return [o.motion.turn_share() for o in scenario.obstacles]


def obstacles_from_states(
    states: Iterable[ObstacleState],
    exact_cuboids: bool = False,
    accel_bounds: Iterable[float] | None = None,
    turns: Iterable[float] | None = None,
) -> list[_rdcbf.Obstacle]:
    """:func:`obstacle_from_state` for each state, with ``accel_bounds`` and ``turns`` (one
    per state each, in order; none: 0 for every one)."""
    states = list(states)
    per_state = []
    for name, given in (("accel_bounds", accel_bounds), ("turns", turns)):
        values = [0.0] * len(states) if given is None else [float(a) for a in given]
        if len(values) != len(states):
            raise InvalidInputError(
                f"{name} has {len(values)} values for {len(states)} obstacle states"
            )
        per_state.append(values)
    return [
        obstacle_from_state(s, exact_cuboids, a, k)
        for s, a, k in zip(states, *per_state, strict=True)
    ]
