"""The native filter binding: parity of its kinematics and distances with MuJoCo, the Filter /
FilterBatch / DisturbanceObserver API, error mapping, pickling."""

from __future__ import annotations

import pickle

import mujoco
import numpy as np
import pytest

import safe_env  # noqa: F401
from safe_env import _rdcbf, geometry
from safe_env.errors import InvalidInputError, ParameterError, RdcbfError
from safe_env.filter import make_filter, make_params, robot_model


def _set_q(env, q):
    d = env.data
    d.qpos[env.robot_description.qpos_adr] = q
    mujoco.mj_kinematics(env.model, d)


def test_rust_fk_equals_mujoco_body_poses(env):
    desc = env.robot_description
    model = robot_model(desc)
    rng = np.random.default_rng(1)
    lo = np.where(np.isfinite(desc.position_lower), desc.position_lower, -3.0)
    hi = np.where(np.isfinite(desc.position_upper), desc.position_upper, 3.0)
    worst_pos = worst_quat = 0.0
    for _ in range(1000):
        q = rng.uniform(lo, hi)
        _set_q(env, q)
        pos, quat = model.forward(q)
        for i, b in enumerate(desc.bodies):
            worst_pos = max(worst_pos, np.abs(pos[i] - env.data.xpos[b.body_id]).max())
            mq = env.data.xquat[b.body_id]
            worst_quat = max(
                worst_quat, min(np.abs(quat[i] - mq).max(), np.abs(quat[i] + mq).max())
            )
    assert worst_pos < 1e-9 and worst_quat < 1e-9, (worst_pos, worst_quat)


def test_rust_distances_equal_mj_geom_distance(env):
    desc = env.robot_description
    model = robot_model(desc)
    m, d = env.model, env.data
    spheres = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
    spheres = [g for g in spheres if m.geom_contype[g] or m.geom_conaffinity[g]]
    assert spheres, "scenario A has sphere obstacles"
    rng = np.random.default_rng(2)
    worst, n = 0.0, 0
    for _ in range(200):
        q = rng.uniform(-3.0, 3.0, 8)
        q[:2] = rng.uniform(-0.5, 0.5, 2)
        _set_q(env, q)
        segs = model.capsule_segments(q)
        radii = model.capsule_radii
        for i, c in enumerate(desc.capsules):
            # capsule-sphere: the obstacle spheres
            for g in spheres:
                fromto = np.zeros(6)
                ref = mujoco.mj_geomDistance(m, d, c.geom_id, g, 10.0, fromto)
                d2, _ = geometry.point_segment(d.geom_xpos[g], segs[i, 0], segs[i, 1])
                ours = np.sqrt(d2) - radii[i] - m.geom_size[g, 0]
                worst, n = max(worst, abs(ours - ref)), n + 1
            # capsule-capsule: the robot's own capsules (self-collision distances)
            for k in range(i + 1, len(desc.capsules)):
                ref = mujoco.mj_geomDistance(m, d, c.geom_id, desc.capsules[k].geom_id, 10.0, None)
                d2, _, _ = geometry.segment_segment(segs[i, 0], segs[i, 1], segs[k, 0], segs[k, 1])
                if d2 == 0.0:
                    continue  # overlapping capsules: MuJoCo reports a penetration depth instead
                ours = np.sqrt(d2) - radii[i] - radii[k]
                worst, n = max(worst, abs(ours - ref)), n + 1
    assert n > 10_000
    assert worst < 1e-6, worst


@pytest.fixture()
def filt(env):
    return make_filter(env.robot_description, make_params("rdcbf"))


def test_filter_step_far_and_near(env, filt):
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[1] = 0.8
    far = [_rdcbf.Obstacle.sphere([0.0, 9.0, 0.8], 0.2)]
    u, report = filt.step(q, qdot, u_nom, 0.02, far)
    assert np.array_equal(u, u_nom) and not report.intervened and report.status == "solved"
    near = [_rdcbf.Obstacle.sphere([q[0], q[1] + 0.9, 0.5], 0.2, velocity=[0.0, -0.4, 0.0])]
    u, report = filt.step(q, qdot, u_nom, 0.02, near)
    assert report.intervened and u[1] < 0.8
    a, b, tags = filt.last_constraints()
    assert a.shape == (report.n_constraints, 8) and len(tags) == report.n_constraints
    assert np.all(a @ u >= b - 1e-6)
    assert report.to_dict()["n_active"] == report.n_active


def test_filter_accepts_float32_and_lists(filt, env):
    q, qdot = env.robot_state()
    u32, _ = filt.step(q.astype(np.float32), list(qdot), np.zeros(8, np.float32), 0.02)
    assert u32.dtype == np.float64 and u32.shape == (8,)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"q": np.zeros(7)}, "q"),
        ({"qdot": np.full(8, np.nan)}, "qdot"),
        ({"u_nom": np.full(8, np.inf)}, "u_nom"),
        ({"dt": 0.0}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"obstacles": [1, 2]}, "obstacles"),
    ],
)
def test_filter_errors_name_the_argument(filt, kwargs, name):
    args = {"q": np.zeros(8), "qdot": np.zeros(8), "u_nom": np.zeros(8), "dt": 0.02}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=f"`{name}`"):
        filt.step(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"q": np.zeros(7)}, "q"),
        ({"u_nom": np.full(8, np.inf)}, "u_nom"),
        ({"dt": -0.02}, "dt"),
        ({"obstacles": [1, 2]}, "obstacles"),
    ],
)
def test_explain_escapes_errors_name_the_argument(filt, kwargs, name):
    args = {"q": np.zeros(8), "u_nom": np.zeros(8), "dt": 0.02}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=f"`{name}`"):
        filt.explain_escapes(**args)


def test_huge_inputs_never_panic(filt):
    # Finite but absurd inputs give an answer or a typed error, never a PanicException.
    for scale in (1e-300, 1e150, 1e300):
        q = np.full(8, scale)
        try:
            u, _ = filt.step(q, q, q, 0.02, [_rdcbf.Obstacle.sphere([scale] * 3, 1.0)])
            assert np.all(np.isfinite(u))
        except RdcbfError:
            pass


def test_parameters_and_obstacles_are_validated():
    with pytest.raises(ParameterError, match="alpha > \\(gamma \\+ mu\\) / 2"):
        _rdcbf.FilterParams(alpha=22.0).validate()
    with pytest.raises(InvalidInputError, match="variant"):
        _rdcbf.FilterParams(variant="mpc")
    with pytest.raises(InvalidInputError, match="`gamma` must be a number"):
        _rdcbf.FilterParams(gamma="fast")
    with pytest.raises(InvalidInputError, match="radius"):
        _rdcbf.Obstacle.sphere([0, 0, 0], -1.0)
    with pytest.raises(InvalidInputError, match="rotation"):
        _rdcbf.Obstacle.cuboid([0, 0, 0], 2 * np.eye(3), [1, 1, 1])
    with pytest.raises(InvalidInputError, match="velocity"):
        _rdcbf.Obstacle.sphere([0, 0, 0], 1.0, velocity=[np.nan, 0, 0])


def test_configurations_pickle(env, filt):
    p = _rdcbf.FilterParams(variant="r2cbf", gamma=2.5)
    assert pickle.loads(pickle.dumps(p)) == p
    model = robot_model(env.robot_description)
    clone = pickle.loads(pickle.dumps(model))
    q = np.linspace(-1, 1, 8)
    assert np.array_equal(clone.capsule_segments(q), model.capsule_segments(q))
    for o in (
        _rdcbf.Obstacle.sphere([1, 2, 3], 0.2, [0.1, 0, 0], safe_distance=0.05),
        _rdcbf.Obstacle.capsule([0, 0, 0], [0, 0, 1], 0.1),
        _rdcbf.Obstacle.cuboid([0, 0, 0.5], np.eye(3), [0.4, 0.2, 0.05], exact=True),
        _rdcbf.Obstacle.plate([0, 0, 1], [[1, 0, 0], [0, 1, 0]], [0.5, 0.3]),
    ):
        c = pickle.loads(pickle.dumps(o))
        assert (c.kind, c.bounding_sphere, c.velocity, c.safe_distance) == (
            o.kind,
            o.bounding_sphere,
            o.velocity,
            o.safe_distance,
        )
    f2 = pickle.loads(pickle.dumps(filt))
    args = (
        np.zeros(8),
        np.zeros(8),
        np.full(8, 0.3),
        0.02,
        [_rdcbf.Obstacle.sphere([0.8, 0, 0.5], 0.2)],
    )
    assert np.array_equal(f2.step(*args)[0], filt.copy().step(*args)[0])
    assert f2.params == filt.params and f2.self_pairs == filt.self_pairs


def test_batch_step_equals_individual_steps(env, filt):
    rng = np.random.default_rng(3)
    n = 4
    obstacles = [
        [_rdcbf.Obstacle.sphere(rng.uniform(-1, 1, 3) + np.array([0, 0, 0.7]), 0.2)]
        for _ in range(n)
    ]
    singles = [filt.copy() for _ in range(n)]
    for f, o in zip(singles, obstacles, strict=True):
        f.set_obstacles(o)
    batch = _rdcbf.FilterBatch(singles)
    assert len(batch) == n
    q = np.tile(env.robot_state()[0], (n, 1))
    for _ in range(3):
        u_nom = rng.uniform(-1, 1, (n, 8))
        u, reports = batch.step(q, np.zeros((n, 8)), u_nom, 0.02)
        for i, f in enumerate(singles):
            ui, ri = f.step(q[i], np.zeros(8), u_nom[i], 0.02)
            assert np.array_equal(u[i], ui) and reports[i].status == ri.status
        q = q + 0.02 * u
    with pytest.raises(InvalidInputError, match="`q`"):
        batch.step(np.zeros((3, 8)), np.zeros((n, 8)), np.zeros((n, 8)), 0.02)


def test_observer_tracks_a_constant_disturbance():
    obs = _rdcbf.DisturbanceObserver(50.0)
    d = np.linspace(-0.3, 0.4, 8)
    x = np.zeros(8)
    u = np.full(8, 0.1)
    for _ in range(50):
        x_next = x + 0.02 * (u + d)
        est = obs.update(x, u, x_next, 0.02)
        x = x_next
    assert np.allclose(est, d, atol=1e-9) and np.allclose(obs.estimate, d, atol=1e-9)
    obs.reset()
    assert np.all(obs.estimate == 0)
    with pytest.raises(InvalidInputError, match="alpha"):
        _rdcbf.DisturbanceObserver(-1.0)


def test_model_rejects_bad_specs(env):
    bodies, capsules = robot_model(env.robot_description).to_spec()
    bad = [dict(b) for b in bodies]
    bad[1] = {**bad[1], "parent": 5}
    with pytest.raises(RdcbfError, match="parent"):
        _rdcbf.RobotModel(bad, capsules)
    with pytest.raises(InvalidInputError, match=r"bodies\[0\] is missing the key `pos`"):
        _rdcbf.RobotModel([{k: v for k, v in bodies[0].items() if k != "pos"}], [])


def test_update_obstacles_equals_rebuilding_them(env, filt):
    states = env.measured_obstacles()
    from safe_env.filter import obstacles_from_states

    moved = filt.copy()
    moved.set_obstacles(obstacles_from_states(states))
    pos, vel = env.measured_obstacle_arrays()
    shift = np.array([0.3, -0.2, 0.1])
    moved.update_obstacles(pos + shift, 2.0 * vel)
    rebuilt = [
        type(s)(**{**s.__dict__, "position": s.position + shift, "velocity": 2.0 * s.velocity})
        for s in states
    ]
    q, qdot = env.robot_state()
    u_nom = np.full(8, 0.5)
    a = moved.step(q, qdot, u_nom, 0.02)[0]
    b = filt.copy().step(q, qdot, u_nom, 0.02, obstacles_from_states(rebuilt))[0]
    assert np.allclose(a, b, atol=1e-12)
    with pytest.raises(InvalidInputError, match="`positions` has shape"):
        moved.update_obstacles(pos[:-1], vel[:-1])
    with pytest.raises(InvalidInputError, match="position"):
        moved.update_obstacles(np.full_like(pos, np.nan), vel)
