"""The scenario generator: its rules over many seeds of every family x difficulty (checked here
independently of the generator's own checks where that is cheap), reproducibility, the
environment (custom ``max_episode_steps``, the domain-randomized id) and argument errors."""

from __future__ import annotations

import inspect
import json
import math
import os
import pickle
import re
import subprocess
import sys
import warnings
from functools import cache

import gymnasium
import numpy as np
import pytest
from conftest import APPROACH_ID as A_ID
from conftest import CLUTTER_ID as B_ID
from conftest import RANDOM_ID
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import safe_env
from safe_env import generator as gen
from safe_env.envs import ENV_IDS
from safe_env.envs.mobile_manipulator_v0 import MobileManipulatorEnv
from safe_env.envs.obstacles import ObstacleTrajectories
from safe_env.planners import GoalPlanner
from safe_env.robot_model import quat_to_mat
from safe_env.scenario import load_scenario
from safe_env.shield import ShieldWrapper

SEEDS = range(30)
CASES = [(d, f) for d in gen.DIFFICULTIES for f in gen.FAMILIES]
MOVING = set(gen.FAMILIES) - {"static_clutter"}


@cache
def _dict(seed: int, difficulty: str, family: str | None) -> dict:
    return gen.generate_scenario(seed, difficulty, family)


@cache
def _scenario(seed: int, difficulty: str, family: str):
    return load_scenario(_dict(seed, difficulty, family))


def _all():
    for difficulty, family in CASES:
        for seed in SEEDS:
            yield seed, difficulty, family, _scenario(seed, difficulty, family)


@cache
def _robot():
    """The robot's dimensions, measured here from a built environment (MuJoCo geoms)."""
    env = MobileManipulatorEnv(scenario={**_dict(0, "easy", "crossing"), "obstacles": []})
    try:
        env.reset(seed=0)
        m, d = env.model, env.data
        base = d.qpos[env.robot_description.qpos_adr[:2]]
        radius, top = 0.0, -math.inf
        for cap in env.robot_description.capsules:
            g = cap.geom_id
            half = m.geom_size[g, 1] * d.geom_xmat[g].reshape(3, 3)[:, 2]
            for end in (d.geom_xpos[g] - half, d.geom_xpos[g] + half):
                radius = max(radius, float(np.linalg.norm(end[:2] - base)) + cap.radius)
                top = max(top, float(end[2]) + cap.radius)
        base_limit = float(min(env.velocity_limits[1][:2]))
    finally:
        env.close()
    return radius, top, base_limit


def _gap(obstacle, position, points) -> np.ndarray:
    """Horizontal distance from points (n, 2) to the footprint of a sphere, an upright cylinder
    or a box turned about z only (what the generator makes; asserted elsewhere)."""
    d = np.atleast_2d(points) - position[:2]
    if obstacle.type in ("sphere", "cylinder"):
        return np.linalg.norm(d, axis=1) - obstacle.radius
    rot = quat_to_mat(obstacle.orientation)[:2, :2]
    q = np.abs(d @ rot) - obstacle.half_extents[:2]
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _z_range(obstacle, position) -> tuple[float, float]:
    h = {"sphere": obstacle.radius, "cylinder": obstacle.half_height}.get(obstacle.type)
    h = obstacle.half_extents[2] if h is None else h
    return float(position[2] - h), float(position[2] + h)


def _peak(obstacle, scale: float) -> float:
    m = obstacle.motion
    value = {
        "velocity": float(np.linalg.norm(m.velocity)),
        "waypoints": float(m.speed),
        "oscillate": 2 * math.pi * float(np.linalg.norm(m.amplitude)) / m.period,
        "static": 0.0,
    }[m.kind]
    return value * scale


def _trajectories(sc) -> ObstacleTrajectories:
    n = len(sc.obstacles)
    return ObstacleTrajectories(sc.obstacles, sc.obstacle_speed, np.zeros((n, 3)))


# ---------------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"seed": 1, "difficulty": "medium"},
            re.escape("difficulty must be one of ('easy', 'hard', 'extreme'), got 'medium'"),
        ),
        ({"seed": 1, "difficulty": "hard", "family": "swarm"}, r"family must be one of .*swarm"),
        ({"seed": -1}, "seed must be a non-negative integer, got -1"),
        ({"seed": 1.5}, "seed must be a non-negative integer, got 1.5"),
        ({"seed": True}, "seed must be a non-negative integer, got True"),
        ({"seed": 1, "obstacle_speed": 0.0}, "obstacle_speed must be a positive number, got 0.0"),
        ({"seed": 1, "obstacle_speed": math.nan}, "obstacle_speed must be a positive number"),
        ({"seed": 1, "obstacle_speed": "fast"}, "obstacle_speed must be a positive number"),
    ],
)
def test_bad_arguments_raise_naming_them(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gen.generate_scenario(**kwargs)


def test_random_env_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"difficulty must be one of .*'medium'"):
        gymnasium.make(RANDOM_ID, difficulty="medium")
    with pytest.raises(ValueError, match=r"family must be one of .*'swarm'"):
        gymnasium.make(RANDOM_ID, family="swarm")
    # Any reset may draw the generator's largest count, so fewer slots fail at once.
    with pytest.raises(ValueError, match=rf"largest count, {gen.MAX_OBSTACLES} obstacles, got 2"):
        gymnasium.make(RANDOM_ID, max_obstacles=2)


def test_public_api():
    assert safe_env.generate_scenario is gen.generate_scenario
    assert "generate_scenario" in safe_env.__all__
    assert gen.DIFFICULTIES == ("easy", "hard", "extreme")
    assert {"crossing", "head_on", "pincer", "overtaking", "oscillating_plate"} <= set(gen.FAMILIES)
    assert {"static_clutter", "mixed"} <= set(gen.FAMILIES)
    assert set(gen.TIERS) == set(gen.DIFFICULTIES)
    assert ENV_IDS[RANDOM_ID] and list(ENV_IDS)[:2] == [
        A_ID,
        B_ID,
    ]


# ---------------------------------------------------------------------------- reproducibility


def test_seeds_reproduce_and_differ():
    for difficulty, family in CASES:
        first = gen.generate_scenario(11, difficulty, family)
        assert first == gen.generate_scenario(11, difficulty, family)
        assert first != gen.generate_scenario(12, difficulty, family)
        assert first["name"] == f"gen-{difficulty}-{family}-11"


def test_family_none_draws_a_family_and_its_name_replays_it():
    drawn = set()
    for seed in range(40):
        d = gen.generate_scenario(seed, "hard")
        match = re.fullmatch(r"gen-hard-(\w+)-(\d+)", d["name"])
        assert match and int(match.group(2)) == seed
        drawn.add(match.group(1))
        assert d == gen.generate_scenario(seed, "hard", match.group(1))
    assert drawn == set(gen.FAMILIES)


def test_the_stream_does_not_depend_on_python_hash_salt():
    code = (
        "import json, safe_env\n"
        "print(json.dumps([safe_env.generate_scenario(7, 'extreme'),"
        " safe_env.generate_scenario(3, 'easy', 'mixed')]))\n"
    )
    outs = []
    for salt in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": salt}
        run = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
        )
        outs.append(run.stdout)
    here = json.dumps(
        [gen.generate_scenario(7, "extreme"), gen.generate_scenario(3, "easy", "mixed")]
    )
    assert outs[0].strip() == outs[1].strip() == here


# ----------------------------------------------------------------------------------- the rules


def test_every_scenario_loads_and_meets_the_generator_checks():
    for seed, difficulty, family, sc in _all():
        assert sc.name == f"gen-{difficulty}-{family}-{seed}"
        assert gen.check_scenario(sc) == [], sc.name
        if family in MOVING:
            assert any(o.motion.kind != "static" for o in sc.obstacles), sc.name


def test_the_robot_envelope_is_the_mjcf_s():
    radius, top, base_limit = _robot()
    robot = gen.robot_envelope()
    assert robot.radius == pytest.approx(radius, abs=1e-9)
    assert robot.top == pytest.approx(top, abs=1e-9)
    assert robot.base_speed == base_limit == 1.0
    planner = inspect.signature(GoalPlanner.__init__).parameters["speed_fraction"].default
    assert robot.planner_speed == pytest.approx(planner * base_limit)


def test_shapes_are_upright_so_footprints_are_simple():
    for _, _, _, sc in _all():
        for o in sc.obstacles:
            assert abs(o.orientation[1]) < 1e-9 and abs(o.orientation[2]) < 1e-9, o.name


def test_rule_every_obstacle_is_slower_than_the_base():
    _, _, base_limit = _robot()
    for _, difficulty, _, sc in _all():
        cap = gen.TIERS[difficulty].speed[1] * base_limit
        for o in sc.obstacles:
            peak = _peak(o, sc.obstacle_speed)
            assert peak < base_limit, (sc.name, o.name, peak)
            assert peak <= cap + 1e-3, (sc.name, o.name, peak)
            assert gen.peak_speed(o, sc.obstacle_speed) == pytest.approx(peak)


def test_rule_speeds_measured_along_the_trajectories():
    _, _, base_limit = _robot()
    ts = np.arange(0.0, 20.0, 0.01)
    for seed, _, _, sc in _all():
        if seed >= 4 or not sc.obstacles:
            continue
        traj = _trajectories(sc)
        pos = np.array([traj.evaluate(t)[0] for t in ts])
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=2) / 0.01
        assert speed.max() < base_limit, sc.name


def test_rule_nothing_within_reach_at_the_start():
    radius, _, _ = _robot()
    reach = radius + gen.START_CLEARANCE
    ts = np.linspace(0.0, gen.START_WINDOW, 21)
    for _, _, _, sc in _all():
        traj = _trajectories(sc)
        at = [traj.evaluate(t)[0] for t in ts]
        for k, o in enumerate(sc.obstacles):
            gap0 = _gap(o, at[0][k], sc.start)[0]
            need = reach + _peak(o, sc.obstacle_speed) * gen.START_WINDOW
            assert gap0 > need, (sc.name, o.name, gap0, need)
            # and so it cannot come within reach during the first second
            assert min(_gap(o, p[k], sc.start)[0] for p in at) > reach, (sc.name, o.name)


def test_rule_start_and_goal_free_and_room_under_the_path():
    radius, top, _ = _robot()
    for _, _, _, sc in _all():
        goal = sc.goals[0].base
        line = sc.start + np.linspace(0.0, 1.0, 400)[:, None] * (goal - sc.start)
        for o in sc.obstacles:
            if o.motion.kind != "static":
                continue
            low, _ = _z_range(o, o.position)
            blocking = low < top + gen.HEIGHT_CLEARANCE
            if blocking:
                assert _gap(o, o.position, goal)[0] > radius + gen.GOAL_CLEARANCE, o.name
            on_path = _gap(o, o.position, line).min() < radius + gen.FOOTPRINT_MARGIN
            if on_path:  # over the path: the robot at home posture fits under it
                assert low >= top + gen.HEIGHT_CLEARANCE, (sc.name, o.name)


def test_rule_goal_reachable_in_the_static_map():
    for _, _, _, sc in _all():
        assert gen.static_path_exists(sc), sc.name


def _wall_scenario(*walls, goal=(0.0, 4.0)) -> dict:
    return {
        "control_dt": 0.02,
        "max_episode_steps": 100,
        "start": [0.0, 0.0],
        "goals": [{"base": list(goal)}],
        "obstacles": [
            {"name": f"w{k}", "type": "box", "half_extents": list(h), "position": list(p)}
            for k, (h, p) in enumerate(walls)
        ],
    }


def test_reachability_search_on_known_maps():
    radius, top, _ = _robot()
    assert gen.static_path_exists(_wall_scenario())
    wall = ([3.0, 0.05, 0.5], [0.0, 2.0, 0.5])
    assert not gen.static_path_exists(_wall_scenario(wall))
    # the same wall raised above the robot's top plus the clearance can be driven under
    hz = 0.05
    high = ([3.0, 0.05, hz], [0.0, 2.0, top + gen.HEIGHT_CLEARANCE + hz + 0.01])
    assert gen.static_path_exists(_wall_scenario(high))
    low = ([3.0, 0.05, hz], [0.0, 2.0, top + gen.HEIGHT_CLEARANCE + hz - 0.05])
    assert not gen.static_path_exists(_wall_scenario(low))
    # two walls leaving a gap: wide enough for the robot's footprint or not
    for gap, ok in ((2 * radius + 0.3, True), (2 * radius - 0.05, False)):
        left = ([1.5, 0.05, 0.5], [-1.5 - gap / 2, 2.0, 0.5])
        right = ([1.5, 0.05, 0.5], [1.5 + gap / 2, 2.0, 0.5])
        assert gen.static_path_exists(_wall_scenario(left, right)) is ok, gap
    # a detour around a short wall exists
    assert gen.static_path_exists(_wall_scenario(([1.0, 0.05, 0.5], [0.0, 2.0, 0.5])))
    # a goal inside a box is blocked
    assert not gen.static_path_exists(_wall_scenario(([0.3, 0.3, 0.5], [0.0, 4.0, 0.5])))


def test_sped_up_scenarios_break_only_the_speed_rule():
    """``obstacle_speed=k`` (the benchmark's stress test): the scenario says k, peak speeds go
    up to k times the base limit, the other rules hold at the new speeds (the start rule checked
    here along the trajectories, as for the tiers), and the result is reproducible."""
    radius, _, base_limit = _robot()
    reach = radius + gen.START_CLEARANCE
    ts = np.linspace(0.0, gen.START_WINDOW, 21)
    faster = 0
    for difficulty in gen.DIFFICULTIES:
        for seed in range(6):
            d = gen.generate_scenario(seed, difficulty, obstacle_speed=1.5)
            assert d == gen.generate_scenario(seed, difficulty, obstacle_speed=1.5)
            assert d["obstacle_speed"] == 1.5 and d["name"].endswith(f"-{seed}-x1.5")
            assert gen.check_scenario(d, speed_limit=1.5) == [], d["name"]
            assert all("peak speed" in v for v in gen.check_scenario(d)), d["name"]
            sc = load_scenario(d)
            traj = _trajectories(sc)
            at = [traj.evaluate(t)[0] for t in ts]
            for k, o in enumerate(sc.obstacles):
                peak = _peak(o, sc.obstacle_speed)
                assert peak < 1.5 * base_limit, (sc.name, o.name, peak)
                faster += peak >= base_limit
                assert min(_gap(o, p[k], sc.start)[0] for p in at) > reach, (sc.name, o.name)
    assert faster > 0  # some obstacles do outrun the base
    # k = 1 is the generator's own scenario
    assert gen.generate_scenario(3, "hard", obstacle_speed=1.0) == _dict(3, "hard", None)


def test_a_speed_no_layout_meets_the_rules_at_says_which_rules_broke():
    """At three times the base's speed the start rule rejects every draw of some seeds (the
    overtaking movers, anchored where they meet the robot, start too close to it): the error
    names the seed, the speed and the rules the last draw broke, not just that it failed."""
    with pytest.raises(RuntimeError) as err:
        gen.generate_scenario(6008, "hard", obstacle_speed=3.0)
    message = str(err.value)
    assert "seed 6008, hard, overtaking, obstacle_speed 3 in" in message
    assert "from the start at t = 0, needs more than" in message


def test_check_scenario_reports_violations():
    base = _dict(0, "easy", "crossing")
    fast = json.loads(json.dumps(base))
    fast["obstacle_speed"] = 5.0
    assert any("peak speed" in v for v in gen.check_scenario(fast))
    near = json.loads(json.dumps(base))
    near["obstacles"].append(
        {"name": "x", "type": "sphere", "radius": 0.1, "position": [*base["start"], 2.0]}
    )
    assert any("from the start" in v for v in gen.check_scenario(near))
    blocked = json.loads(json.dumps(base))
    g = blocked["goals"][0]["base"]
    blocked["obstacles"].append(
        {"name": "x", "type": "box", "half_extents": [0.2, 0.2, 0.5], "position": [*g, 0.5]}
    )
    problems = gen.check_scenario(blocked)
    assert any("blocks goal" in v for v in problems)
    assert any("no path" in v for v in problems)


def test_moving_obstacles_meet_a_robot_on_the_line():
    radius, _, _ = _robot()
    planner = gen.robot_envelope().planner_speed
    ts = np.arange(0.0, 25.0, 0.05)
    speeds = np.linspace(0.3, 1.0, 15) * planner
    for seed, difficulty, _, sc in _all():
        if seed >= 10:
            continue
        goal = sc.goals[0].base
        length = float(np.linalg.norm(goal - sc.start))
        e = (goal - sc.start) / length
        # robot positions (speed, time, 2) driving straight at each speed
        robot = sc.start + np.minimum(speeds[:, None] * ts[None, :], length)[..., None] * e
        traj = _trajectories(sc)
        pos = np.array([traj.evaluate(t)[0] for t in ts])  # (time, obstacle, 3)
        slack = gen.TIERS[difficulty].lateral_jitter + 0.15
        for k, o in enumerate(sc.obstacles):
            if o.motion.kind == "static":
                continue
            size = o.radius if o.type != "box" else float(np.linalg.norm(o.half_extents[:2]))
            gap = np.linalg.norm(robot - pos[None, :, k, :2], axis=2) - size - radius
            assert gap.min() < slack, (sc.name, o.name, gap.min())


def test_difficulty_scales_count_speed_and_uncertainty():
    amplitude = load_scenario("scenario_b").disturbance.amplitude
    scale_b = load_scenario("scenario_b").velocity_measurement.scale
    _, _, base_limit = _robot()
    means = {}
    for difficulty in gen.DIFFICULTIES:
        tier = gen.TIERS[difficulty]
        counts, peaks, amps, errors = [], [], [], []
        for family in gen.FAMILIES:
            for seed in SEEDS:
                sc = _scenario(seed, difficulty, family)
                moving = [o for o in sc.obstacles if o.motion.kind != "static"]
                items = {o.group or o.name for o in sc.obstacles if o.motion.kind == "static"}
                if family in MOVING:
                    assert tier.moving[0] <= len(moving) <= tier.moving[1], sc.name
                if family == "static_clutter":
                    assert 1 <= len(items) <= tier.static[1], sc.name
                counts.append(len(sc.obstacles))
                peaks.extend(_peak(o, sc.obstacle_speed) / base_limit for o in moving)
                d = sc.disturbance
                level = 0.0 if d.type == "none" else float(np.max(d.amplitude / amplitude))
                assert d.type in ("none", "sine")
                assert tier.disturbance[0] - 1e-3 <= level <= tier.disturbance[1] + 1e-3 or (
                    level == 0.0 and tier.disturbance_probability < 1.0
                ), sc.name
                error = (1.0 - sc.velocity_measurement.scale) / (1.0 - scale_b)
                assert tier.velocity_error[0] - 1e-3 <= error <= tier.velocity_error[1] + 1e-3
                amps.append(level)
                errors.append(error)
        means[difficulty] = [np.mean(v) for v in (counts, peaks, amps, errors)]
    easy, hard, extreme = (means[d] for d in gen.DIFFICULTIES)
    assert all(a < b < c for a, b, c in zip(easy, hard, extreme, strict=True)), means
    # the paper's levels at the top tier
    sc = _scenario(0, "extreme", "crossing")
    np.testing.assert_allclose(sc.disturbance.amplitude, amplitude, atol=1e-4)
    assert sc.velocity_measurement.scale == pytest.approx(scale_b)


def test_size_and_episode_length():
    default = inspect.signature(MobileManipulatorEnv.__init__).parameters["max_obstacles"].default
    assert gen.MAX_OBSTACLES == default
    for _, _, _, sc in _all():
        assert len(sc.obstacles) <= default
        length = float(np.linalg.norm(sc.goals[0].base - sc.start))
        assert 3.0 - 1e-3 <= length <= 6.0 + 1e-3
        assert np.all(np.abs(sc.start) <= gen.START_JITTER)
        seconds = sc.max_episode_steps * sc.control_dt
        assert seconds == pytest.approx(length / 0.35 + 10.0, abs=sc.control_dt)
        assert sc.max_episode_steps <= gen.MAX_EPISODE_STEPS
        assert [g.ee for g in sc.goals] == [None]


# -------------------------------------------------------------------------- in the environment


@pytest.mark.parametrize("difficulty", gen.DIFFICULTIES)
def test_mujoco_confirms_nothing_touches_the_robot_at_the_start(difficulty):
    for family in gen.FAMILIES:
        for seed in (0, 1):
            data = json.loads(json.dumps(_dict(seed, difficulty, family)))
            data["disturbance"] = {"type": "none"}  # the robot stays at its home posture
            env = gymnasium.make(A_ID, scenario=data)
            try:
                _, info = env.reset(seed=seed)
                assert info["min_distance"] > gen.START_CLEARANCE - 1e-6, data["name"]
                for _ in range(round(gen.START_WINDOW / data["control_dt"])):
                    _, _, _, _, info = env.step(np.zeros(8, np.float32))
                    assert info["cost"] == 0.0, data["name"]
                    assert info["min_distance"] > gen.START_CLEARANCE - 1e-3, data["name"]
            finally:
                env.close()


@pytest.mark.parametrize("shield", [None, "rdcbf"])
def test_generated_scenarios_build_and_step(shield):
    for family in gen.FAMILIES:
        data = _dict(2, "hard", family)
        env = gymnasium.make(A_ID, scenario=data, shield=shield)
        try:
            obs, _ = env.reset(seed=0)
            assert obs.shape == (29 + 19 * 24,)
            assert env.spec.max_episode_steps == data["max_episode_steps"]
            planner = GoalPlanner(env)
            for _ in range(10):
                obs, _, _, _, info = env.step(planner.predict(obs)[0])
            assert np.isfinite(info["min_distance"])
            if shield:
                assert "shield_status" in info
        finally:
            env.close()


def _steps_until_truncated(env, limit: int = 5000) -> int:
    env.reset(seed=0)
    for k in range(1, limit + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(8, np.float32))
        assert not terminated
        if truncated:
            return k
    return -1


@pytest.mark.parametrize("shield", [None, "dcbf"])
def test_a_custom_scenario_max_episode_steps_is_used(shield):
    data = {**_dict(0, "easy", "head_on"), "max_episode_steps": 7}
    env = gymnasium.make(A_ID, scenario=data, shield=shield)
    assert env.spec.max_episode_steps == 7 and _steps_until_truncated(env) == 7
    again = gymnasium.make(env.spec)  # re-made from the spec: the same limit
    assert again.spec.max_episode_steps == 7 and _steps_until_truncated(again) == 7
    env.close()
    again.close()
    # what the caller passes to make wins, longer or shorter than the scenario's
    for steps in (12, 4):
        env = gymnasium.make(A_ID, scenario=data, shield=shield, max_episode_steps=steps)
        assert env.spec.max_episode_steps == steps and _steps_until_truncated(env) == steps
        again = gymnasium.make(env.spec)
        assert _steps_until_truncated(again) == steps
        env.close()
        again.close()
    env = gymnasium.make(A_ID, scenario=data, shield=shield, max_episode_steps=-1)
    assert env.spec.max_episode_steps is None and _steps_until_truncated(env, 30) == -1
    env.close()
    # the shipped ids keep their scenario's limits
    for env_id, steps in ((A_ID, 500), (B_ID, 2000)):
        env = gymnasium.make(env_id)
        assert env.spec.max_episode_steps == steps
        env.close()


def _obstacle_set(env) -> list[tuple]:
    return [(o.name, o.type, tuple(o.position)) for o in env.unwrapped.scenario.obstacles]


def test_random_id_draws_a_scenario_per_reset_seed():
    env = gymnasium.make(RANDOM_ID)
    other = gymnasium.make(RANDOM_ID)
    try:
        base = env.unwrapped
        assert base.difficulty == "hard" and base.family is None
        assert env.spec.max_episode_steps == gen.MAX_EPISODE_STEPS
        assert base.scenario.max_episode_steps == gen.MAX_EPISODE_STEPS  # before any reset
        obs5, info = env.reset(seed=5)
        assert info["scenario_seed"] == 5 == base.scenario_seed
        expected = load_scenario(gen.generate_scenario(5, "hard"))
        assert base.scenario.name == expected.name
        set5 = _obstacle_set(env)
        assert set5 == [(o.name, o.type, tuple(o.position)) for o in expected.obstacles]
        assert len(base.model.body_mocapid[base.model.body_mocapid >= 0]) >= len(set5)
        env.reset(seed=6)
        assert _obstacle_set(env) != set5
        assert base._built.obstacle_geoms.size == len(base.scenario.obstacles)
        obs5b, _ = env.reset(seed=5)
        assert _obstacle_set(env) == set5 and np.array_equal(obs5, obs5b)
        # without a seed: the next scenario seed comes from the env's RNG (reproducibly)
        names = []
        for e in (env, other):
            e.reset(seed=42)
            names.append([e.reset()[1]["scenario_seed"] for _ in range(3)])
        assert names[0] == names[1] and len(set(names[0])) == 3
        obs, *_ = env.step(env.action_space.sample())
        assert obs.shape == env.observation_space.shape == (29 + 19 * 24,)
    finally:
        env.close()
        other.close()


def test_random_id_truncates_at_each_drawn_scenario_s_length():
    env = gymnasium.make(RANDOM_ID, difficulty="easy", family="oscillating_plate")
    try:
        k = _steps_until_truncated(env)
        assert k == env.unwrapped.scenario.max_episode_steps < gen.MAX_EPISODE_STEPS
    finally:
        env.close()
    env = gymnasium.make(RANDOM_ID, difficulty="easy", max_episode_steps=9)
    try:
        assert env.spec.max_episode_steps == 9 and not env.unwrapped.scenario_time_limit
        assert _steps_until_truncated(env) == 9
    finally:
        env.close()


def test_random_id_with_the_shield_follows_the_new_scenario():
    env = gymnasium.make(RANDOM_ID, shield="rdcbf", difficulty="extreme")
    try:
        shield = env
        while not isinstance(shield, ShieldWrapper):
            shield = shield.env
        for seed in (0, 1, 2):
            obs, _ = env.reset(seed=seed)
            assert env.unwrapped.scenario.name.startswith("gen-extreme-")
            assert env.unwrapped.scenario_seed == seed
            planner = GoalPlanner(env)
            for _ in range(5):
                obs, _, _, _, info = env.step(planner.predict(obs)[0])
            assert info["shield_status"] in {"solved", "fallback", "relaxed", "braking", "backup"}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_check_env(shield, skip_render_check=True)
    finally:
        env.close()


def test_random_env_checkers_pickling_and_vector_envs():
    env = gymnasium.make(RANDOM_ID, difficulty="easy", family="mixed")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env, warn=True)
        clone = pickle.loads(pickle.dumps(env.unwrapped))
        assert (clone.difficulty, clone.family) == ("easy", "mixed")
        rollouts = []
        for e in (env.unwrapped, clone):
            obs, _ = e.reset(seed=3)
            out = [obs]
            for _ in range(5):
                out.append(e.step(np.full(8, 0.3, np.float32))[0])
            rollouts.append(np.array(out))
        assert rollouts[0].tobytes() == rollouts[1].tobytes()
        clone.close()
    finally:
        env.close()
    vec = gymnasium.make_vec(RANDOM_ID, num_envs=2, vectorization_mode="async", difficulty="easy")
    try:
        obs, infos = vec.reset(seed=[1, 2])
        assert list(infos["scenario_seed"]) == [1, 2]
        vec.step(np.zeros((2, 8), np.float32))
    finally:
        vec.close()


def test_random_env_renders_after_the_model_is_rebuilt():
    env = gymnasium.make(RANDOM_ID, render_mode="rgb_array", width=96, height=64)
    try:
        for seed in (0, 1):
            env.reset(seed=seed)
            frame = env.render()
            assert frame.shape == (64, 96, 3) and frame.std() > 1.0
    finally:
        env.close()
