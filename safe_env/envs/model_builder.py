"""Build the simulation model: the robot MJCF plus a scenario's obstacles, object and goal marks.

The robot XML stays the single description of the robot; everything a scenario adds goes in with
:class:`mujoco.MjSpec` at construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from safe_env.robot_model import ROBOT_XML
from safe_env.scenario import Scenario

__all__ = [
    "OBJECT_HALF_EXTENTS",
    "OBSTACLE_CONAFFINITY",
    "OBSTACLE_CONTYPE",
    "BuiltModel",
    "build_model",
]

#: Obstacle collision bits: they collide with robot geoms (contype 2, conaffinity 1) only.
OBSTACLE_CONTYPE = 1
OBSTACLE_CONAFFINITY = 2
#: Half extents of the box-shaped object to grasp (visual only: it never collides).
OBJECT_HALF_EXTENTS = (0.014, 0.014, 0.08)
_DEFAULT_RGBA = {
    "sphere": (0.85, 0.25, 0.25, 1.0),
    "cylinder": (0.25, 0.45, 0.85, 1.0),
    "box": (0.55, 0.45, 0.35, 1.0),
}
_GEOM_TYPE = {
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
}


@dataclass(frozen=True)
class BuiltModel:
    """The compiled model and the ids the environment needs.

    Attributes:
        model: The compiled model.
        obstacle_mocap: Mocap index of each obstacle body, in scenario order.
        obstacle_geoms: Geom id of each obstacle, in scenario order.
        object_mocap: Mocap index of the object of each goal (-1 when the goal has no grasp).
    """

    model: mujoco.MjModel
    obstacle_mocap: np.ndarray
    obstacle_geoms: np.ndarray
    object_mocap: np.ndarray


def build_model(scenario: Scenario, width: int = 480, height: int = 480) -> BuiltModel:
    """Compile the robot MJCF with the scenario's obstacles (mocap bodies), objects and goals.

    Args:
        scenario: The validated scenario.
        width: Offscreen render width (the framebuffer is grown to it).
        height: Offscreen render height.

    Returns:
        The compiled model and the ids of what was added.
    """
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML))
    if scenario.physics_dt is not None:
        spec.option.timestep = scenario.physics_dt
    world = spec.worldbody
    for obstacle in scenario.obstacles:
        body = world.add_body(
            name=f"obstacle/{obstacle.name}",
            pos=obstacle.position.tolist(),
            quat=obstacle.orientation.tolist(),
            mocap=True,
        )
        if obstacle.type == "sphere":
            size = [obstacle.radius, 0.0, 0.0]
        elif obstacle.type == "cylinder":
            size = [obstacle.radius, obstacle.half_height, 0.0]
        else:
            size = obstacle.half_extents.tolist()
        rgba = obstacle.rgba if obstacle.rgba is not None else _DEFAULT_RGBA[obstacle.type]
        body.add_geom(
            name=f"obstacle/{obstacle.name}",
            type=_GEOM_TYPE[obstacle.type],
            size=size,
            rgba=list(rgba),
            contype=OBSTACLE_CONTYPE,
            conaffinity=OBSTACLE_CONAFFINITY,
            group=1,
        )
    for k, goal in enumerate(scenario.goals):
        marker_rgba = (
            [0.9, 0.15, 0.15, 0.45] if k == len(scenario.goals) - 1 else [0.15, 0.8, 0.3, 0.45]
        )
        world.add_geom(
            name=f"goal/{k}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[goal.tolerance + 0.15, 0.002, 0.0],
            pos=[float(goal.base[0]), float(goal.base[1]), 0.002],
            rgba=marker_rgba,
            contype=0,
            conaffinity=0,
            group=2,
        )
        if goal.grasp and goal.ee is not None:
            body = world.add_body(name=f"object/{k}", pos=goal.ee.tolist(), mocap=True)
            body.add_geom(
                name=f"object/{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(OBJECT_HALF_EXTENTS),
                rgba=[0.95, 0.8, 0.1, 1.0],
                contype=0,
                conaffinity=0,
                group=2,
            )
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, width)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, height)
    model = spec.compile()

    def mocap_of(name: str) -> int:
        return int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)])

    obstacle_mocap = np.array(
        [mocap_of(f"obstacle/{o.name}") for o in scenario.obstacles], dtype=np.int64
    )
    obstacle_geoms = np.array(
        [
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle/{o.name}")
            for o in scenario.obstacles
        ],
        dtype=np.int64,
    )
    object_mocap = np.array(
        [mocap_of(f"object/{k}") if g.grasp else -1 for k, g in enumerate(scenario.goals)],
        dtype=np.int64,
    )
    return BuiltModel(model, obstacle_mocap, obstacle_geoms, object_mocap)
