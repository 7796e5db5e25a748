"""The robot description read from the MJCF reproduces MuJoCo's kinematics and geometry."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from safe_env.robot_model import ROBOT_XML, RobotDescription, extract_robot

N_CONFIGS = 1000
TOL = 1e-9
#: UR5e standard DH parameters (independent of the MJCF).
DH_D = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996]
DH_A = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0]
DH_ALPHA = [np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOT_XML))


@pytest.fixture(scope="module")
def robot(model: mujoco.MjModel) -> RobotDescription:
    return extract_robot(model)


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _axis_rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def fk(robot: RobotDescription, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Small FK from the description only (rotation matrices, not quaternions)."""
    n = len(robot.bodies)
    xpos, xmat = np.zeros((n, 3)), np.zeros((n, 3, 3))
    for i, body in enumerate(robot.bodies):
        if body.parent < 0:
            ppos, pmat = np.zeros(3), np.eye(3)
        else:
            ppos, pmat = xpos[body.parent], xmat[body.parent]
        pos = ppos + pmat @ body.pos
        mat = pmat @ _rot(body.quat)
        for joint in body.joints:
            if joint.dof < 0:
                continue
            delta = q[joint.dof] - joint.qpos0
            if joint.kind == "slide":
                pos = pos + mat @ joint.axis * delta
            else:
                anchor = pos + mat @ joint.anchor
                mat = mat @ _axis_rot(joint.axis, delta)
                pos = anchor - mat @ joint.anchor
        xpos[i], xmat[i] = pos, mat
    return xpos, xmat


def _random_q(rng: np.random.Generator, robot: RobotDescription) -> np.ndarray:
    q = rng.uniform(-np.pi, np.pi, robot.n_dof)
    q[:2] = rng.uniform(-5.0, 5.0, 2)
    return q


def test_fk_from_description_matches_mujoco_bodies_and_capsules(model, robot):
    data = mujoco.MjData(model)
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    rng = np.random.default_rng(1234)
    ids = [b.body_id for b in robot.bodies]
    worst = 0.0
    for _ in range(N_CONFIGS):
        q = _random_q(rng, robot)
        data.qpos[:] = model.key_qpos[key]
        data.qpos[robot.qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        xpos, xmat = fk(robot, q)
        worst = max(worst, np.max(np.abs(xpos - data.xpos[ids])))
        worst = max(worst, np.max(np.abs(xmat - data.xmat[ids].reshape(-1, 3, 3))))
        # quaternions agree up to sign
        for i, b in enumerate(ids):
            expected = np.zeros(4)
            mujoco.mju_mat2Quat(expected, xmat[i].ravel())
            got = data.xquat[b]
            worst = max(worst, min(np.max(np.abs(got - expected)), np.max(np.abs(got + expected))))
        for cap in robot.capsules:
            g = cap.geom_id
            half = model.geom_size[g, 1] * data.geom_xmat[g].reshape(3, 3)[:, 2]
            mj0, mj1 = data.geom_xpos[g] - half, data.geom_xpos[g] + half
            p0 = xpos[cap.body] + xmat[cap.body] @ cap.p0
            p1 = xpos[cap.body] + xmat[cap.body] @ cap.p1
            worst = max(worst, np.max(np.abs(p0 - mj0)), np.max(np.abs(p1 - mj1)))
    assert worst < TOL


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, d],
            [0, 0, 0, 1],
        ]
    )


def test_arm_is_ur5e_standard_dh(model, robot):
    """The flange (gripper body) pose relative to the arm mount equals the DH product.

    The mount (DH frame 0) is the shoulder link's fixed frame in the base, before joint 1.
    """
    data = mujoco.MjData(model)
    shoulder = model.body("shoulder_link").id
    base = model.body("base").id
    flange = model.body("gripper").id
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = _random_q(rng, robot)
        data.qpos[robot.qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        t = np.eye(4)
        for k in range(6):
            t = t @ _dh(q[2 + k], DH_D[k], DH_A[k], DH_ALPHA[k])
        r_base = data.xmat[base].reshape(3, 3)
        r_mount = r_base @ _rot(model.body_quat[shoulder])
        mount_pos = data.xpos[base] + r_base @ model.body_pos[shoulder]
        rel_pos = r_mount.T @ (data.xpos[flange] - mount_pos)
        rel_mat = r_mount.T @ data.xmat[flange].reshape(3, 3)
        np.testing.assert_allclose(rel_pos, t[:3, 3], atol=1e-12)
        np.testing.assert_allclose(rel_mat, t[:3, :3], atol=1e-12)


def test_description_fields(model, robot):
    assert robot.n_dof == 8
    assert robot.dof_names == (
        "base_x",
        "base_y",
        "shoulder_pan",
        "shoulder_lift",
        "elbow",
        "wrist_1",
        "wrist_2",
        "wrist_3",
    )
    assert robot.bodies[0].name == "base" and robot.bodies[0].parent == -1
    for i, body in enumerate(robot.bodies):
        assert body.parent < i
        np.testing.assert_array_equal(body.pos, model.body_pos[body.body_id])
        np.testing.assert_array_equal(body.quat, model.body_quat[body.body_id])
    np.testing.assert_array_equal(robot.velocity_lower, model.actuator_ctrlrange[:8, 0])
    np.testing.assert_array_equal(robot.velocity_upper, model.actuator_ctrlrange[:8, 1])
    np.testing.assert_array_equal(robot.velocity_upper, [1, 1, 2, 2, 3, 3, 3, 3])
    fingers = [j for b in robot.bodies for j in b.joints if j.name.startswith("finger")]
    assert len(fingers) == 2 and all(j.dof == -1 and j.frozen_value == 0.0 for j in fingers)
    # every collision geom of the robot is a capsule, and every one is described
    robot_bodies = {b.body_id for b in robot.bodies}
    collision = [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] in robot_bodies
        and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]
    assert sorted(collision) == sorted(c.geom_id for c in robot.capsules)
    assert all(model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE for g in collision)
    assert len(robot.capsules) == 15


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_base_capsules_cover_the_base_box(model, robot):
    box = model.geom("base_box")
    half = model.geom_size[box.id]
    center = model.geom_pos[box.id]
    rng = np.random.default_rng(3)
    # the box's corners and random points inside it
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    points = center + np.vstack([corners, rng.uniform(-1, 1, (20000, 3))]) * half
    base_caps = [c for c in robot.capsules if c.body == 0]
    assert len(base_caps) == 4
    inside = np.zeros(len(points), dtype=bool)
    for cap in base_caps:
        inside |= _point_segment_distance(points, cap.p0, cap.p1) <= cap.radius + 1e-12
    assert inside.all()


def test_home_keyframe_is_collision_free(model, robot):
    """No two capsules of non-adjacent bodies overlap and nothing goes below the floor."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    fromto = np.zeros(6)
    parent = [b.parent for b in robot.bodies]
    for i, ci in enumerate(robot.capsules):
        half = model.geom_size[ci.geom_id, 1] * data.geom_xmat[ci.geom_id].reshape(3, 3)[:, 2]
        low = min((data.geom_xpos[ci.geom_id] + s * half)[2] for s in (-1, 1))
        assert low - ci.radius > 0.0, ci.name
        for cj in robot.capsules[i + 1 :]:
            a, b = ci.body, cj.body
            if a == b or parent[a] == b or parent[b] == a:
                continue
            dist = mujoco.mj_geomDistance(model, data, ci.geom_id, cj.geom_id, 1.0, fromto)
            assert dist > 0.0, (ci.name, cj.name, dist)


def test_velocity_tracking_after_a_step_change(model, robot):
    """After a step change of the command, |qdot - ctrl| is small within two control periods."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    lo, hi = robot.velocity_lower, robot.velocity_upper
    substeps = 10  # 0.02 s control period / 0.002 s timestep
    worst = np.zeros(8)
    for _ in range(40):
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        data.qpos[robot.qpos_adr[2:]] += rng.uniform(-0.6, 0.6, 6)
        data.ctrl[robot.actuator_ids] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data, 3 * substeps)
        target = rng.uniform(lo, hi)
        data.ctrl[robot.actuator_ids] = target
        mujoco.mj_step(model, data, 2 * substeps)
        worst = np.maximum(worst, np.abs(data.qvel[robot.qvel_adr] - target))
    assert np.all(worst < 0.01 * hi), worst


FOLD_XML = """
<mujoco>
  <worldbody>
    <body name="base">
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.05"/>
      <body name="tool" pos="0.3 0 0.1" quat="0.9238795 0 0.3826834 0">
        <joint name="frozen" type="hinge" axis="0 1 0" pos="0.05 0 0.02"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.02"/>
        <body name="tip" pos="0 0 0.25">
          <joint name="h" type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity joint="x" kv="10" ctrlrange="-1 1"/>
    <velocity joint="h" kv="10" ctrlrange="-2 2"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0.7 0"/></keyframe>
</mujoco>
"""


def test_frozen_joints_are_folded_at_their_keyframe_value():
    model = mujoco.MjModel.from_xml_string(FOLD_XML)
    robot = extract_robot(model)
    assert robot.dof_names == ("x", "h")
    frozen = robot.bodies[1].joints[0]
    assert frozen.dof == -1 and frozen.frozen_value == pytest.approx(0.7)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(5)
    ids = [b.body_id for b in robot.bodies]
    for _ in range(50):
        q = rng.uniform(-2, 2, 2)
        data.qpos[:] = [q[0], 0.7, q[1]]
        mujoco.mj_kinematics(model, data)
        xpos, xmat = fk(robot, q)
        np.testing.assert_allclose(xpos, data.xpos[ids], atol=TOL)
        np.testing.assert_allclose(xmat, data.xmat[ids].reshape(-1, 3, 3), atol=TOL)


def test_extract_robot_errors():
    no_actuator = (
        "<mujoco><worldbody><body><joint type='slide'/><geom size='.1'/></body></worldbody>"
        "</mujoco>"
    )
    with pytest.raises(ValueError, match="no velocity actuator"):
        extract_robot(mujoco.MjModel.from_xml_string(no_actuator))
    box_geom = FOLD_XML.replace(
        '<geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.05"/>',
        '<geom name="chassis" type="box" size="0.1 0.1 0.1"/>',
    )
    with pytest.raises(ValueError, match="'chassis' is not a capsule"):
        extract_robot(mujoco.MjModel.from_xml_string(box_geom))
    after = (
        FOLD_XML.replace(
            '<joint name="frozen" type="hinge" axis="0 1 0" pos="0.05 0 0.02"/>',
            '<joint name="h0" type="hinge" axis="0 1 0"/>'
            '<joint name="frozen" type="hinge" axis="1 0 0"/>',
        )
        .replace('<velocity joint="h"', '<velocity joint="h0"')
        .replace('qpos="0 0.7 0"', 'qpos="0 0 0.7 0"')
    )
    with pytest.raises(ValueError, match="'frozen' is not actuated but follows"):
        extract_robot(mujoco.MjModel.from_xml_string(after))
