"""The robot as the safety shield sees it, read from the compiled MuJoCo model.

The MJCF (``safe_env/assets/mobile_manipulator.xml``) is the one description of the robot.
:func:`extract_robot` turns the compiled :class:`mujoco.MjModel` into plain dataclasses of numpy
arrays (bodies, joints, collision capsules, velocity limits), which the Rust shield receives once.

Kinematics follow MuJoCo's semantics exactly (``mj_kinematics``), for body ``b`` with parent
``p`` (world frame = identity):

1. ``xpos_b = xpos_p + xmat_p @ pos_b`` and ``xquat_b = xquat_p * quat_b``;
2. then, for each joint of ``b`` in order, with the *current* frame of ``b``:

   * slide: ``xpos_b += (xmat_b @ axis) * (q - qpos0)``;
   * hinge: ``xanchor = xpos_b + xmat_b @ anchor``;
     ``xquat_b = xquat_b * axis_angle(axis, q - qpos0)``;
     ``xpos_b = xanchor - xmat_b(new) @ anchor``.

Joints that no velocity actuator drives (the gripper fingers) have ``dof == -1``: the shield treats
them as frozen at their ``home`` keyframe value, and that displacement is already folded into the
body's ``pos``/``quat`` here, so a consumer applies only the joints with ``dof >= 0``. (For this
robot the fingers' home value equals ``qpos0``, so ``pos``/``quat`` equal ``model.body_pos`` /
``model.body_quat``.)

A capsule of geom ``g`` in body ``b`` is the segment ``geom_pos[g] -+ R(geom_quat[g]) e_z
half_length`` in the frame of ``b`` with radius ``geom_size[g, 0]`` (``half_length =
geom_size[g, 1]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ROBOT_XML",
    "BodyDescription",
    "CapsuleDescription",
    "JointDescription",
    "RobotDescription",
    "extract_robot",
    "quat_mul",
    "quat_to_mat",
]

FloatArray = NDArray[np.float64]

#: The robot MJCF shipped with the package (absolute path).
ROBOT_XML = Path(__file__).resolve().parent / "assets" / "mobile_manipulator.xml"

#: Name of the keyframe whose values freeze the joints no actuator drives.
HOME_KEYFRAME = "home"


@dataclass(frozen=True)
class JointDescription:
    """One joint of a robot body.

    Attributes:
        name: MuJoCo joint name.
        kind: ``"slide"`` or ``"hinge"``.
        axis: Joint axis in the body frame (``model.jnt_axis``), unit length, shape (3,).
        anchor: Joint anchor in the body frame (``model.jnt_pos``), shape (3,).
        qpos0: Reference position (``model.qpos0``): the body pose in the model is at q = qpos0.
        dof: Index into the 8-vector of controlled DoF, or -1 for a joint that no velocity
            actuator drives (frozen at ``frozen_value`` and folded into the body transform).
        qpos_adr: Address of the joint in ``data.qpos``.
        qvel_adr: Address of the joint in ``data.qvel``.
        limited: Whether the joint has position limits.
        range: (lower, upper) position limits (``model.jnt_range``); meaningless if not limited.
        frozen_value: The ``home`` keyframe value (used for ``dof == -1`` joints).
    """

    name: str
    kind: str
    axis: FloatArray
    anchor: FloatArray
    qpos0: float
    dof: int
    qpos_adr: int
    qvel_adr: int
    limited: bool
    range: tuple[float, float]
    frozen_value: float


@dataclass(frozen=True)
class BodyDescription:
    """One robot body.

    Attributes:
        name: MuJoCo body name.
        parent: Index of the parent in :attr:`RobotDescription.bodies`, -1 for the world.
        pos: Position in the parent frame (``model.body_pos``, with frozen joints folded in).
        quat: Orientation in the parent frame, unit quaternion (w, x, y, z).
        joints: The body's joints in MuJoCo order.
        body_id: MuJoCo body id.
    """

    name: str
    parent: int
    pos: FloatArray
    quat: FloatArray
    joints: tuple[JointDescription, ...]
    body_id: int


@dataclass(frozen=True)
class CapsuleDescription:
    """One robot collision capsule (segment p0-p1 swept by a ball of ``radius``).

    Attributes:
        name: MuJoCo geom name.
        body: Index of the carrying body in :attr:`RobotDescription.bodies`.
        p0: First segment end in the body frame, shape (3,).
        p1: Second segment end in the body frame, shape (3,).
        radius: Capsule radius (m).
        geom_id: MuJoCo geom id.
    """

    name: str
    body: int
    p0: FloatArray
    p1: FloatArray
    radius: float
    geom_id: int


@dataclass(frozen=True)
class RobotDescription:
    """Kinematics, collision capsules and command limits of the robot.

    Attributes:
        bodies: Robot bodies, parents before children; ``bodies[0]`` is the base.
        capsules: Every robot collision geom (all are capsules).
        dof_names: Joint names of the controlled DoF, in actuator order.
        velocity_lower: Lower velocity command limits (actuator ctrlrange), shape (n_dof,).
        velocity_upper: Upper velocity command limits (actuator ctrlrange), shape (n_dof,).
        qpos_adr: ``data.qpos`` address of each controlled DoF, shape (n_dof,).
        qvel_adr: ``data.qvel`` address of each controlled DoF, shape (n_dof,).
        actuator_ids: MuJoCo ids of the velocity actuators, shape (n_dof,).
        position_lower: Lower position limit of each DoF (-inf when unlimited), shape (n_dof,).
        position_upper: Upper position limit of each DoF (+inf when unlimited), shape (n_dof,).
        q_home: The ``home`` keyframe value of each DoF, shape (n_dof,).
    """

    bodies: tuple[BodyDescription, ...]
    capsules: tuple[CapsuleDescription, ...]
    dof_names: tuple[str, ...]
    velocity_lower: FloatArray
    velocity_upper: FloatArray
    qpos_adr: NDArray[np.int64]
    qvel_adr: NDArray[np.int64]
    actuator_ids: NDArray[np.int64]
    position_lower: FloatArray
    position_upper: FloatArray
    q_home: FloatArray
    geom_ids: NDArray[np.int64] = field(init=False)

    def __post_init__(self) -> None:
        ids = np.array([c.geom_id for c in self.capsules], dtype=np.int64)
        object.__setattr__(self, "geom_ids", ids)

    @property
    def n_dof(self) -> int:
        """Number of controlled DoF (8 for this robot)."""
        return len(self.dof_names)

    def body_index(self, name: str) -> int:
        """Index in :attr:`bodies` of the body called ``name``.

        Raises:
            KeyError: when no robot body has that name.
        """
        for i, body in enumerate(self.bodies):
            if body.name == name:
                return i
        raise KeyError(f"no robot body named {name!r}")


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product ``a * b`` of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_to_mat(q: FloatArray) -> FloatArray:
    """Rotation matrix of a unit (w, x, y, z) quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _axis_angle_quat(axis: FloatArray, angle: float) -> FloatArray:
    half = 0.5 * angle
    return np.concatenate([[np.cos(half)], np.sin(half) * axis])


def _is_velocity_actuator(model: mujoco.MjModel, a: int) -> bool:
    """A MuJoCo ``<velocity>`` actuator: force = kv (ctrl - qdot), no activation dynamics."""
    kv = model.actuator_gainprm[a, 0]
    return bool(
        model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        and model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE
        and model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        and kv > 0.0
        and model.actuator_biasprm[a, 0] == 0.0
        and model.actuator_biasprm[a, 1] == 0.0
        and model.actuator_biasprm[a, 2] == -kv
    )


def _root_of(model: mujoco.MjModel, body: int) -> int:
    while model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return body


def _home_qpos(model: mujoco.MjModel) -> FloatArray:
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEYFRAME)
    if key < 0:
        return model.qpos0.copy()
    return model.key_qpos[key].copy()


def extract_robot(model: mujoco.MjModel) -> RobotDescription:
    """Read the robot (kinematic tree, capsules, velocity limits) from a compiled model.

    The controlled DoF are the joints driven by the model's velocity actuators, in actuator order.
    The robot is the subtree of the world child that holds the first of those joints (the base);
    other world children (obstacles, the grasp object) are not part of it.

    Args:
        model: A compiled model containing the robot MJCF (obstacles may have been added).

    Returns:
        The robot description; every array is a fresh float64/int64 copy.

    Raises:
        ValueError: when the model has no velocity actuator, a velocity actuator has no control
            range, two actuators drive the same joint, a robot joint is not slide/hinge, a frozen
            joint follows a controlled joint in the same body, or a robot collision geom is not a
            capsule.

    Example:
        >>> import mujoco
        >>> from safe_env.robot_model import extract_robot
        >>> from safe_env.robot_model import ROBOT_XML
        >>> robot = extract_robot(mujoco.MjModel.from_xml_path(str(ROBOT_XML)))
        >>> robot.n_dof, robot.bodies[0].name
        (8, 'base')
    """
    actuators = [a for a in range(model.nu) if _is_velocity_actuator(model, a)]
    if not actuators:
        raise ValueError("model has no velocity actuator: cannot tell the controlled DoF")
    dof_of_joint: dict[int, int] = {}
    lower, upper = [], []
    for k, a in enumerate(actuators):
        joint = int(model.actuator_trnid[a, 0])
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        if joint in dof_of_joint:
            raise ValueError(f"actuator {name!r} drives joint {joint} that another one drives")
        lo, hi = (float(v) for v in model.actuator_ctrlrange[a])
        if not lo < hi:
            raise ValueError(f"actuator {name!r} needs a ctrlrange lo < hi, got ({lo}, {hi})")
        dof_of_joint[joint] = k
        lower.append(lo)
        upper.append(hi)

    first_body = int(model.jnt_bodyid[int(model.actuator_trnid[actuators[0], 0])])
    root = _root_of(model, first_body)
    robot_ids = [b for b in range(1, model.nbody) if _root_of(model, b) == root]
    index_of = {b: i for i, b in enumerate(robot_ids)}
    for joint in dof_of_joint:
        if int(model.jnt_bodyid[joint]) not in index_of:
            raise ValueError(f"velocity-actuated joint {joint} is outside the robot subtree")
    home = _home_qpos(model)

    bodies: list[BodyDescription] = []
    for b in robot_ids:
        pos = model.body_pos[b].astype(np.float64).copy()
        quat = model.body_quat[b].astype(np.float64).copy()
        joints: list[JointDescription] = []
        seen_controlled = False
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            jtype = model.jnt_type[j]
            if jtype == mujoco.mjtJoint.mjJNT_SLIDE:
                kind = "slide"
            elif jtype == mujoco.mjtJoint.mjJNT_HINGE:
                kind = "hinge"
            else:
                raise ValueError(
                    f"robot joint {jname!r}: only slide and hinge joints are supported"
                )
            adr = int(model.jnt_qposadr[j])
            dof = dof_of_joint.get(j, -1)
            axis = model.jnt_axis[j].astype(np.float64).copy()
            anchor = model.jnt_pos[j].astype(np.float64).copy()
            qpos0 = float(model.qpos0[adr])
            frozen = float(home[adr])
            if dof >= 0:
                seen_controlled = True
            else:
                if seen_controlled:
                    raise ValueError(
                        f"robot joint {jname!r} is not actuated but follows an actuated joint in "
                        "the same body: it cannot be folded into the body transform"
                    )
                pos, quat = _fold_joint(pos, quat, kind, axis, anchor, frozen - qpos0)
            joints.append(
                JointDescription(
                    name=jname,
                    kind=kind,
                    axis=axis,
                    anchor=anchor,
                    qpos0=qpos0,
                    dof=dof,
                    qpos_adr=adr,
                    qvel_adr=int(model.jnt_dofadr[j]),
                    limited=bool(model.jnt_limited[j]),
                    range=(float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1])),
                    frozen_value=frozen,
                )
            )
        parent = int(model.body_parentid[b])
        bodies.append(
            BodyDescription(
                name=mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b),
                parent=index_of.get(parent, -1),
                pos=pos,
                quat=quat,
                joints=tuple(joints),
                body_id=b,
            )
        )

    capsules: list[CapsuleDescription] = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b not in index_of or (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0):
            continue
        gname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ValueError(f"robot collision geom {gname!r} is not a capsule")
        radius, half_length = (float(v) for v in model.geom_size[g, :2])
        offset = quat_to_mat(model.geom_quat[g].astype(np.float64))[:, 2] * half_length
        center = model.geom_pos[g].astype(np.float64)
        capsules.append(
            CapsuleDescription(
                name=gname,
                body=index_of[b],
                p0=center - offset,
                p1=center + offset,
                radius=radius,
                geom_id=g,
            )
        )

    joints_by_dof = sorted(
        (jd for body in bodies for jd in body.joints if jd.dof >= 0), key=lambda jd: jd.dof
    )
    pos_lo = np.array([jd.range[0] if jd.limited else -np.inf for jd in joints_by_dof])
    pos_hi = np.array([jd.range[1] if jd.limited else np.inf for jd in joints_by_dof])
    return RobotDescription(
        bodies=tuple(bodies),
        capsules=tuple(capsules),
        dof_names=tuple(jd.name for jd in joints_by_dof),
        velocity_lower=np.array(lower),
        velocity_upper=np.array(upper),
        qpos_adr=np.array([jd.qpos_adr for jd in joints_by_dof], dtype=np.int64),
        qvel_adr=np.array([jd.qvel_adr for jd in joints_by_dof], dtype=np.int64),
        actuator_ids=np.array(actuators, dtype=np.int64),
        position_lower=pos_lo,
        position_upper=pos_hi,
        q_home=np.array([jd.frozen_value for jd in joints_by_dof]),
    )


def _fold_joint(
    pos: FloatArray,
    quat: FloatArray,
    kind: str,
    axis: FloatArray,
    anchor: FloatArray,
    delta: float,
) -> tuple[FloatArray, FloatArray]:
    """Fold a joint held at displacement ``delta`` into the body's fixed (pos, quat)."""
    rot = quat_to_mat(quat)
    if kind == "slide":
        return pos + rot @ axis * delta, quat
    new_quat = quat_mul(quat, _axis_angle_quat(axis, delta))
    new_quat /= np.linalg.norm(new_quat)
    xanchor = pos + rot @ anchor
    return xanchor - quat_to_mat(new_quat) @ anchor, new_quat
