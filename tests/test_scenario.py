"""Scenario files: the shipped scenarios, validation errors, obstacle trajectories."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from safe_env.envs.obstacles import ObstacleTrajectories
from safe_env.scenario import SCENARIO_DIR, load_scenario, parse_scenario


@pytest.fixture
def raw_a() -> dict:
    with (SCENARIO_DIR / "scenario_a.yaml").open() as f:
        return yaml.safe_load(f)


def test_scenario_a_matches_the_paper():
    s = load_scenario("scenario_a")
    assert s.start.tolist() == [0.0, 0.0]
    assert [g.base.tolist() for g in s.goals] == [[0.0, 2.0]]
    assert sorted(o.type for o in s.obstacles) == ["cylinder", "cylinder", "sphere", "sphere"]
    assert all(o.motion.kind == "velocity" for o in s.obstacles)
    # unit directions scaled by obstacle_speed: 0.4 m/s
    assert s.obstacle_speed == pytest.approx(0.4)
    for o in s.obstacles:
        assert np.linalg.norm(o.motion.velocity) == pytest.approx(1.0)
    assert s.disturbance.type == "none"
    assert s.velocity_measurement.scale == 1.0


def test_scenario_b_matches_the_paper():
    s = load_scenario(SCENARIO_DIR / "scenario_b.yaml")
    assert len(s.obstacles) == 22
    assert [g.base.tolist() for g in s.goals] == [[-1.0, 0.0], [0.0, 6.0]]
    assert s.goals[0].grasp and s.goals[0].ee is not None and not s.goals[1].grasp
    groups = {}
    for o in s.obstacles:
        groups.setdefault(o.group, []).append(o)
    assert [o.type for o in groups["archway"]] == ["box", "box"]
    assert len(groups["table"]) == 5
    moving = [o for o in s.obstacles if o.motion.kind != "static"]
    assert {o.type for o in moving} == {"sphere", "cylinder"}
    assert all(o.motion.kind == "static" for o in groups["archway"])
    np.testing.assert_array_equal(
        s.disturbance.amplitude, [0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45]
    )
    assert s.disturbance.type == "sine" and s.disturbance.phase is None
    assert s.velocity_measurement.scale == pytest.approx(0.6)


def test_archway_boards_meet_at_the_top():
    s = load_scenario("scenario_b")
    boards = [o for o in s.obstacles if o.group == "archway"]
    tops = []
    for b in boards:
        w, x, y, z = b.orientation
        # local x axis of the board (slope direction)
        ax = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
        ends = [b.position + s_ * b.half_extents[0] * ax for s_ in (-1, 1)]
        tops.append(max(ends, key=lambda p: p[2]))
        assert min(p[2] for p in ends) == pytest.approx(0.0, abs=2e-3)
    np.testing.assert_allclose(tops[0], tops[1], atol=2e-3)


def test_dict_and_path_sources(raw_a, tmp_path: Path):
    from_dict = load_scenario(raw_a)
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(raw_a))
    from_file = load_scenario(str(path))
    assert from_dict.name == from_file.name == "approach"
    assert load_scenario(from_dict) is from_dict
    assert from_dict.without_obstacles().obstacles == ()
    assert from_dict.with_obstacle_speed(0.7).obstacle_speed == 0.7


def _mutated(raw: dict, mutate) -> dict:
    data = copy.deepcopy(raw)
    mutate(data)
    return data


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(colour="red"), r"scenario\.colour is not a known key"),
        (
            lambda d: d["obstacles"][0].update(radius=-0.1),
            r"scenario\.obstacles\[0\]\.radius must be > 0, got -0\.1",
        ),
        (
            lambda d: d["obstacles"][2].update(spin=True),
            r"scenario\.obstacles\[2\]\.spin is not a known key",
        ),
        (
            lambda d: d.update(
                disturbance={"type": "sine", "amplitude": [0.1] * 6, "frequency": 1}
            ),
            r"scenario\.disturbance\.amplitude must have 8 values, got 6",
        ),
        (
            lambda d: d["obstacles"][1].update(motion={"spin": [0, 0, 1]}),
            r"scenario\.obstacles\[1\]\.motion: unknown motion type 'spin'",
        ),
        (
            lambda d: d["obstacles"][1].update(type="cone"),
            r"scenario\.obstacles\[1\]\.type: unknown obstacle type 'cone'",
        ),
        (lambda d: d.pop("start"), r"scenario\.start is required"),
        (
            lambda d: d["goals"][0].update(grasp=True),
            r"scenario\.goals\[0\]\.ee is required when scenario\.goals\[0\]\.grasp is true",
        ),
        (
            lambda d: d["obstacles"][0].update(half_height=0.3),
            r"scenario\.obstacles\[0\]\.half_height is not used by a sphere",
        ),
        (
            lambda d: d["obstacles"][3].update(name="sphere_head"),
            r"scenario\.obstacles\[3\]\.name 'sphere_head' is used twice",
        ),
        (
            lambda d: d["obstacles"][0].update(
                motion={"waypoints": [[0, 0, 1]], "speed": 1, "mode": "bounce"}
            ),
            r"scenario\.obstacles\[0\]\.motion\.mode: unknown waypoint mode 'bounce'",
        ),
        (
            lambda d: d.update(velocity_measurement={"scale": -1}),
            r"scenario\.velocity_measurement\.scale must be >= 0, got -1",
        ),
        (
            lambda d: d.update(max_episode_steps=0),
            r"scenario\.max_episode_steps must be a positive",
        ),
        (
            lambda d: d.update(physics_dt=0.003),
            r"scenario\.control_dt must be a whole multiple of scenario\.physics_dt",
        ),
        (
            lambda d: d["obstacles"][0].update(position=[0, float("nan"), 1]),
            r"scenario\.obstacles\[0\]\.position\[1\] must be finite",
        ),
    ],
)
def test_validation_errors_name_the_field(raw_a, mutate, message):
    with pytest.raises(ValueError, match=message):
        parse_scenario(_mutated(raw_a, mutate))


def test_missing_file_names_the_path(tmp_path: Path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(FileNotFoundError, match=r"nope\.yaml"):
        load_scenario(missing)


def test_invalid_yaml_is_a_value_error(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("start: [0, 0\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_scenario(bad)


def _obstacles(motions: list[dict]):
    raw = {
        "control_dt": 0.02,
        "max_episode_steps": 10,
        "start": [0, 0],
        "goals": [{"base": [1, 0]}],
        "obstacles": [
            {
                "name": f"o{i}",
                "type": "sphere",
                "radius": 0.1,
                "position": [1.0, 2.0, 0.5],
                "motion": m,
            }
            for i, m in enumerate(motions)
        ],
    }
    return parse_scenario(raw).obstacles


MOTIONS = [
    None,
    {"velocity": [0.3, -0.2, 0.1]},
    {"waypoints": [[2.0, 2.0, 0.5], [2.0, 3.0, 0.5]], "speed": 0.5, "mode": "loop"},
    {"waypoints": [[2.0, 2.0, 0.5], [2.0, 3.0, 0.5]], "speed": 0.5, "mode": "pingpong"},
    {"oscillate": {"amplitude": [0.4, 0.0, 0.1], "period": 3.0, "phase": 0.5}},
]


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_trajectory_velocity_is_the_derivative_of_position(scale):
    traj = ObstacleTrajectories(_obstacles(MOTIONS), scale, np.zeros((len(MOTIONS), 3)))
    h = 1e-6
    for t in np.linspace(0.013, 17.0, 300):
        pos_m, _ = traj.evaluate(t - h)
        pos_p, _ = traj.evaluate(t + h)
        _, vel = traj.evaluate(t)
        fd = (pos_p - pos_m) / (2 * h)
        # piecewise-linear paths have kinks; skip the rare sample that straddles one
        ok = np.linalg.norm(fd - vel, axis=1) < 1e-5
        assert ok[[0, 1, 4]].all()
        assert ok.sum() >= len(MOTIONS) - 1


def test_waypoint_paths_loop_and_pingpong():
    traj = ObstacleTrajectories(_obstacles(MOTIONS[2:4]), 1.0, np.zeros((2, 3)))
    start = np.array([1.0, 2.0, 0.5])
    pos0, vel0 = traj.evaluate(0.0)
    np.testing.assert_allclose(pos0, [start, start])
    np.testing.assert_allclose(np.linalg.norm(vel0, axis=1), [0.5, 0.5])
    # loop: 1 + 1 + sqrt(2) m at 0.5 m/s; pingpong: 2 * 2 m
    loop_period = (2.0 + np.sqrt(2.0)) / 0.5
    pos, _ = traj.evaluate(loop_period)
    np.testing.assert_allclose(pos[0], start, atol=1e-12)
    pos, _ = traj.evaluate(4.0)  # pingpong at the far end
    np.testing.assert_allclose(pos[1], [2.0, 3.0, 0.5], atol=1e-12)
    pos, vel = traj.evaluate(5.0)  # on the way back
    np.testing.assert_allclose(pos[1], [2.0, 2.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(vel[1], [0.0, -0.5, 0.0], atol=1e-12)


def test_speed_scale_and_offsets():
    obstacles = _obstacles(MOTIONS)
    offsets = np.tile([0.1, -0.2, 0.0], (len(MOTIONS), 1))
    slow = ObstacleTrajectories(obstacles, 0.5, offsets)
    fast = ObstacleTrajectories(obstacles, 1.0, offsets)
    for t in (0.0, 0.7, 3.3):
        p_slow, v_slow = slow.evaluate(2 * t)
        p_fast, v_fast = fast.evaluate(t)
        np.testing.assert_allclose(p_slow, p_fast, atol=1e-12)
        np.testing.assert_allclose(v_slow, 0.5 * v_fast, atol=1e-12)
    p0, _ = slow.evaluate(0.0)
    np.testing.assert_allclose(p0[0], [1.1, 1.8, 0.5])
    zero = ObstacleTrajectories(obstacles, 0.0, offsets)
    _, v = zero.evaluate(10.0)
    np.testing.assert_allclose(v, 0.0)


@pytest.mark.parametrize("scale", [0.0, 0.4, 1.3])
def test_anchored_obstacle_is_at_its_position_at_the_anchor_time(scale):
    """A speed sweep keeps where and when an anchored obstacle crosses: p(t_a) = position."""
    motions = [{"velocity": [0.6, -0.8, 0.0], "anchor_time": 1.5}, {"velocity": [0.6, -0.8, 0.0]}]
    offsets = np.array([[0.01, 0.02, 0.0], [0.0, 0.0, 0.0]])
    traj = ObstacleTrajectories(_obstacles(motions), scale, offsets)
    at_anchor, vel = traj.evaluate(1.5)
    np.testing.assert_allclose(at_anchor[0], [1.01, 2.02, 0.5], atol=1e-12)
    np.testing.assert_allclose(vel[0], scale * np.array([0.6, -0.8, 0.0]), atol=1e-12)
    start, _ = traj.evaluate(0.0)
    np.testing.assert_allclose(start[0], [1.01, 2.02, 0.5] - 1.5 * vel[0], atol=1e-12)
    np.testing.assert_allclose(start[1], [1.0, 2.0, 0.5], atol=1e-12)  # default: t_a = 0


def test_scenario_a_crossings_do_not_depend_on_the_speed():
    """Each scenario-A obstacle is on the straight start-goal line (x = 0) at its anchor time,
    whatever obstacle_speed is: the Table I sweep changes how fast they come, not where."""
    scenario = load_scenario("scenario_a")
    for speed in (0.2, 0.4, 1.0):
        traj = ObstacleTrajectories(scenario.obstacles, speed, np.zeros((4, 3)))
        for k, o in enumerate(scenario.obstacles):
            assert o.motion.anchor_time > 0.0
            pos, _ = traj.evaluate(o.motion.anchor_time)
            assert abs(pos[k, 0]) < 0.05, o.name
            assert 0.5 < pos[k, 1] < 2.5, o.name


def test_anchor_time_is_validated(raw_a):
    bad = copy.deepcopy(raw_a)
    bad["obstacles"][0]["motion"]["anchor_time"] = "soon"
    with pytest.raises(ValueError, match=r"scenario\.obstacles\[0\]\.motion\.anchor_time"):
        parse_scenario(bad)
    bad["obstacles"][0]["motion"] = {"oscillate": {"amplitude": [0.1, 0, 0], "period": 1.0}}
    bad["obstacles"][0]["motion"]["anchor_time"] = 1.0
    with pytest.raises(ValueError, match="anchor_time"):
        parse_scenario(bad)
