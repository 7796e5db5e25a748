"""The environment's fast step against a straightforward reference, on fixed seeded episodes.

The environment evaluates a control step's time-dependent inputs once (obstacle places,
disturbance, actuator commands for every substep), culls the min-distance search with bounding
boxes and writes the observation into a buffer; the shield moves its stored obstacles instead of
rebuilding them. The reference below does none of that: it steps one substep at a time with
``ObstacleTrajectories.evaluate``, scans every contact in a Python loop, calls
``mj_geomDistance`` on every robot-obstacle pair, assembles the observation from scratch, and
hands the filter a freshly built obstacle list at every step. Both run the same seeded episodes
side by side (actions from the GoalPlanner on the reference, plus seeded noise so that contacts
happen) and must agree step by step.
"""

from __future__ import annotations

import gymnasium
import mujoco
import numpy as np
import pytest

from safe_env import _rdcbf
from safe_env.envs.mobile_manipulator_v0 import (
    N_DOF,
    OBSTACLE_OBS_SIZE,
    ROBOT_OBS_SIZE,
    MobileManipulatorEnv,
)
from safe_env.filter import (
    acceleration_bounds,
    make_filter,
    make_params,
    obstacles_from_states,
    turn_shares,
)
from safe_env.planners import GoalPlanner
from safe_env.shield import uncertainty_bounds

A = "safe_env/MobileManipulatorApproach-v0"
B = "safe_env/MobileManipulatorClutter-v0"
RANDOM = "safe_env/MobileManipulatorRandom-v0"
#: mj_geomDistance is called with other caps (distmax) in the culled search: the general
#: convex collider may then stop at another iterate. Everything else must agree exactly.
DISTANCE_TOL = 1e-9


def _reference_contact(env: MobileManipulatorEnv) -> bool:
    robot = {int(g) for g in env.robot_description.geom_ids}
    obstacles = {int(g) for g in env.built_model.obstacle_geoms}
    for k in range(env.data.ncon):
        c = env.data.contact[k]
        g1, g2 = int(c.geom1), int(c.geom2)
        pair = (g1 in robot and g2 in obstacles) or (g2 in robot and g1 in obstacles)
        if pair and c.dist <= 0.0:
            return True
    return False


def _reference_min_distance(env: MobileManipulatorEnv) -> float:
    best = env.distance_max
    fromto = np.zeros(6)
    for g1 in env.robot_description.geom_ids:
        for g2 in env.built_model.obstacle_geoms:
            dist = mujoco.mj_geomDistance(
                env.model, env.data, int(g1), int(g2), env.distance_max, fromto
            )
            best = min(best, float(dist))
    return best


def _reference_obs(env: MobileManipulatorEnv) -> np.ndarray:
    d = env.data
    q = np.array([d.qpos[i] for i in env.robot_description.qpos_adr])
    qdot = np.array([d.qvel[i] for i in env.robot_description.qvel_adr])
    ee = d.site_xpos[env.ee_site_id].copy()
    goals = env.scenario.goals
    goal_base, goal_ee, has_ee, grasp = np.zeros(2), np.zeros(3), 0.0, 0.0
    if env.goal_index < len(goals):
        goal = goals[env.goal_index]
        goal_base = goal.base - q[:2]
        if goal.ee is not None:
            goal_ee, has_ee = goal.ee - ee, 1.0
        grasp = float(goal.grasp)
    obs = np.zeros(ROBOT_OBS_SIZE + OBSTACLE_OBS_SIZE * env.max_obstacles)
    flags = [has_ee, grasp, env.goal_index]
    gripper = [env._gripper_closure(), float(env._grasped)]
    obs[:ROBOT_OBS_SIZE] = np.concatenate([q, qdot, goal_base, goal_ee, flags, ee, gripper])
    for k, o in enumerate(env.measured_obstacles()):
        block = obs[ROBOT_OBS_SIZE + k * OBSTACLE_OBS_SIZE :][:OBSTACLE_OBS_SIZE]
        block[0:3] = o.position - np.array([q[0], q[1], 0.0])
        block[3:6] = o.velocity
        if o.type == "sphere":
            block[6] = o.size[0]
        elif o.type == "capsule":
            block[6:8] = (o.size[1], o.size[0])
        else:
            block[6:9] = o.size
        block[9 + ("sphere", "capsule", "box").index(o.type)] = 1.0
        block[12:15] = o.rotation[:, 0]
        block[15:18] = o.rotation[:, 1]
        block[18] = 1.0
    # the observation's documented caps (its space's bounds)
    space = env.observation_space
    return np.clip(obs.astype(np.float32), space.low, space.high)


def _reference_step(env: MobileManipulatorEnv, action: np.ndarray):
    """One control step, substep by substep (the environment's pieces that were not changed for
    speed: the trajectories' ``evaluate``, ``_disturbance``, ``_gripper_target``)."""
    a = np.asarray(action, dtype=np.float64)
    lo, hi = env.velocity_limits
    u = lo + 0.5 * (np.clip(a, -1.0, 1.0) + 1.0) * (hi - lo)
    m, d = env.model, env.data
    if env.scenario.disturbance.type == "noise":
        env._noise_d = env.np_random.normal(0.0, 1.0, N_DOF) * env.scenario.disturbance.amplitude
    mocap = env.built_model.obstacle_mocap
    touched = False
    d_sum = np.zeros(N_DOF)
    for _ in range(env.frame_skip):
        t = float(d.time)
        if len(mocap):
            pos, vel = env.obstacle_trajectories.evaluate(t)
            d.mocap_pos[mocap] = pos
            env._true_vel = vel
        dist = env._disturbance(t)
        d_sum += dist
        d.ctrl[env.robot_description.actuator_ids] = u + dist
        d.ctrl[env._grip_act] = env._gripper_target(t)
        env._carry_object()
        mujoco.mj_step(m, d)
        touched = _reference_contact(env) or touched
    env._last_d = d_sum / env.frame_skip
    if len(mocap):
        pos, vel = env.obstacle_trajectories.evaluate(float(d.time))
        d.mocap_pos[mocap] = pos
        env._true_vel = vel
    env._carry_object()
    mujoco.mj_forward(m, d)
    touched = _reference_contact(env) or touched
    env._measure_velocities()
    min_distance = _reference_min_distance(env)
    env._min_distance = min_distance
    collided = touched or min_distance <= 0.0
    before = env._potential
    progress = before - env._potential_now()
    completed = env._update_goal()
    env._potential = env._potential_now()
    success = env.goal_index >= len(env.scenario.goals)
    reward = (
        env.progress_weight * progress
        + env.goal_bonus * completed
        - env.action_cost * float(np.dot(a, a))
        - env.collision_penalty * float(collided)
    )
    return _reference_obs(env), reward, float(collided), min_distance, success


class _ReferenceShield:
    """The filter fed the way a first version would: obstacle states rebuilt every step."""

    def __init__(self, env: MobileManipulatorEnv) -> None:
        params = make_params("rdcbf", uncertainty_bounds(env.scenario))
        self.filter = make_filter(env.robot_description, params, None)
        self.env = env

    def reset(self) -> None:
        self.filter.reset()

    def action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = self.env
        lo, hi = env.velocity_limits
        u_nom = lo + 0.5 * (np.clip(np.asarray(action, dtype=np.float64), -1, 1) + 1) * (hi - lo)
        q = np.array([env.data.qpos[i] for i in env.robot_description.qpos_adr])
        qdot = np.array([env.data.qvel[i] for i in env.robot_description.qvel_adr])
        bounds, turns = acceleration_bounds(env.scenario), turn_shares(env.scenario)
        states = obstacles_from_states(env.measured_obstacles(), False, bounds, turns)
        u_safe, _ = self.filter.step(q, qdot, u_nom, env.control_dt, obstacles=states)
        safe = np.clip(2.0 * (np.asarray(u_safe) - lo) / (hi - lo) - 1.0, -1.0, 1.0)
        return safe.astype(np.float32), np.asarray(u_safe)


def _compare_episode(env_id: str, shield: str | None, seed: int, steps: int, noise: float):
    fast = gymnasium.make(env_id, shield=shield, max_episode_steps=-1)
    ref_env = gymnasium.make(env_id, max_episode_steps=-1).unwrapped
    try:
        obs_fast, info_fast = fast.reset(seed=seed)
        obs_ref, _ = ref_env.reset(seed=seed)
        assert obs_fast.tobytes() == obs_ref.tobytes()
        assert obs_ref.tobytes() == _reference_obs(ref_env).tobytes()
        assert info_fast["min_distance"] == pytest.approx(
            _reference_min_distance(ref_env), abs=DISTANCE_TOL
        )
        ref_shield = _ReferenceShield(ref_env) if shield else None
        if ref_shield:
            ref_shield.reset()
        planner = GoalPlanner(ref_env)
        rng = np.random.default_rng(seed + 1000)
        costs = 0.0
        for step in range(steps):
            nominal, _ = planner.predict(obs_ref)
            action = np.clip(nominal + rng.normal(0.0, noise, N_DOF), -1, 1).astype(np.float32)
            applied = action
            if ref_shield:
                applied, u_ref = ref_shield.action(action)
            obs_fast, r_fast, term_fast, _, info_fast = fast.step(action)
            obs_ref, r_ref, cost_ref, dist_ref, term_ref = _reference_step(ref_env, applied)
            where = f"{env_id} shield={shield} seed={seed} step {step}"
            if shield:
                assert np.array_equal(info_fast["u_safe"], u_ref), where
            assert obs_fast.tobytes() == obs_ref.tobytes(), where
            assert r_fast == r_ref, where
            assert info_fast["cost"] == cost_ref, where
            assert info_fast["min_distance"] == pytest.approx(dist_ref, abs=DISTANCE_TOL), where
            assert term_fast == term_ref, where
            assert np.array_equal(info_fast["disturbance"], ref_env._last_d), where
            costs += cost_ref
            if term_ref:
                break
        return step + 1, costs, ref_env.goal_index
    finally:
        fast.close()
        ref_env.close()


@pytest.mark.parametrize("shield", [None, "rdcbf"])
def test_scenario_a_matches_the_reference(shield):
    steps, costs, _ = _compare_episode(A, shield, seed=3, steps=260, noise=0.3)
    assert steps > 100
    if shield is None:
        assert costs > 0  # the comparison covered contacts


@pytest.mark.parametrize("shield", [None, "rdcbf"])
def test_scenario_b_matches_the_reference(shield):
    # 450 steps: goal A's grasp (the gripper, the carried object) and the clutter after it.
    steps, costs, goals = _compare_episode(B, shield, seed=5, steps=450, noise=0.3)
    assert steps == 450 and goals >= 1
    if shield is None:
        assert costs > 0


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_generated_scenarios_match_the_reference(seed):
    _compare_episode(RANDOM, None, seed=seed, steps=120, noise=0.5)


def test_aabb_cull_bounds_are_lower_bounds_and_keep_the_closest_pair():
    env = gymnasium.make(B).unwrapped
    try:
        env.reset(seed=0)
        m, d = env.model, env.data
        robot = [int(g) for g in env.robot_description.geom_ids]
        obstacles = [int(g) for g in env.built_model.obstacle_geoms]
        cull = _rdcbf.AabbCull(robot, m.geom_aabb[robot], obstacles, m.geom_aabb[obstacles])
        assert cull.n_pairs == len(robot) * len(obstacles)
        rng = np.random.default_rng(0)
        lo, hi = env.robot_description.position_lower, env.robot_description.position_upper
        for trial in range(60):
            q = rng.uniform(
                np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
            )
            q[:2] = rng.uniform([-2.0, -0.5], [1.5, 6.5])
            d.qpos[env.robot_description.qpos_adr] = q
            mujoco.mj_fwdPosition(m, d)
            true = np.array(
                [[mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for b in obstacles] for a in robot]
            ).ravel()
            pairs, bounds = cull.candidates(d.geom_xpos, d.geom_xmat, 2.0)
            assert bounds == sorted(bounds)
            assert np.all(np.asarray(bounds) <= true[pairs] + 1e-12), trial
            if true.min() < 2.0:
                assert int(np.argmin(true)) in pairs, trial
    finally:
        env.close()


def _lockstep(fast, ref_env, steps: int, seed: int) -> None:
    """Steps both envs with the same noisy GoalPlanner actions; identical observations."""
    planner = GoalPlanner(ref_env)
    rng = np.random.default_rng(seed)
    obs_ref = _reference_obs(ref_env)
    for step in range(steps):
        nominal, _ = planner.predict(obs_ref)
        action = np.clip(nominal + rng.normal(0.0, 0.3, N_DOF), -1, 1).astype(np.float32)
        obs_fast, r_fast, *_ = fast.step(action)
        obs_ref, r_ref, *_ = _reference_step(ref_env, action)
        assert obs_fast.tobytes() == obs_ref.tobytes(), step
        assert r_fast == r_ref, step


def test_a_clock_moved_between_steps_rebuilds_the_time_table():
    fast = gymnasium.make(B, max_episode_steps=-1).unwrapped
    ref_env = gymnasium.make(B, max_episode_steps=-1).unwrapped
    try:
        fast.reset(seed=2)
        ref_env.reset(seed=2)
        _lockstep(fast, ref_env, 10, seed=1)
        fast.data.time += 0.37
        ref_env.data.time += 0.37
        _lockstep(fast, ref_env, 60, seed=2)
    finally:
        fast.close()
        ref_env.close()


def test_a_clock_moved_inside_a_step_falls_back_to_substep_evaluation(monkeypatch):
    real_step = mujoco.mj_step
    calls: dict[int, int] = {}

    def nudged(m, d, *args):
        real_step(m, d, *args)
        calls[id(d)] = calls.get(id(d), 0) + 1
        if calls[id(d)] == 45:  # step 5, substep 5: as if something else moved the clock
            d.time += 1e-7

    fast = gymnasium.make(B, max_episode_steps=-1).unwrapped
    ref_env = gymnasium.make(B, max_episode_steps=-1).unwrapped
    try:
        fast.reset(seed=4)
        ref_env.reset(seed=4)
        monkeypatch.setattr(mujoco, "mj_step", nudged)
        _lockstep(fast, ref_env, 40, seed=3)
        assert calls[id(fast.data)] == calls[id(ref_env.data)] == 400
    finally:
        fast.close()
        ref_env.close()
