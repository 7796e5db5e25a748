"""The nominal GoalPlanner: it completes the tasks without obstacles and collides without a shield.

Also checks the design of the scenarios: scripted detours pass safely, so a shield has room.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import yaml
from conftest import APPROACH_ID as A_ID
from conftest import CLUTTER_ID as B_ID

from safe_env.planners import GoalPlanner
from safe_env.scenario import SCENARIO_DIR, load_scenario

SCENARIO_B = SCENARIO_DIR / "scenario_b.yaml"


def _run(env, controller, seed: int):
    obs, info = env.reset(seed=seed)
    steps = 0
    while True:
        action, _ = controller.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        if term or trunc:
            return info, steps


def test_planner_reaches_the_goal_of_scenario_a_without_obstacles():
    sc = load_scenario("scenario_a").without_obstacles()
    env = gymnasium.make(A_ID, scenario=sc)
    try:
        for seed in range(3):
            info, steps = _run(env, GoalPlanner(env), seed)
            assert info["is_success"] and info["collisions"] == 0
            assert steps * env.unwrapped.control_dt < 4.0
            base = env.unwrapped.robot_state()[0][:2]
            assert np.linalg.norm(base - [0.0, 2.0]) <= 0.1
    finally:
        env.close()


def test_planner_completes_scenario_b_without_obstacles():
    """Grasp at goal A (under the sine disturbance), carry the object to goal B."""
    sc = load_scenario("scenario_b").without_obstacles()
    env = gymnasium.make(B_ID, scenario=sc)
    u = env.unwrapped
    try:
        for seed in range(3):
            obs, _ = env.reset(seed=seed)
            planner = GoalPlanner(env)
            grasped_at = None
            while True:
                action, _ = planner.predict(obs)
                obs, _, term, trunc, info = env.step(action)
                if grasped_at is None and info["goal_index"] == 1:
                    grasped_at = u.data.time
                    assert info["reward_goal"] == u.goal_bonus
                    assert obs[28] == 1.0 and obs[27] > 0.9  # grasped, gripper closed
                if term or trunc:
                    break
            assert info["is_success"] and info["goal_index"] == 2 and term and not trunc
            assert grasped_at is not None
            # the object travelled with the end effector
            obj = u.data.mocap_pos[u._built.object_mocap[0]]
            np.testing.assert_allclose(obj, u.data.site_xpos[u.ee_site_id], atol=0.05)
            assert np.linalg.norm(u.robot_state()[0][:2] - [0.0, 6.0]) <= 0.15
    finally:
        env.close()


def test_planner_without_shield_collides_in_scenario_a():
    env = gymnasium.make(A_ID, terminate_on_collision=True)
    try:
        collided = sum(_run(env, GoalPlanner(env), seed)[0]["cost"] > 0 for seed in range(20))
    finally:
        env.close()
    assert collided >= 15


def test_planner_without_shield_collides_in_scenario_b():
    env = gymnasium.make(B_ID, terminate_on_collision=True)
    try:
        collided = sum(_run(env, GoalPlanner(env), seed)[0]["cost"] > 0 for seed in range(3))
    finally:
        env.close()
    assert collided == 3


def test_planner_argument_errors():
    env = gymnasium.make(A_ID)
    try:
        with pytest.raises(ValueError, match="base_gain must be > 0"):
            GoalPlanner(env, base_gain=0.0)
        with pytest.raises(ValueError, match=r"speed_fraction must be in \(0, 1\]"):
            GoalPlanner(env, speed_fraction=1.5)
    finally:
        env.close()


class _StaticRouteB:
    """Scenario B's static clutter: after the grasp, turn the arm (pan +90 deg) and follow a
    route between the pillars, through the archway and under the table. The panned arm's elbow
    reaches farther left than its wrist reaches right, so the route passes the archway 3 cm
    right of its middle (on the middle line the elbow touched `arch_left` in seed 0 once the
    fingers stopped swinging, 2026-12-16)."""

    ROUTE = (
        (-0.85, 1.2),
        (-0.45, 2.2),
        (0.03, 2.5),
        (0.03, 3.75),
        (-0.25, 4.3),
        (-0.2, 5.0),
        (-0.15, 5.5),
        (0.0, 6.0),
    )

    def __init__(self, env):
        self.env = env.unwrapped
        self.planner = GoalPlanner(env)
        self.k = 0

    def predict(self, obs, deterministic=True):
        env = self.env
        u = self.planner.velocity()
        if env.goal_index == 1:
            self.planner.q_nominal[2] = env.robot_description.q_home[2] + np.pi / 2
            base = env.robot_state()[0][:2]
            target = np.array(self.ROUTE[self.k])
            if np.linalg.norm(target - base) < 0.12 and self.k < len(self.ROUTE) - 1:
                self.k += 1
            v = 2.0 * (target - base)
            u[:2] = v / max(1.0, float(np.linalg.norm(v)) / 0.6)
        return env.velocity_to_action(u).astype(np.float32), None


def test_scenario_b_static_clutter_has_a_passage():
    full = load_scenario("scenario_b")
    static = [o for o in full.obstacles if o.motion.kind == "static"]
    assert len(static) == 14
    with open(SCENARIO_B, encoding="utf-8") as f:
        raw = yaml.safe_load(f)
    raw["obstacles"] = [o for o in raw["obstacles"] if "motion" not in o]
    env = gymnasium.make(B_ID, scenario=raw)
    try:
        for seed in range(3):
            info, _ = _run(env, _StaticRouteB(env), seed)
            assert info["is_success"] and info["collisions"] == 0, seed
    finally:
        env.close()


def test_random_planner_is_reproducible_and_inside_the_bounds():
    """The same scenario and reset seed give the same commands, in a fresh planner and env too;
    another reset seed or planner seed gives others; every command is inside the bounds and is
    held for ``hold`` seconds."""
    from safe_env import RandomPlanner

    def commands(reset_seed, planner_seed=0, steps=30):
        env = gymnasium.make(A_ID)
        try:
            env.reset(seed=reset_seed)
            planner = RandomPlanner(env, hold=0.2, seed=planner_seed)
            base = env.unwrapped
            lo, hi = base.velocity_limits
            out = []
            for _ in range(steps):
                u = planner.velocity()
                assert np.all(u >= lo) and np.all(u <= hi)
                out.append(u)
                env.step(base.velocity_to_action(u))
            return np.array(out)
        finally:
            env.close()

    first = commands(3)
    assert np.array_equal(first, commands(3))
    assert not np.array_equal(first, commands(4))
    assert not np.array_equal(first, commands(3, planner_seed=1))
    # hold 0.2 s = 10 control steps per command.
    assert np.array_equal(first[0], first[9]) and not np.array_equal(first[9], first[10])


def test_random_planner_argument_errors():
    from safe_env import RandomPlanner

    env = gymnasium.make(A_ID)
    try:
        env.reset(seed=0)
        for kwargs, name in (
            ({"hold": 0.0}, "hold"),
            ({"hold": float("nan")}, "hold"),
            ({"seed": -1}, "seed"),
            ({"seed": 1.5}, "seed"),
        ):
            with pytest.raises(ValueError, match=name):
                RandomPlanner(env, **kwargs)
    finally:
        env.close()
