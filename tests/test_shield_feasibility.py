"""The feasibility switch of the shield: ``feasibility="none"`` is the paper's filter, the
default ("backup") keeps the QP's answer when an escape is verified and escapes when not, and
every step says which answered."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from conftest import APPROACH_ID as A_ID

import safe_env  # registers the ids
from safe_env import _rdcbf
from safe_env.filter import make_filter, make_params
from safe_env.planners import GoalPlanner
from training import safety_benchmark as sb
from training.tally import UNVERIFIED_BACKUPS

STATUSES = {"solved", "fallback", "relaxed", "braking", "backup"}
BACKUP_USES = set(_rdcbf.BACKUP_USES)
#: The default until 2026-12-17 (docs/experiments.md, "The default of 2026-12-17"): without
#: the later doglegs, the estimate's projection and the reserve.
SHORT = (
    "rdcbf:backup_horizon=0.6,backup_stop_share=0,backup_band_share=1,backup_dogleg=false,"
    "clamp_estimate=false,backup_reserve=0"
)


def _filters(env, **params):
    """The default filter and the paper's, with the same other parameters."""
    default = make_filter(env.robot_description, make_params("rdcbf", params))
    paper = make_filter(
        env.robot_description, make_params("rdcbf", {**params, "feasibility": "none"})
    )
    return default, paper


def test_the_default_is_the_backup_shield_and_none_is_documented():
    assert _rdcbf.FilterParams().feasibility == "backup"
    assert "feasibility" in _rdcbf.FilterParams.field_names()
    assert make_params("rdcbf", {"feasibility": "none"}).feasibility == "none"
    with pytest.raises(Exception, match="feasibility"):
        make_params("rdcbf", {"feasibility": "sometimes"})


def test_backup_turn_is_a_share_of_the_measured_speed(env):
    assert 0.0 < _rdcbf.FilterParams().backup_turn < 1.0
    make_filter(env.robot_description, make_params("rdcbf", {"backup_turn": 1.0}))
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(safe_env.InvalidInputError, match=r"backup_turn.*\[0, 1\]"):
            make_filter(env.robot_description, make_params("rdcbf", {"backup_turn": bad}))


def test_backup_stop_share_and_band_share_defaults_and_domains(env):
    """Stopping short of structures is on by default (0.9) and stays below 1; the escapes keep
    the whole margin from structures by default (band share 0), and the share is in [0, 1]."""
    defaults = _rdcbf.FilterParams()
    assert defaults.backup_stop_share == 0.9 and defaults.backup_band_share == 0.0
    make_filter(env.robot_description, make_params("rdcbf", {"backup_stop_share": 0.0}))
    make_filter(env.robot_description, make_params("rdcbf", {"backup_band_share": 1.0}))
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(safe_env.InvalidInputError, match=r"backup_stop_share.*\[0, 1\)"):
            make_filter(env.robot_description, make_params("rdcbf", {"backup_stop_share": bad}))
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(safe_env.InvalidInputError, match=r"backup_band_share.*\[0, 1\]"):
            make_filter(env.robot_description, make_params("rdcbf", {"backup_band_share": bad}))


def test_explain_escapes_reports_the_drive_time_of_an_escape_that_stops_short(env):
    """A pillar ahead of the base, nearer than the horizon's run: the escape toward it fails
    straight; with ``backup_stop_share`` the explanation gives the time it drives before it
    stands (short of the pillar), and without it none."""
    q, _ = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[0] = 1.0
    # Its face 0.9 m ahead of the base's centre, reached within the default 1 s. (Much nearer,
    # the stop would come so early that standing for the rest of the horizon uses up the
    # clearance left: the check lets even a structure move at eps_v_abs.)
    pillar = _rdcbf.Obstacle.cuboid(
        [q[0] + 1.4, q[1], 0.6], np.eye(3), [0.05, 0.05, 0.6], exact=True
    )
    for share in (0.0, 0.9):
        filt = make_filter(
            env.robot_description, make_params("rdcbf", {"backup_stop_share": share})
        )
        escapes = filt.explain_escapes(q, u_nom, 0.02, [pillar])
        assert all(e.keys() >= {"velocity", "verified", "blocker", "stop"} for e in escapes)
        ahead = [e for e in escapes if e["velocity"][0] > 0.9 and abs(e["velocity"][1]) < 1e-9]
        assert ahead and not any(e["verified"] for e in ahead)
        stops = [e["stop"] for e in ahead]
        if share == 0.0:
            assert stops == [None] * len(ahead)
        else:
            # driving on reaches the pillar within the horizon; the stop comes before it
            assert all(
                s is not None and 0.02 <= s < e["survival"]
                for s, e in zip(stops, ahead, strict=True)
            )
        # an escape verified straight never reports a stop
        assert all(e["stop"] is None for e in escapes if e["verified"])
        # a pillar alone: whatever penetrates is the structures' part, and driving into the
        # pillar penetrates it (the total is the deeper part at each time: here that part)
        assert all(
            e["penetration_movers"] == 0.0 and e["penetration"] == e["penetration_structures"]
            for e in escapes
        )
        assert all(e["penetration"] > 0.0 for e in ahead)
        assert any(e["penetration"] == 0.0 for e in escapes)


def test_far_obstacles_leave_both_filters_alike(env):
    default, paper = _filters(env)
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[1] = 0.8
    far = [_rdcbf.Obstacle.sphere([q[0], q[1] + 6.0, 0.8], 0.2, velocity=[0.0, -0.3, 0.0])]
    u_a, r_a = default.step(q, qdot, u_nom, 0.02, far)
    u_b, r_b = paper.step(q, qdot, u_nom, 0.02, far)
    assert np.array_equal(u_a, u_b) and np.array_equal(u_a, u_nom)
    assert r_a.backup == "qp_verified" and r_b.backup == "not_checked"
    assert r_a.status == r_b.status == "solved" and not r_a.qp_infeasible


def test_a_fast_head_on_obstacle_makes_the_default_escape(env):
    """Driving at 1 m/s toward a ball coming at 0.9 m/s: at some distance one step of the
    nominal leaves no verified escape while one from now exists, so the default replaces the
    QP's answer by that escape; the paper's filter only brakes against the barrier there."""
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[1] = 1.0
    found = None
    for gap in np.arange(0.7, 1.5, 0.025):
        default, paper = _filters(env)
        ball = [_rdcbf.Obstacle.sphere([q[0], q[1] + gap, 0.6], 0.25, velocity=[0.0, -0.9, 0.0])]
        u_a, r_a = default.step(q, qdot, u_nom, 0.02, ball)
        u_b, r_b = paper.step(q, qdot, u_nom, 0.02, ball)
        assert r_b.backup == "not_checked" and r_b.status != "backup"
        if r_a.backup == "escape":
            found = (u_a, r_a, u_b, default.params)
            break
    assert found is not None, "no distance made the default escape"
    u_a, r_a, u_b, params = found
    assert r_a.status == "backup"
    assert r_a.backup_survival == pytest.approx(params.backup_horizon)
    assert r_a.intervened and not np.allclose(u_a, u_b)
    # The escape drives the base and holds the arm (no disturbance here: d_hat = 0).
    assert np.linalg.norm(u_a[:2]) > 0.5 and np.allclose(u_a[2:], 0.0)
    d = r_a.to_dict()
    assert d["status"] == "backup" and d["backup"] == "escape" and d["qp_status"] == r_a.qp_status


def test_herded_by_a_slower_head_on_obstacle_the_default_steps_aside(env):
    """Driving at 1 m/s toward a ball coming at 0.4 m/s: the CBF-QP's least change of the
    nominal is to back away ahead of it at its speed, verified at every step, which can herd
    the robot into a dead end beyond the horizon. Wherever the paper's filter retreats, the
    default applies a verified escape that keeps more of the nominal's direction instead."""
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[1] = 1.0
    escapes = 0
    for gap in np.arange(0.55, 1.2, 0.025):
        default, paper = _filters(env)
        ball = [_rdcbf.Obstacle.sphere([q[0], q[1] + gap, 0.6], 0.25, velocity=[0.0, -0.4, 0.0])]
        u_a, r_a = default.step(q, qdot, u_nom, 0.02, ball)
        u_b, _ = paper.step(q, qdot, u_nom, 0.02, ball)
        if u_b[1] >= -0.05:  # the paper's filter does not retreat here
            continue
        # the retreat is never applied; where an escape verifies, it keeps more of the nominal
        assert r_a.backup != "qp_verified", (gap, u_b[:2])
        if r_a.backup == "escape":
            escapes += 1
            assert r_a.backup_survival == pytest.approx(default.params.backup_horizon)
            cosine = u_a[1] / np.linalg.norm(u_a[:2])
            assert cosine > u_b[1] / np.linalg.norm(u_b[:2]), (gap, u_a[:2], u_b[:2])
            assert np.linalg.norm(u_a[:2]) > 0.9 and np.allclose(u_a[2:], 0.0)
    assert escapes >= 3, "no distance made the default step aside"


def test_caught_by_a_faster_obstacle_the_default_steps_out_of_its_path(env):
    """A ball faster than the base, already inside the clearance from behind: no command keeps
    its barrier and every escape fails at once. The QP's least violation runs ahead of it (the
    barrier's gradient), which it cannot outrun; the default applies the escape that leaves the
    clearance soonest and least deep over the horizon, a step out of the ball's path."""
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[0] = 1.0  # the nominal runs ahead, too
    default, paper = _filters(env, eps_v_abs=0.0, eps_v_rel=0.0, omega0=0.0, omega1=0.0)
    ball = [_rdcbf.Obstacle.sphere([q[0] - 0.62, q[1], 0.3], 0.2, velocity=[1.6, 0.0, 0.0])]
    u_a, r_a = default.step(q, qdot, u_nom, 0.02, ball)
    u_b, _ = paper.step(q, qdot, u_nom, 0.02, ball)
    assert r_a.h_min < 0.0 and r_a.qp_infeasible
    assert r_a.backup == "escape_unverified" and r_a.backup_survival == 0.0
    # the paper's answer runs ahead along the ball's velocity; the default's steps aside
    assert u_b[0] > 0.5 and abs(u_b[1]) < 0.2
    assert abs(u_a[1]) > 0.9  # full speed across the path (and ahead: a diagonal)


def test_env_steps_report_what_answered():
    env = gymnasium.make(A_ID, shield="rdcbf")
    try:
        env.reset(seed=3)
        planner = GoalPlanner(env)
        seen = set()
        for _ in range(150):
            action, _ = planner.predict(None)
            _, _, term, trunc, info = env.step(action)
            assert info["shield_status"] in STATUSES
            assert info["shield_backup"] in BACKUP_USES
            assert isinstance(info["shield_qp_infeasible"], bool)
            seen.add(info["shield_backup"])
            if term or trunc:
                break
        assert "qp_verified" in seen
        stats = env.get_wrapper_attr("shield_stats").summary()
        assert {"backup", "qp_infeasible"} <= set(stats)
    finally:
        env.close()


def test_paper_filter_never_reports_a_backup():
    env = gymnasium.make(A_ID, shield="rdcbf", shield_params={"feasibility": "none"})
    try:
        env.reset(seed=3)
        planner = GoalPlanner(env)
        for _ in range(150):
            action, _ = planner.predict(None)
            _, _, term, trunc, info = env.step(action)
            assert info["shield_backup"] == "not_checked" and info["shield_status"] != "backup"
            if term or trunc:
                break
    finally:
        env.close()


@pytest.mark.parametrize(("tier", "seed"), [("easy", 1324), ("hard", 1744)])
def test_a_robot_waiting_for_traffic_keeps_its_verified_stop(tier, seed):
    """The two generated episodes the default collided in until the committed-stop fix
    (docs/experiments.md, "What the committed-stop fix fixed"): the robot stood waiting,
    standing still committed, and lost that verified wait when the QP's answer stopped
    verifying, because the search from now skipped the committed slot, where alone standing
    still was listed. They
    collided for 17 and 77 steps then; the unit test `the_candidates_after_the_committed_one_are
    _the_full_set` (filter.rs) checks the ordering itself. Run in the 0.6 s configuration the
    fix was made in: under today's default `gen-easy-mixed-1324` collides again for another
    reason, a stop short of a table leg where two movers close in (docs/experiments.md, "The
    default of 2026-12-17")."""
    task = sb.EpisodeTask(0, tier, seed, sb.parse_variant(SHORT))
    record = sb.run_task(task)
    assert not record.get("error"), record.get("error")
    assert record["collision_steps"] == 0 and not record["collided"], record
    assert record["success"], record


def test_unverified_steps_are_the_steps_no_escape_was_verified_for():
    """The benchmark's ``unverified_steps`` counts the steps whose ``info["shield_backup"]``
    says the gatekeeper found no verified escape, and ``dogleg_steps`` those it answered with
    a two-leg escape (hard seed 3783 of the held-out 2000-3999 has both with the default of
    2026-12-18, evening)."""
    assert set(UNVERIFIED_BACKUPS) == {"qp_unverified", "escape_unverified", "dogleg_unverified"}
    task = sb.EpisodeTask(0, "hard", 3783, sb.parse_variant("rdcbf"))
    record, steps = sb.run_scenario(task, sb.scenario_of(task), keep_steps=True)
    expected = sum(s["backup"] in UNVERIFIED_BACKUPS for s in steps)
    assert expected > 0 and record["unverified_steps"] == expected
    doglegs = sum(s["backup"] == "dogleg" for s in steps)
    assert doglegs > 0 and record["dogleg_steps"] == doglegs
    paper = sb.EpisodeTask(0, "hard", 3783, sb.parse_variant("rdcbf:feasibility=none"))
    assert sb.run_task(paper)["unverified_steps"] == 0


def test_explain_escapes_names_what_closed_every_way_out_and_changes_nothing():
    """At the step of ``gen-hard-pincer-2748`` (held out) where no escape verified from now,
    the shield's explanation says so and names a mover for each; asking changes no command
    (an episode replayed while asking at every step gives the same steps). With the isotropic
    velocity error: the default's speed-gain model (``eps_v_along``) verifies an escape at
    every one of these steps. Without doglegs, which the explanation does not list (they verify
    a way out at these steps too)."""
    label = "rdcbf:eps_v_along=false,backup_dogleg=false"
    task = sb.EpisodeTask(0, "hard", 2748, sb.parse_variant(label))
    scenario = sb.scenario_of(task)
    _, plain = sb.run_scenario(task, scenario, keep_steps=True)
    asked_at = range(1, 200)
    _, asked = sb.run_scenario(task, scenario, keep_steps=True, explain=asked_at)
    assert [{k: v for k, v in s.items() if k != "escapes"} for s in asked] == plain
    movers = {o["name"] for o in scenario["obstacles"] if "motion" in o}
    seen_unverified = 0
    for k in asked_at:
        escapes = asked[k - 1]["escapes"]
        assert escapes and all(e.keys() >= {"velocity", "verified", "blocker"} for e in escapes)
        skip = int(escapes[0]["committed"])
        from_now = [e["verified"] for e in escapes[skip:]]
        if asked[k - 1]["backup"] in UNVERIFIED_BACKUPS:
            seen_unverified += 1
            assert not any(from_now), k
            assert all(e["blocker"] in movers for e in escapes), k
        # A verified escape has no blocker (an unverified one without one left the workspace).
        assert all(e["blocker"] is None for e in escapes if e["verified"]), k
    assert seen_unverified > 0


def test_the_default_keeps_the_base_out_of_a_gap_between_two_streams():
    """``gen-easy-crossing-9705`` (held out): four crossers in two streams. Checked over 0.6 s
    (the default until 2026-12-17), the base stops between the streams while that verifies, the
    gap closes within the next 0.6 s and MuJoCo reports contact. Checked over the default's 1 s,
    the answer that leads into the gap is refused while a way round is open."""
    short, default = (
        sb.run_task(sb.EpisodeTask(0, "easy", 9705, sb.parse_variant(label)))
        for label in (SHORT, "rdcbf")
    )
    assert not short.get("error") and not default.get("error")
    assert short["collided"] and short["unverified_steps"] > 0
    assert not default["collided"] and default["success"]


def _closing_ring(q, radius, speed, n=12):
    """``n`` balls on a ring of ``radius`` around the base, each closing in at ``speed``."""
    balls = []
    for k in range(n):
        a = 2.0 * np.pi * k / n
        d = np.array([np.cos(a), np.sin(a), 0.0])
        centre = [q[0] + radius * d[0], q[1] + radius * d[1], 0.6]
        balls.append(_rdcbf.Obstacle.sphere(centre, 0.15, velocity=(-speed * d).tolist()))
    return balls


def test_the_qp_answer_needs_an_escape_for_the_horizon_plus_the_reserve(env):
    """A ring of balls closes in from every side. With ``backup_reserve`` 0.5 s, while some
    escape keeps clear for the horizon plus the reserve from where the QP's answer leads, the
    answer is applied (``qp_verified``, its survival that long); once only the horizon is left,
    it turns to a verified escape from now, where a filter without a reserve still applies the
    answer. The escapes from now need only the horizon here (``backup_reserve_escapes`` off:
    with it an escape that keeps the reserve would report that survival instead, its own test
    is in filter_unit.rs)."""
    q, qdot = env.robot_state()
    u_nom = np.zeros(8)
    u_nom[0] = 0.5
    zero = {"eps_v_abs": 0.0, "eps_v_rel": 0.0, "omega0": 0.0, "omega1": 0.0}
    horizon = _rdcbf.FilterParams().backup_horizon
    dt = 0.02
    extra = 0.5
    seen = set()
    for radius in (1.6, 1.8, 2.0, 2.2):
        ring = _closing_ring(q, radius, 0.9)
        reserve = make_filter(
            env.robot_description,
            make_params(
                "rdcbf", {**zero, "backup_reserve": extra, "backup_reserve_escapes": False}
            ),
        )
        plain = make_filter(
            env.robot_description, make_params("rdcbf", {**zero, "backup_reserve": 0.0})
        )
        _, r = reserve.step(q, qdot, u_nom, dt, ring)
        _, r0 = plain.step(q, qdot, u_nom, dt, ring)
        assert r0.backup == "qp_verified" and r0.backup_survival == pytest.approx(dt + horizon)
        if r.backup == "qp_verified":
            assert r.backup_survival == pytest.approx(dt + horizon + extra)
        else:
            assert r.backup == "escape" and r.backup_survival == pytest.approx(horizon)
        seen.add(r.backup)
    assert seen == {"qp_verified", "escape"}
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(safe_env.InvalidInputError, match="backup_reserve"):
            make_filter(env.robot_description, make_params("rdcbf", {"backup_reserve": bad}))
