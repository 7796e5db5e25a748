"""RoutePlanner (issue 11): routes around static obstacles, replans when blocked, never plans
through a static obstacle (checked with MuJoCo's own distances), finishes scenario B's grasp."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import safe_env  # noqa: F401  (registers the ids)
from safe_env import _rdcbf
from safe_env.errors import InvalidInputError, NoRouteError
from safe_env.planners import LOW_POSTURE, RoutePlanner

CLUTTER = "safe_env/MobileManipulatorClutter-v0"
APPROACH = "safe_env/MobileManipulatorApproach-v0"


def _wall(name: str, x: float, y: float, hx: float, hy: float = 0.1, hz: float = 0.6) -> dict:
    return {
        "name": name,
        "type": "box",
        "half_extents": [hx, hy, hz],
        "position": [x, y, hz],
    }


def _maze() -> dict:
    """Start (0, 0), goal (0, 5): a wall across the straight line at y = 1.6 open only on the
    right (x > 1.9), a second one at y = 3.4 open only on the left (x < -1.9), side walls."""
    return {
        "name": "maze",
        "control_dt": 0.02,
        "max_episode_steps": 1500,
        "start": [0.0, 0.0],
        "goals": [{"base": [0.0, 5.0], "tolerance": 0.1}],
        "obstacles": [
            _wall("wall_a", -0.6, 1.6, 2.5),
            _wall("wall_b", 0.6, 3.4, 2.5),
            _wall("side_l", -3.3, 2.5, 0.1, 3.0),
            _wall("side_r", 3.3, 2.5, 0.1, 3.0),
        ],
    }


def _run(env: gym.Env, planner: RoutePlanner, seed: int = 0) -> tuple[dict, int, list]:
    obs, _ = env.reset(seed=seed)
    planner.reset()
    cost, path = 0, []
    info: dict = {}
    for _ in range(env.unwrapped.scenario.max_episode_steps):
        action, _ = planner.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        cost += int(info["cost"] > 0)
        path.append(env.unwrapped.robot_state()[0][:2].copy())
        if terminated or truncated:
            break
    return info, cost, path


def test_maze_route_is_found_and_followed_to_the_goal():
    env = gym.make(APPROACH, scenario=_maze())
    planner = RoutePlanner(env)
    env.reset(seed=0)
    planner.reset()
    route = planner.route
    # the straight line is blocked: the route detours right of wall_a and left of wall_b
    assert route.shape[1] == 2 and len(route) >= 4
    y = route[:, 1]
    assert np.interp(1.6, y, route[:, 0]) > 1.9 + 0.44
    assert np.interp(3.4, y, route[:, 0]) < -1.9 - 0.44
    info, cost, _ = _run(env, planner)
    assert info["is_success"], planner.report
    assert cost == 0
    env.close()


def test_blocked_mid_episode_replans_around_the_blocker():
    """A wall (a moving obstacle, so not in the static map) slides across the straight line
    after the start and then jiggles on it for about 25 s; the shield holds the robot in front
    of it, the planner detects the stall, marks the wall and the area ahead, and routes around
    the wall's end."""
    jiggle = [[-0.6, 2.5, 0.6], [-0.3, 2.5, 0.6]] * 40
    sc = {
        "name": "blocked",
        "control_dt": 0.02,
        "max_episode_steps": 1500,
        "start": [0.0, 0.0],
        "goals": [{"base": [0.0, 5.0], "tolerance": 0.1}],
        "obstacles": [
            {
                # from x in [-3.7, -0.7] (clear of the line) to [-2.1, 0.9] in 3.2 s, then
                # between that and [-1.8, 1.2]
                "name": "blocker",
                "type": "box",
                "half_extents": [1.5, 0.1, 0.6],
                "position": [-2.2, 2.5, 0.6],
                "motion": {"waypoints": jiggle, "speed": 0.5, "mode": "pingpong"},
            }
        ],
    }
    env = gym.make(APPROACH, scenario=sc, shield="rdcbf")
    planner = RoutePlanner(env)
    info, cost, path = _run(env, planner)
    assert planner.report["stalls"] >= 1 and planner.report["plans"] >= 2, planner.report
    assert info["is_success"], planner.report
    assert cost == 0
    # it went around the wall's right end, not through the wall
    crossing = np.array([p for p in path if abs(p[1] - 2.5) < 0.05])
    assert len(crossing) and np.all(crossing[:, 0] > 1.2 + 0.3), crossing
    env.close()


def _robot_obstacle_distance(env, q: np.ndarray) -> float:
    """MuJoCo's distance between every robot geom and every obstacle geom at configuration q
    (the env's own model; mj_geomDistance, independent of the planner's geometry)."""
    u = env.unwrapped
    data = mujoco.MjData(u.model)
    data.qpos[:] = u.data.qpos
    data.qpos[u.robot_description.qpos_adr] = q
    data.mocap_pos[:] = u.data.mocap_pos
    data.mocap_quat[:] = u.data.mocap_quat
    mujoco.mj_forward(u.model, data)
    fromto = np.zeros(6)
    best = math.inf
    for g in u.robot_description.geom_ids:
        for o in u._obstacle_geoms:
            best = min(best, mujoco.mj_geomDistance(u.model, data, int(g), int(o), 1.0, fromto))
    return best


@pytest.mark.parametrize("scenario", ["maze", "clutter"])
def test_no_planned_route_passes_through_a_static_obstacle(scenario):
    """Along every route (sampled every 2 cm) with the arm in the posture the route assigns
    there, MuJoCo's distance to the static obstacles is positive (the planner keeps
    ``clearance``; a margin of a few mm is allowed for the boxes MuJoCo measures exactly)."""
    if scenario == "maze":
        env = gym.make(APPROACH, scenario=_maze())
    else:
        env = gym.make(CLUTTER)
    u = env.unwrapped
    env.reset(seed=0)
    # only the static obstacles: park the moving ones far away
    moving = [k for k, o in enumerate(u.scenario.obstacles) if o.motion.kind != "static"]
    planner = RoutePlanner(env)
    planner.reset()
    core = planner.core
    postures = core.postures
    q = u.robot_state()[0]
    routes = []
    for goal in u.scenario.goals:
        core.set_goal(q, goal.base, None, 0.0)
        routes.append((core.route.copy(), core.stretches))
        q = q.copy()
        q[:2] = goal.base
    mocap = u._built.obstacle_mocap
    for k in moving:
        u.data.mocap_pos[mocap[k]] = [50.0 + 3 * k, 50.0, 0.5]
    worst = math.inf
    for route, stretches in routes:
        seg = np.diff(route, axis=0)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*seg.T))])
        for s in np.arange(0.0, arc[-1], 0.02):
            p = np.array([np.interp(s, arc, route[:, 0]), np.interp(s, arc, route[:, 1])])
            posture = max([w for s0, s1, w in stretches if s0 - 0.02 <= s <= s1 + 0.02] + [0])
            qq = np.concatenate([p, postures[posture]])
            worst = min(worst, _robot_obstacle_distance(env, qq))
    assert worst > 0.0, worst
    env.close()


def test_grasp_phase_of_scenario_b_completes():
    env = gym.make(CLUTTER, shield="rdcbf")
    planner = RoutePlanner(env)
    obs, _ = env.reset(seed=0)
    planner.reset()
    grasped_at = None
    for k in range(1200):
        action, _ = planner.predict(obs)
        obs, _, terminated, truncated, _ = env.step(action)
        if env.unwrapped.goal_index >= 1:
            grasped_at = k
            break
        assert not (terminated or truncated)
    assert grasped_at is not None, planner.report
    assert env.unwrapped._grasped
    env.close()


def test_low_posture_is_lower_within_the_home_radius():
    env = gym.make(CLUTTER)
    env.reset(seed=0)
    planner = RoutePlanner(env)
    core = planner.core

    def extent(posture: int) -> tuple[float, float]:
        caps = core.shape(posture)
        top = max(max(a[2], b[2]) + r for a, b, r in caps)
        radius = max(max(math.hypot(a[0], a[1]), math.hypot(b[0], b[1])) + r for a, b, r in caps)
        return top, radius

    home, low = extent(0), extent(1)
    assert low[0] < home[0] - 0.1
    assert low[1] <= home[1] + 1e-3  # the same radius (to the rounding of its angles)
    np.testing.assert_allclose(core.postures[1], LOW_POSTURE)
    env.close()


def test_table_stretch_takes_the_low_posture():
    """A table whose top leaves less than the clearance above the home posture but room above
    the low one, over the only passage: the route goes under it in the low posture."""
    top_z = 1.14  # bottom 1.11: 0.09 m above home's top (1.02), 0.2 m above the low posture's
    sc = {
        "name": "under_table",
        "control_dt": 0.02,
        "max_episode_steps": 800,
        "start": [0.0, 0.0],
        "goals": [{"base": [0.0, 4.0], "tolerance": 0.1}],
        "obstacles": [
            {"name": "top", "type": "box", "half_extents": [1.0, 0.5, 0.03],
             "position": [0.0, 2.0, top_z]},
            _wall("wall_l", -4.0, 2.0, 3.0, 0.5, 0.6),
            _wall("wall_r", 4.0, 2.0, 3.0, 0.5, 0.6),
        ],
    }  # fmt: skip
    env = gym.make(APPROACH, scenario=sc)
    planner = RoutePlanner(env)
    env.reset(seed=0)
    planner.reset()
    assert any(w == 1 for _, _, w in planner.core.stretches), planner.core.stretches
    info, cost, _ = _run(env, planner)
    assert info["is_success"] and cost == 0, planner.report
    env.close()


def test_options_are_checked_and_named():
    env = gym.make(APPROACH)
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match="clearence"):
        RoutePlanner(env, clearence=0.2)
    with pytest.raises(InvalidInputError, match="lookahead"):
        RoutePlanner(env, lookahead=-1.0)
    with pytest.raises(InvalidInputError, match="speed_fraction"):
        RoutePlanner(env, speed_fraction=1.5)
    with pytest.raises(InvalidInputError, match="on_no_route"):
        RoutePlanner(env, on_no_route="maybe")
    with pytest.raises(InvalidInputError, match="map_padding"):
        RoutePlanner(env, map_padding=0.0)
    defaults = _rdcbf.RoutePlanner.default_params()
    assert RoutePlanner(env).params == defaults
    assert RoutePlanner(env, clearance=0.2).params["clearance"] == 0.2
    env.close()


def test_no_route_is_a_named_error_and_falls_back_to_the_straight_line():
    sc = _maze()  # one wall across the whole map, between the side walls
    sc["obstacles"] = [_wall("closed", 0.0, 2.5, 3.5, 0.1), *sc["obstacles"][2:]]
    env = gym.make(APPROACH, scenario=sc)
    env.reset(seed=0)
    planner = RoutePlanner(env)
    planner.reset()
    assert isinstance(planner.last_error, NoRouteError)
    assert planner.report["status"] == "straight"
    assert np.all(np.isfinite(planner.velocity()))
    strict = RoutePlanner(env, on_no_route="raise")
    with pytest.raises(NoRouteError, match="no route"):
        strict.reset()
    env.close()


def test_predict_interface_and_episode_restart_without_reset():
    env = gym.make(CLUTTER)
    planner = RoutePlanner(env)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        action, state = planner.predict(obs, deterministic=True)
        assert action.shape == (8,) and action.dtype == np.float32 and state is None
        assert np.all(np.abs(action) <= 1.0)
        assert planner.report["plans"] == 1
    env.close()


def test_route_benchmark_smoke():
    from training.route_benchmark import measure

    out = measure(seed=0, replans=2)
    assert out["steps"] > 100
    assert all(np.isfinite(v) and v > 0 for v in out.values())


def test_reproduce_paper_takes_the_route_planner_as_every_methods_nominal():
    import training.reproduce_paper as rp

    parser = rp.build_parser()
    args = parser.parse_args(["--nominal", "route"])
    assert args.nominal == "route"
    # The nominal travels with every job (worker processes and Ray tasks see it).
    args.workers, args.shield_params = 1, None
    jobs = rp.plan_jobs(args, [False])

    def nominal(job):  # a speed search's episodes get its keyword arguments
        return job.start.keywords["nominal"] if hasattr(job, "start") else job.args[1]["nominal"]

    assert jobs and all(nominal(p.job) == "route" for p in jobs)
    assert any(hasattr(p.job, "start") for p in jobs)
    env = gym.make(CLUTTER)
    env.reset(seed=0)
    for method in ("apf", "mpc2", "rdcbf"):
        controller = rp.make_controller(method, env, nominal="route")
        controller.reset(env)
        nominal = {
            "apf": lambda c: c.planner.goal_planner,
            "mpc2": lambda c: c.planner.nominal,
            "rdcbf": lambda c: c.nominal.planner,
        }[method](controller)
        assert isinstance(nominal, RoutePlanner), method
    with pytest.raises(ValueError, match="nominal"):
        rp.make_controller("rdcbf", env, nominal="straight")
    env.close()
