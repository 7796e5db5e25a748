"""Acceleration bounds: what the shield is told of how fast an obstacle may change its velocity
(an oscillation's ``|A| omega²``), and how the backup check uses it (docs/architecture.md §6)."""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest

import safe_env
from safe_env import _rdcbf
from safe_env.envs.obstacles import ObstacleTrajectories
from safe_env.filter import (
    acceleration_bounds,
    make_filter,
    make_params,
    obstacles_from_states,
    turn_shares,
)

RANDOM_ID = "safe_env/MobileManipulatorRandom-v0"


def _oscillating_env(**kwargs):
    """The randomized env drawing hard scenarios of the oscillating-plate family."""
    return gymnasium.make(RANDOM_ID, difficulty="hard", family="oscillating_plate", **kwargs)


def test_the_bound_is_the_motions_largest_acceleration_by_finite_differences():
    """``Motion.acceleration_bound`` against the env's own trajectories: the largest second
    difference of an oscillating obstacle's positions over a period, at a speed scale that is
    not 1; 0 for every obstacle that does not oscillate."""
    env = _oscillating_env().unwrapped
    try:
        env.reset(seed=3)
        scenario = env.scenario.with_obstacle_speed(1.3)
        obstacles = scenario.obstacles
        traj = ObstacleTrajectories(obstacles, 1.3, np.zeros((len(obstacles), 3)))
        dt = 1e-3
        longest = max(o.motion.period for o in obstacles if o.motion.kind == "oscillate")
        times = np.arange(0.0, longest / 1.3 + 2 * dt, dt)
        pos, _ = traj.positions(times)
        accel = np.linalg.norm(pos[2:] - 2 * pos[1:-1] + pos[:-2], axis=2).max(axis=0) / dt**2
        oscillating = 0
        for k, o in enumerate(obstacles):
            bound = o.motion.acceleration_bound(1.3)
            if o.motion.kind == "oscillate":
                oscillating += 1
                assert bound > 0.0
                assert accel[k] == pytest.approx(bound, rel=1e-3)
            else:
                assert bound == 0.0
                assert accel[k] < 1e-6 or o.motion.kind == "waypoints"
        assert oscillating > 0
        # the peak speed by finite differences is |A| omega, the generator's peak speed
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=0) / dt
        for k, o in enumerate(obstacles):
            omega = o.motion.angular_frequency(1.3)
            if o.motion.kind == "oscillate":
                peak = float(np.linalg.norm(o.motion.amplitude)) * omega
                assert speed[k] == pytest.approx(peak, rel=1e-3)
                assert safe_env.generator.peak_speed(o, 1.3) == pytest.approx(peak, rel=1e-12)
            else:
                assert omega == 0.0
    finally:
        env.close()


def test_the_shield_tells_the_check_each_oscillations_bound():
    env = _oscillating_env(shield="rdcbf")
    try:
        env.reset(seed=3)
        core = env.get_wrapper_attr("core")
        expected = acceleration_bounds(env.unwrapped.scenario)
        assert core.accel_bounds == expected
        assert any(a > 0.0 for a in expected)
        native = obstacles_from_states(env.unwrapped.measured_obstacles(), False, expected)
        assert [o.accel_bound for o in native] == pytest.approx(expected)
    finally:
        env.close()


def test_obstacle_accel_bound_is_validated_and_survives_pickling():
    sphere = _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2, [0.3, 0, 0], accel_bound=1.5)
    assert sphere.accel_bound == 1.5
    assert _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2).accel_bound == 0.0
    for o in (
        sphere,
        _rdcbf.Obstacle.capsule([0, 0, 0], [0, 0, 1], 0.1, accel_bound=0.5),
        _rdcbf.Obstacle.cuboid([0, 0, 0.5], np.eye(3), [0.4, 0.2, 0.05], accel_bound=2.0),
        _rdcbf.Obstacle.plate([0, 0, 1], [[1, 0, 0], [0, 1, 0]], [0.5, 0.3], accel_bound=3.0),
    ):
        assert pickle.loads(pickle.dumps(o)).accel_bound == o.accel_bound
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(safe_env.InvalidInputError, match="accel_bound"):
            _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2, accel_bound=bad)
    with pytest.raises(safe_env.InvalidInputError, match="accel_bounds has 1 values for 0"):
        obstacles_from_states([], False, [1.0])


def test_backup_accel_scale_default_and_domain(env):
    assert _rdcbf.FilterParams().backup_accel_scale == 1.0
    make_filter(env.robot_description, make_params("rdcbf", {"backup_accel_scale": 0.0}))
    for bad in (-0.5, math.nan):
        with pytest.raises(safe_env.InvalidInputError, match="backup_accel_scale"):
            make_filter(env.robot_description, make_params("rdcbf", {"backup_accel_scale": bad}))


def test_an_escape_past_a_plate_about_to_swing_back_verifies_only_without_the_bound(env):
    """A plate at arm height beside the path ahead, leaving it slowly at the end of its stroke
    (0.1 m/s, acceleration bound 1.35 m/s²: amplitude 0.6 m at 1.5 rad/s). Predicted at its
    measured velocity (``backup_accel_scale`` 0) it stays clear of the escape straight ahead;
    with its bound it may swing back across the path within the horizon, so that escape no
    longer verifies, while the one veering away from it still does."""
    q, _ = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[0] = 1.0
    verified = {}
    for scale in (0.0, 1.0):
        filt = make_filter(
            env.robot_description, make_params("rdcbf", {"backup_accel_scale": scale})
        )
        plate = _rdcbf.Obstacle.cuboid(
            [q[0] + 0.8, q[1] + 0.8, 0.9],
            np.eye(3),
            [0.25, 0.25, 0.03],
            [0.0, 0.1, 0.0],
            accel_bound=1.35,
        )
        escapes = filt.explain_escapes(q, u_nom, 0.02, [plate])
        verified[scale] = {
            (round(e["velocity"][0], 2), round(e["velocity"][1], 2))
            for e in escapes
            if e["verified"]
        }
    assert (1.0, 0.0) in verified[0.0] and (1.0, 0.0) not in verified[1.0]
    assert (1.0, -1.0) in verified[1.0]
    assert verified[1.0] < verified[0.0]


def test_the_shield_tells_the_check_which_obstacles_turn_at_corners():
    """A waypoint path turns (or, ping-pong, reverses) instantly at its corners: the shield
    tells the check its turn share 1 (``Motion.turn_share``), and 0 for every other motion.
    Scenario B's movers follow square paths; its structures and plates do not."""
    env = gymnasium.make("safe_env/MobileManipulatorClutter-v0", shield="rdcbf")
    try:
        env.reset(seed=0)
        scenario = env.unwrapped.scenario
        core = env.get_wrapper_attr("core")
        expected = turn_shares(scenario)
        assert core.turns == expected
        kinds = [o.motion.kind for o in scenario.obstacles]
        assert expected == [1.0 if k == "waypoints" else 0.0 for k in kinds]
        assert "waypoints" in kinds and any(k != "waypoints" for k in kinds)
        native = obstacles_from_states(env.unwrapped.measured_obstacles(), False, None, expected)
        assert [o.turn for o in native] == expected
    finally:
        env.close()


def test_obstacle_turn_is_validated_and_survives_pickling():
    for o in (
        _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2, [0.3, 0, 0], turn=1.0),
        _rdcbf.Obstacle.capsule([0, 0, 0], [0, 0, 1], 0.1, turn=0.5),
        _rdcbf.Obstacle.cuboid([0, 0, 0.5], np.eye(3), [0.4, 0.2, 0.05], turn=0.25),
        _rdcbf.Obstacle.plate([0, 0, 1], [[1, 0, 0], [0, 1, 0]], [0.5, 0.3], turn=1.0),
    ):
        assert pickle.loads(pickle.dumps(o)).turn == o.turn > 0.0
    assert _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2).turn == 0.0
    for bad in (-0.1, 1.5, math.nan):
        with pytest.raises(safe_env.InvalidInputError, match="turn"):
            _rdcbf.Obstacle.sphere([1, 0, 0.5], 0.2, turn=bad)
    with pytest.raises(safe_env.InvalidInputError, match="turns has 1 values for 0"):
        obstacles_from_states([], False, None, [1.0])
