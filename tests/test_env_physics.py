"""Cost and distance measured by MuJoCo, obstacle motion, disturbance and the shield hooks."""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np
import pytest
from conftest import APPROACH_ID as A_ID
from conftest import CLUTTER_ID as B_ID

from safe_env.envs.mobile_manipulator_v0 import MobileManipulatorEnv
from safe_env.scenario import load_scenario


def _scenario(obstacles=(), **extra) -> dict:
    data = {
        "control_dt": 0.02,
        "max_episode_steps": 100,
        "start": [0.0, 0.0],
        "goals": [{"base": [0.0, 2.0]}],
        "obstacles": list(obstacles),
    }
    data.update(extra)
    return data


def _capsules_world(env: MobileManipulatorEnv):
    m, d = env.model, env.data
    out = []
    for cap in env.robot_description.capsules:
        g = cap.geom_id
        half = m.geom_size[g, 1] * d.geom_xmat[g].reshape(3, 3)[:, 2]
        out.append((d.geom_xpos[g] - half, d.geom_xpos[g] + half, cap.radius))
    return out


def _point_segment(p, a, b) -> float:
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def test_obstacle_on_the_robot_costs_one():
    sphere = {"name": "ball", "type": "sphere", "radius": 0.2, "position": [0.1, 0.0, 0.3]}
    env = MobileManipulatorEnv(scenario=_scenario([sphere]))
    try:
        _, info = env.reset(seed=0)
        assert info["min_distance"] <= 0.0
        _, _, term, _, info = env.step(np.zeros(8))
        assert info["cost"] == 1.0 and info["min_distance"] <= 0.0 and info["collisions"] == 1
        assert info["closest_pair"][1] == "ball" and not term
        _, _, _, _, info = env.step(np.zeros(8))
        assert info["collisions"] == 2
    finally:
        env.close()


def test_terminate_on_collision():
    box = {"name": "crate", "type": "box", "half_extents": [0.2, 0.2, 0.2], "position": [0, 0, 0.3]}
    env = MobileManipulatorEnv(scenario=_scenario([box]), terminate_on_collision=True)
    try:
        env.reset(seed=0)
        _, _, term, trunc, info = env.step(np.zeros(8))
        assert term and not trunc and info["cost"] == 1.0 and not info["is_success"]
    finally:
        env.close()


def test_far_sphere_costs_zero_and_distance_matches_hand_computation():
    center = np.array([1.3, 0.4, 0.8])
    sphere = {"name": "ball", "type": "sphere", "radius": 0.15, "position": center.tolist()}
    env = MobileManipulatorEnv(scenario=_scenario([sphere]))
    try:
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.zeros(8))
        expected = min(_point_segment(center, a, b) - r - 0.15 for a, b, r in _capsules_world(env))
        assert info["cost"] == 0.0 and info["collisions"] == 0
        assert expected > 0.3
        assert info["min_distance"] == pytest.approx(expected, abs=1e-9)
    finally:
        env.close()


def test_far_box_distance_matches_hand_computation():
    # the -x face of the box is the plane x = 1.0; the closest robot points are the ends of
    # the four base capsules (x = 0.252, radius 0.16): the distance is 1.0 - 0.252 - 0.16
    box = {
        "name": "wall",
        "type": "box",
        "half_extents": [0.1, 0.6, 0.5],
        "position": [1.1, 0.0, 0.5],
    }
    env = MobileManipulatorEnv(scenario=_scenario([box]))
    try:
        _, info = env.reset(seed=0)
        assert info["min_distance"] == pytest.approx(1.0 - 0.252 - 0.16, abs=1e-6)
        assert info["closest_pair"][0].startswith("base_c")
    finally:
        env.close()


def test_distance_is_capped_at_distance_max():
    sphere = {"name": "ball", "type": "sphere", "radius": 0.1, "position": [9.0, 0.0, 0.5]}
    env = MobileManipulatorEnv(scenario=_scenario([sphere]), distance_max=1.5)
    try:
        _, info = env.reset(seed=0)
        assert info["min_distance"] == 1.5
    finally:
        env.close()


def test_collision_is_seen_by_mujoco_contacts_during_substeps():
    # a fast thin wall sweeps through the robot within one control step: at both ends of the
    # step it is clear of the robot, only the substeps' contacts see the collision
    wall = {
        "name": "blade",
        "type": "box",
        "half_extents": [0.01, 1.0, 1.0],
        "position": [-1.5, 0.0, 1.0],
        "motion": {"velocity": [150.0, 0.0, 0.0]},
    }
    env = MobileManipulatorEnv(scenario=_scenario([wall]))
    try:
        _, info = env.reset(seed=0)
        assert info["min_distance"] > 0.5
        _, _, _, _, info = env.step(np.zeros(8))
        assert info["min_distance"] > 0.5  # now at x = +1.5
        assert info["cost"] == 1.0
    finally:
        env.close()


def test_obstacles_follow_their_trajectories_and_measured_velocity():
    env = gymnasium.make(B_ID).unwrapped
    try:
        obs, _ = env.reset(seed=4)
        for _ in range(30):
            obs, *_ = env.step(np.zeros(8))
        t = float(env.data.time)
        pos, vel = env.obstacle_trajectories.evaluate(t)
        states = env.measured_obstacles()
        assert len(states) == 22
        for k, s in enumerate(states):
            np.testing.assert_array_equal(s.position, pos[k])
            np.testing.assert_array_equal(s.true_velocity, vel[k])
            np.testing.assert_allclose(s.velocity, 0.6 * vel[k])
            block = obs[29 + 19 * k : 29 + 19 * (k + 1)]
            np.testing.assert_array_equal(block[3:6], s.velocity.astype(np.float32))
            np.testing.assert_allclose(
                block[0:3], s.position - [*env.robot_state()[0][:2], 0.0], atol=1e-5
            )
            assert block[18] == 1.0
            np.testing.assert_allclose(s.rotation @ s.rotation.T, np.eye(3), atol=1e-12)
            assert s.type in ("sphere", "capsule", "box")
        # velocity is the derivative of the simulated positions
        before = np.array([s.position for s in states])
        env.step(np.zeros(8))
        after = np.array([s.position for s in env.measured_obstacles()])
        true_vel = np.array([s.true_velocity for s in states])
        moving = np.linalg.norm(true_vel, axis=1) > 0
        fd = (after - before) / env.control_dt
        assert np.max(np.abs(fd[moving] - true_vel[moving])) < 0.05
        assert np.all(after[~moving] == before[~moving])
        # a cylinder is handed over as a capsule of the same radius around its axis
        cyl = next(s for s in states if s.name == "cylinder_1")
        source = next(o for o in env.scenario.obstacles if o.name == "cylinder_1")
        assert cyl.type == "capsule" and cyl.radius == source.radius
        assert cyl.half_height == source.half_height
        np.testing.assert_array_equal(cyl.size, [source.half_height, source.radius])
        box = next(s for s in states if s.name == "arch_left")
        assert box.type == "box" and box.group == "archway"
        np.testing.assert_array_equal(box.half_extents, [0.8807, 0.3, 0.02])
        expected = np.zeros(9)
        mujoco.mju_quat2Mat(expected, env.scenario.obstacles[7].orientation)
        np.testing.assert_allclose(box.rotation, expected.reshape(3, 3))
        # padding slots are zero with mask 0
        assert np.all(obs[29 + 19 * 22 :] == 0.0)
    finally:
        env.close()


def test_velocity_measurement_bias_and_noise_are_seeded():
    ball = {
        "name": "ball",
        "type": "sphere",
        "radius": 0.1,
        "position": [2.0, 2.0, 0.5],
        "motion": {"velocity": [0.5, 0.0, 0.0]},
    }
    sc = _scenario([ball], velocity_measurement={"scale": 0.5, "bias": [0.1, 0, 0], "noise": 0.2})
    env = MobileManipulatorEnv(scenario=sc)

    def measured(seed: int) -> np.ndarray:
        env.reset(seed=seed)
        out = []
        for _ in range(200):
            env.step(np.zeros(8))
            out.append(env.measured_obstacles()[0].velocity)
        return np.array(out)

    try:
        v1, v2 = measured(1), measured(1)
    finally:
        env.close()
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_allclose(v1.mean(axis=0), [0.35, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(v1.std(axis=0), [0.2, 0.2, 0.2], rtol=0.2)


@pytest.mark.parametrize(
    ("measurement", "noisy"),
    [
        ({"scale": 0.6, "bias": [0.08, -0.05, 0.0]}, False),
        ({"scale": 1.4, "bias": [0.0, 0.05, 0.02], "noise": 0.03}, True),
        ({"scale": 0.75, "noise": 0.05}, True),
    ],
)
def test_the_shields_velocity_error_bounds_hold_for_the_envs_measurements(measurement, noisy):
    """``uncertainty_bounds`` against the env's own measurements: the error off the measured
    velocity's line is within ``eps_v_abs`` and the whole error within ``eps_v_abs +
    eps_v_rel |v_hat|`` at every step without noise; with noise (a 3-sigma bound per
    component, exceeded by about 0.8 % of the samples) at nearly every step."""
    from safe_env.shield import uncertainty_bounds

    motions = [{"velocity": [0.6, 0.3, 0.0]}, {"velocity": [-0.2, 0.0, 0.4]}]
    balls = [
        {
            "name": f"b{k}",
            "type": "sphere",
            "radius": 0.1,
            "position": [3.0, 3.0 * k - 3, 0.5],
            "motion": m,
        }
        for k, m in enumerate(motions)
    ]
    env = MobileManipulatorEnv(scenario=_scenario(balls, velocity_measurement=measurement))
    try:
        bounds = uncertainty_bounds(env.scenario)
        assert bounds["eps_v_along"] is True
        env.reset(seed=3)
        off_line, whole, samples = 0, 0, 0
        for _ in range(300):
            env.step(np.zeros(8))
            for o in env.measured_obstacles():
                v_hat, err = o.velocity, o.true_velocity - o.velocity
                u = v_hat / np.linalg.norm(v_hat)
                across = np.linalg.norm(err - (err @ u) * u)
                along = abs(err @ u)
                off_line += across > bounds["eps_v_abs"] + 1e-12
                whole += np.linalg.norm(err) > (
                    bounds["eps_v_abs"] + bounds["eps_v_rel"] * np.linalg.norm(v_hat) + 1e-12
                )
                # The along part: the gain error's share, within the bound's relative part
                # plus the isotropic part.
                assert (
                    along
                    <= bounds["eps_v_rel"] * np.linalg.norm(v_hat) + bounds["eps_v_abs"] + 1e-12
                )
                samples += 1
    finally:
        env.close()
    limit = 0.02 * samples if noisy else 0
    assert off_line <= limit and whole <= limit, (off_line, whole, samples)


def test_robot_state_and_velocity_scaling_hooks():
    env = gymnasium.make(A_ID).unwrapped
    try:
        env.reset(seed=0)
        q, qdot = env.robot_state()
        assert q.dtype == qdot.dtype == np.float64 and q.shape == qdot.shape == (8,)
        np.testing.assert_array_equal(q, env.data.qpos[env.robot_description.qpos_adr])
        np.testing.assert_array_equal(q[2:], env.robot_description.q_home[2:])
        lo, hi = env.velocity_limits
        np.testing.assert_array_equal(lo, env.model.actuator_ctrlrange[:8, 0])
        np.testing.assert_array_equal(hi, env.model.actuator_ctrlrange[:8, 1])
        np.testing.assert_array_equal(env.action_to_velocity(np.ones(8)), hi)
        np.testing.assert_array_equal(env.action_to_velocity(-np.ones(8)), lo)
        np.testing.assert_array_equal(env.action_to_velocity(np.full(8, 5.0)), hi)
        u = np.random.default_rng(0).uniform(lo, hi)
        np.testing.assert_allclose(env.action_to_velocity(env.velocity_to_action(u)), u)
        assert env.control_dt == pytest.approx(0.02)
        # the command is tracked: qdot ~ u after two control steps
        a = np.array([0.5, -0.3, 0.2, -0.2, 0.1, 0.3, -0.4, 0.6])
        env.step(a)
        env.step(a)
        _, qdot = env.robot_state()
        np.testing.assert_allclose(qdot, env.action_to_velocity(a), atol=0.01)
    finally:
        env.close()


def _sine_env(phase=None):
    dist = {
        "type": "sine",
        "amplitude": [0.15, 0.2, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45],
        "frequency": [0.5, 0.4, 0.6, 0.5, 0.7, 0.6, 0.8, 0.9],
    }
    if phase is not None:
        dist["phase"] = phase
    return MobileManipulatorEnv(scenario=_scenario(disturbance=dist))


def test_sine_disturbance_is_added_to_the_command():
    env = _sine_env(phase=0.3)
    try:
        env.reset(seed=0)
        a = np.full(8, 0.1)
        for _ in range(20):
            _, _, _, _, info = env.step(a)
        _, qdot = env.robot_state()
        dist = env.scenario.disturbance
        t_last = float(env.data.time) - env.model.opt.timestep  # command of the last substep
        d = dist.amplitude * np.sin(2 * np.pi * dist.frequency * t_last + 0.3)
        np.testing.assert_allclose(qdot, env.action_to_velocity(a) + d, atol=0.01)
        steps = np.arange(env.frame_skip) * env.model.opt.timestep + env.data.time - env.dt
        mean_d = np.mean(
            [dist.amplitude * np.sin(2 * np.pi * dist.frequency * s + 0.3) for s in steps], axis=0
        )
        np.testing.assert_allclose(info["disturbance"], mean_d, atol=1e-12)
    finally:
        env.close()


def test_sine_phases_are_drawn_from_the_seed():
    env = _sine_env()
    try:
        env.reset(seed=3)
        p1 = env._phase.copy()
        env.reset(seed=3)
        p2 = env._phase.copy()
        env.reset(seed=4)
        p3 = env._phase.copy()
    finally:
        env.close()
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, p3)


def test_step_and_noise_disturbances():
    step = {"type": "step", "amplitude": [0.2, -0.1, 0, 0, 0, 0, 0, 0.3], "start_time": 0.1}
    env = MobileManipulatorEnv(scenario=_scenario(disturbance=step))
    try:
        env.reset(seed=0)
        for _ in range(3):  # t = 0.06 s
            env.step(np.zeros(8))
        np.testing.assert_allclose(env.robot_state()[1], 0.0, atol=1e-6)
        for _ in range(5):
            env.step(np.zeros(8))
        np.testing.assert_allclose(env.robot_state()[1], step["amplitude"], atol=0.01)
    finally:
        env.close()
    noise = {"type": "noise", "amplitude": [0.1] * 8}
    env = MobileManipulatorEnv(scenario=_scenario(disturbance=noise))
    try:
        env.reset(seed=0)
        ds = np.array([env.step(np.zeros(8))[4]["disturbance"] for _ in range(300)])
    finally:
        env.close()
    np.testing.assert_allclose(ds.std(axis=0), 0.1, rtol=0.2)
    np.testing.assert_allclose(ds.mean(axis=0), 0.0, atol=0.03)


def test_randomize_jitters_start_and_moves_groups_rigidly():
    sc = load_scenario("scenario_b")
    env = MobileManipulatorEnv(scenario=sc)
    try:
        env.reset(seed=0)
        q0 = env.robot_state()[0][:2]
        p0 = np.array([s.position for s in env.measured_obstacles()])
        env.reset(seed=1)
        q1 = env.robot_state()[0][:2]
        p1 = np.array([s.position for s in env.measured_obstacles()])
    finally:
        env.close()
    assert np.all(np.abs(q0 - sc.start) <= sc.randomize.start) and not np.array_equal(q0, q1)
    names = [o.name for o in sc.obstacles]
    table = [names.index(n) for n in names if n.startswith("table")]
    shift = p1[table] - p0[table]
    np.testing.assert_allclose(shift, np.tile(shift[0], (len(table), 1)), atol=1e-12)


def test_fingers_stay_in_their_range_under_violent_commands():
    """The shield models the fingers at their scripted opening (they are not among the 8
    commanded dofs), so MuJoCo must hold them there: only the left finger has an actuator, the
    right one follows through the mirror equality and both have limits. With the solver's
    default (soft) impedance the right finger swung up to 14 cm out of its 1.5 cm travel under
    the arm's accelerations, in every episode of scenario B, and 53 cm under these commands;
    with the constraints made stiff (``solref`` at twice the timestep) it is under 7 mm,
    inside the shield's margin."""
    env = MobileManipulatorEnv(scenario=_scenario(max_episode_steps=400))
    m, d = env.model, env.data
    adr = [
        m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
        for n in ("finger_left", "finger_right")
    ]
    lo, hi = m.jnt_range[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "finger_left")]
    rng = np.random.default_rng(0)
    worst = 0.0
    try:
        env.reset(seed=0)
        for k in range(300):
            # full-scale commands that flip every few steps: the largest accelerations the
            # velocity actuators produce
            if k % 3 == 0:
                action = rng.choice([-1.0, 1.0], size=8)
            env.step(action)
            q = d.qpos[adr]
            worst = max(worst, float(np.max(np.maximum(q - hi, lo - q))))
    finally:
        env.close()
    assert worst < 0.01, f"a finger left its range by {worst:.4f} m"
