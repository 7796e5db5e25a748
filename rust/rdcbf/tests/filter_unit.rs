//! Unit tests of `Filter`: each constraint family doing its job in a small closed loop, the
//! variants' use of obstacle velocity, the observer inside the filter, the report's counts,
//! every row against an independent construction (point Jacobians, the geometry queries called
//! directly, `phi` written out from the paper's equation, see docs/architecture.md "Barriers and
//! the CBF constraint"), and zero allocations per step after warm-up.

mod filter_support;

use filter_support::{
    closing_row, drawn_trap, record, record_wide, scenario_a, scenario_b, start, Recording, Rng, DT,
};
use rdcbf::filter::{BackupUse, EscapeVerdict, Filter, Limits, Report};
use rdcbf::geometry::{
    closest_points_point_segment, closest_points_segment_cuboid, closest_points_segment_rectangle,
    closest_points_segment_segment,
};
use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState, RobotModel};
use rdcbf::math::{Jacobian, Point3, Real, Vector3, VectorN, NDOF};
use rdcbf::obstacle::{CuboidModel, Obstacle, Shape};
use rdcbf::params::{Feasibility, FilterParams, Variant};
use rdcbf::qp::QpOutcome;

// ---------------------------------------------------------------------------------------------
// A counting allocator (per thread, so the harness's other threads do not count).

crate::counting_allocator!();

// ---------------------------------------------------------------------------------------------
// Helpers.

fn bounds() -> Limits {
    Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0))
}

fn new_filter(params: FilterParams, limits: Limits) -> Filter {
    Filter::new(ur5e_on_holonomic_base(), limits, params).expect("valid filter")
}

/// Parameters without the disturbance terms' constant margins (`omega0 = omega1 = 0`), so that
/// rows are exactly `dh/dq . u >= -gamma h` plus the variant's obstacle terms.
fn undisturbed(variant: Variant) -> FilterParams {
    FilterParams {
        variant,
        omega0: 0.0,
        omega1: 0.0,
        ..FilterParams::default()
    }
}

/// `phi` from the paper's equation (docs/architecture.md, "Barriers and the CBF constraint").
fn phi_reference(
    p: &FilterParams,
    h: Real,
    dh_dq: &VectorN,
    obstacle: Option<(Vector3, Vector3, Real)>,
    d_hat: &VectorN,
) -> Real {
    let mut phi = p.gamma * h;
    if let Some((dh_dp, v, eps_v)) = obstacle {
        if p.variant != Variant::Cbf {
            phi += dh_dp.dot(&v);
        }
        if matches!(p.variant, Variant::R2cbf | Variant::Rdcbf) {
            phi -= (dh_dp.x.abs() + dh_dp.y.abs() + dh_dp.z.abs()) * eps_v;
        }
    }
    if matches!(p.variant, Variant::R1cbf | Variant::Rdcbf) {
        let chi = 4.0 * p.alpha - 2.0 * p.mu - 2.0 * p.gamma;
        phi += dh_dq.dot(d_hat)
            - p.omega1.powi(2) / (2.0 * p.mu * p.beta)
            - p.beta * dh_dq.norm_squared() / chi;
    }
    phi
}

/// `w . J(point)` through the model's point Jacobian.
fn gradient(model: &RobotModel, fk: &FkState, body: usize, point: &Point3, w: &Vector3) -> VectorN {
    let mut jac = Jacobian::zeros();
    model
        .point_jacobian(fk, body, point, &mut jac)
        .expect("jacobian");
    jac.transpose() * w
}

/// The closest points `(d2, on segment, on shape)` between a segment and an obstacle's core
/// shape moved by `offset`, through the geometry queries directly.
fn closest(obs: &Obstacle, p0: &Point3, p1: &Point3, offset: &Vector3) -> (Real, Point3, Point3) {
    match &obs.shape {
        Shape::Sphere { center, .. } => {
            let c = center + offset;
            let r = closest_points_point_segment(&c, p0, p1);
            (r.d2, r.point_on_segment, c)
        }
        Shape::Capsule { a, b, .. } => {
            let r = closest_points_segment_segment(p0, p1, &(a + offset), &(b + offset));
            (r.d2, r.point_a, r.point_b)
        }
        Shape::Cuboid {
            cuboid,
            model: CuboidModel::Exact,
            ..
        } => {
            let r = closest_points_segment_cuboid(p0, p1, &cuboid.translated(offset));
            (r.d2, r.point_on_segment, r.point_on_shape)
        }
        Shape::Cuboid {
            model: CuboidModel::BoundingBox,
            core,
            ..
        } => {
            let r = closest_points_segment_rectangle(p0, p1, &core.translated(offset));
            (r.d2, r.point_on_segment, r.point_on_shape)
        }
        Shape::Plate { rect } => {
            let r = closest_points_segment_rectangle(p0, p1, &rect.translated(offset));
            (r.d2, r.point_on_segment, r.point_on_shape)
        }
    }
}

/// What the filter should build for one state, from the documented semantics.
struct Reference {
    /// The rows `(a, b)` of `a . u >= b`, in the filter's order (obstacles, self-collision,
    /// floor, joint limits, workspace).
    rows: Vec<(VectorN, Real)>,
    /// How many of them (the first ones) are obstacle rows.
    n_obstacle_rows: usize,
    /// Pairs that pass the bounding-sphere test.
    n_evaluated: usize,
    /// The smallest obstacle `h` among them.
    h_min: Real,
}

fn reference_rows(
    filter: &Filter,
    q: &VectorN,
    qdot: &VectorN,
    obstacles: &[Obstacle],
    d_hat: &VectorN,
) -> Reference {
    let (model, p, limits) = (filter.model(), *filter.params(), filter.limits());
    let (horizon, robot_horizon) = if p.variant == Variant::Cbf {
        (0.0, 0.0)
    } else {
        (p.horizon, p.robot_horizon)
    };
    let q_pred = q + qdot * robot_horizon;
    let mut fk = FkState::new(model);
    model.forward(&q_pred, &mut fk).expect("fk");
    let mut rows = Vec::new();
    let keep =
        |a: &VectorN, b: Real, null_ok: bool| a.norm() > p.min_row_norm || (null_ok && b > 0.0);
    let (mut n_evaluated, mut h_min) = (0, Real::INFINITY);
    for obs in obstacles {
        let offset = obs.velocity * horizon;
        // The obstacle at its measured and its predicted position: one sphere around both.
        let (centre, radius) = obs.bounding_sphere();
        let (centre, radius) = (centre + offset * 0.5, radius + 0.5 * offset.norm());
        let extra = p.margin + obs.safe_distance;
        for (i, cap) in model.capsules().iter().enumerate() {
            let (a0, a1) = model.capsule_endpoints(&fk, i).expect("capsule");
            let reach = 0.5 * (a1 - a0).norm() + cap.radius + extra;
            if (nalgebra::center(&a0, &a1) - centre).norm() - reach - radius > p.activation_distance
            {
                continue;
            }
            n_evaluated += 1;
            let (mut d2, mut on_link, mut on_obs) = closest(obs, &a0, &a1, &Vector3::zeros());
            if horizon > 0.0 {
                let ahead = closest(obs, &a0, &a1, &offset);
                if ahead.0 < d2 {
                    (d2, on_link, on_obs) = ahead;
                }
            }
            let big_r = cap.radius + obs.radius() + extra;
            let h = d2 - big_r * big_r;
            h_min = h_min.min(h);
            if d2.sqrt() - big_r > p.activation_distance {
                continue;
            }
            let w = (on_link - on_obs) * 2.0;
            let a = gradient(model, &fk, cap.body, &on_link, &w);
            let eps_v = p.eps_v_abs + p.eps_v_rel * obs.velocity.norm();
            let phi = phi_reference(&p, h, &a, Some((-w, obs.velocity, eps_v)), d_hat);
            if keep(&a, -phi, true) {
                rows.push((a, -phi));
            }
        }
    }
    let n_obstacle_rows = rows.len();
    if p.self_collision {
        let caps = model.capsules();
        for &(i, j) in filter.self_pairs() {
            let (a0, a1) = model.capsule_endpoints(&fk, i).expect("capsule");
            let (b0, b1) = model.capsule_endpoints(&fk, j).expect("capsule");
            let r = closest_points_segment_segment(&a0, &a1, &b0, &b1);
            let big_r = caps[i].radius + caps[j].radius + p.self_margin;
            if r.d2.sqrt() - big_r > p.activation_distance {
                continue;
            }
            let w = (r.point_a - r.point_b) * 2.0;
            let a = gradient(model, &fk, caps[i].body, &r.point_a, &w)
                - gradient(model, &fk, caps[j].body, &r.point_b, &w);
            let phi = phi_reference(&p, r.d2 - big_r * big_r, &a, None, d_hat);
            if keep(&a, -phi, false) {
                rows.push((a, -phi));
            }
        }
    }
    if p.floor {
        for (i, cap) in model.capsules().iter().enumerate() {
            let (a0, a1) = model.capsule_endpoints(&fk, i).expect("capsule");
            let low = if a0.z <= a1.z { a0 } else { a1 };
            let h = low.z - cap.radius - p.floor_margin;
            if h > p.activation_distance {
                continue;
            }
            let a = gradient(model, &fk, cap.body, &low, &Vector3::z());
            let phi = phi_reference(&p, h, &a, None, d_hat);
            if keep(&a, -phi, false) {
                rows.push((a, -phi));
            }
        }
    }
    let mut unit_rows = |k: usize, lo: Real, hi: Real| {
        let e = VectorN::from_fn(|r, _| if r == k { 1.0 } else { 0.0 });
        rows.push((e, -phi_reference(&p, q_pred[k] - lo, &e, None, d_hat)));
        rows.push((-e, -phi_reference(&p, hi - q_pred[k], &-e, None, d_hat)));
    };
    if p.joint_limits {
        for k in 0..NDOF {
            if let Some((lo, hi)) = limits.position[k] {
                unit_rows(k, lo, hi);
            }
        }
    }
    if let Some([x0, x1, y0, y1]) = limits.workspace {
        unit_rows(0, x0, x1);
        unit_rows(1, y0, y1);
    }
    Reference {
        rows,
        n_obstacle_rows,
        n_evaluated,
        h_min,
    }
}

fn close(a: Real, b: Real, tol: Real) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// The filter's rows after a step equal [`reference_rows`] (same order, 1e-10 relative).
fn assert_rows_match(filter: &Filter, q: &VectorN, qdot: &VectorN, obstacles: &[Obstacle]) {
    assert_rows_match_with(filter, q, qdot, obstacles, filter.disturbance_estimate());
}

/// As [`assert_rows_match`], the reference built with the estimate `d_hat`.
fn assert_rows_match_with(
    filter: &Filter,
    q: &VectorN,
    qdot: &VectorN,
    obstacles: &[Obstacle],
    d_hat: &VectorN,
) {
    let rows = reference_rows(filter, q, qdot, obstacles, d_hat).rows;
    let cons = filter.constraints();
    assert_eq!(cons.len(), rows.len(), "row count");
    for (k, (row, (a, b))) in cons.iter().zip(&rows).enumerate() {
        let da = (row.a - a).amax();
        assert!(
            da <= 1e-10 * (1.0 + a.amax()),
            "row {k}: a = {:?}, reference {:?}",
            row.a.as_slice(),
            a.as_slice()
        );
        assert!(
            close(row.b, *b, 1e-10),
            "row {k}: b = {}, reference {b}",
            row.b
        );
    }
}

/// The lowest point of the arm's capsule surfaces (all but the base's) above the floor.
fn arm_clearance(model: &RobotModel, fk: &mut FkState, q: &VectorN) -> Real {
    model.forward(q, fk).expect("fk");
    model
        .capsules()
        .iter()
        .enumerate()
        .filter(|(_, c)| c.body != 0)
        .map(|(i, c)| {
            let [a, b] = fk.capsule_segments()[i];
            a.z.min(b.z) - c.radius
        })
        .fold(Real::INFINITY, Real::min)
}

// ---------------------------------------------------------------------------------------------
// Obstacles.

#[test]
fn a_far_obstacle_leaves_the_command_untouched() {
    let mut f = new_filter(FilterParams::default(), bounds());
    let far = Obstacle::sphere(
        Point3::new(8.0, 3.0, 0.5),
        0.2,
        Vector3::new(-0.5, 0.0, 0.0),
    )
    .expect("sphere");
    let q = start();
    let u_nom = VectorN::from_column_slice(&[0.4, -0.2, 0.1, 0.2, -0.1, 0.3, 0.0, -0.5]);
    let (u, report) = f
        .step(&q, &VectorN::zeros(), &u_nom, &[far], DT)
        .expect("step");
    assert_eq!(u, u_nom);
    assert!(!report.intervened, "{report:?}");
    assert_eq!(report.correction, 0.0);
    assert_eq!(report.outcome, QpOutcome::Solved);
    assert_eq!((report.n_candidates, report.n_evaluated), (11, 0));
    assert_eq!(report.h_min, Real::INFINITY);
}

#[test]
fn an_obstacle_ahead_makes_the_filter_intervene_and_its_rows_hold() {
    let p = FilterParams::default();
    let mut f = new_filter(p, bounds());
    // A ball 0.2 m ahead of the base's front face, coming closer.
    let ball = Obstacle::sphere(
        Point3::new(0.7, 0.0, 0.3),
        0.1,
        Vector3::new(-0.2, 0.0, 0.0),
    )
    .expect("sphere");
    let (q, qdot) = (start(), VectorN::zeros());
    let mut u_nom = VectorN::zeros();
    u_nom[0] = 1.0;
    let (u, report) = f.step(&q, &qdot, &u_nom, &[ball], DT).expect("step");
    assert!(report.intervened && u[0] < 0.5, "u = {u:?}, {report:?}");
    assert_eq!(report.outcome, QpOutcome::Solved);
    assert_rows_match(&f, &q, &qdot, &[ball]);

    // Every obstacle barrier of the reference holds at u, and one is active.
    let reference = reference_rows(&f, &q, &qdot, &[ball], &VectorN::zeros());
    assert_eq!(report.n_evaluated, reference.n_evaluated);
    assert!(close(report.h_min, reference.h_min, 1e-12));
    assert!(
        reference.n_obstacle_rows >= 3,
        "{}",
        reference.n_obstacle_rows
    );
    let mut tightest = Real::INFINITY;
    for (a, b) in &reference.rows[..reference.n_obstacle_rows] {
        let slack = (a.dot(&u) - b) / a.norm();
        assert!(slack >= -1e-7, "row violated by {slack}");
        tightest = tightest.min(slack);
    }
    assert!(tightest.abs() < 1e-9, "no obstacle row active: {tightest}");
}

#[test]
fn cbf_ignores_the_obstacle_velocity_and_dcbf_uses_it() {
    let (q, qdot) = (start(), VectorN::zeros());
    let mut u_nom = VectorN::zeros();
    u_nom[0] = 1.0;
    let at = |v: Real| {
        Obstacle::sphere(Point3::new(1.0, 0.0, 0.3), 0.1, Vector3::new(v, 0.0, 0.0))
            .expect("sphere")
    };
    // The QP's rows alone: the gatekeeper checks its escapes against the measured motion
    // whatever the variant (over the default 1 s the approaching ball makes it escape).
    let command = |variant: Variant, v: Real| {
        let params = FilterParams {
            feasibility: Feasibility::LeastViolation,
            ..undisturbed(variant)
        };
        let mut f = new_filter(params, bounds());
        f.step(&q, &qdot, &u_nom, &[at(v)], DT).expect("step").0
    };
    assert_eq!(command(Variant::Cbf, -1.0), command(Variant::Cbf, 0.0));
    let (moving, fixed) = (command(Variant::Dcbf, -1.0), command(Variant::Dcbf, 0.0));
    assert!(moving[0] < fixed[0] - 0.1, "dcbf: {moving:?} vs {fixed:?}");

    // In a closed loop toward a ball that approaches, dcbf starts braking earlier.
    let first_intervention = |variant: Variant| {
        let mut f = new_filter(undisturbed(variant), bounds());
        let (mut q, mut centre) = (start(), Point3::new(3.5, 0.0, 0.3));
        let v = Vector3::new(-0.5, 0.0, 0.0);
        for k in 0..400 {
            let ball = Obstacle::sphere(centre, 0.1, v).expect("sphere");
            let mut u_nom = VectorN::zeros();
            u_nom[0] = 0.3;
            let (u, report) = f
                .step(&q, &VectorN::zeros(), &u_nom, &[ball], DT)
                .expect("step");
            if report.intervened {
                return k;
            }
            q += u * DT;
            centre += v * DT;
        }
        panic!("{variant:?} never intervened");
    };
    let (cbf, dcbf) = (
        first_intervention(Variant::Cbf),
        first_intervention(Variant::Dcbf),
    );
    println!("first intervention: cbf at step {cbf}, dcbf at step {dcbf}");
    assert!(dcbf + 5 < cbf, "dcbf at {dcbf}, cbf at {cbf}");
}

// ---------------------------------------------------------------------------------------------
// Joint limits and the floor.

#[test]
fn joint_limit_rows_stop_a_joint_at_its_limit() {
    let mut limits = bounds();
    let (lo, hi) = (-1.0, 1.0);
    limits.position[7] = Some((lo, hi));
    let mut f = new_filter(FilterParams::default(), limits);
    let mut q = start();
    q[7] = 0.5;
    let mut u_nom = VectorN::zeros();
    u_nom[7] = 1.0;
    let mut highest = Real::NEG_INFINITY;
    for _ in 0..300 {
        let (u, _) = f
            .step(&q, &VectorN::zeros(), &u_nom, &[], DT)
            .expect("step");
        q += u * DT;
        highest = highest.max(q[7]);
    }
    assert!(highest < hi, "joint 7 reached {highest}");
    assert!(q[7] > hi - 0.05, "joint 7 stopped at {} (limit {hi})", q[7]);

    // Without the rows the same command drives it past the limit.
    let mut free = new_filter(
        FilterParams {
            joint_limits: false,
            ..FilterParams::default()
        },
        limits,
    );
    let (u, _) = free
        .step(&q, &VectorN::zeros(), &u_nom, &[], DT)
        .expect("step");
    assert_eq!(u[7], 1.0);
}

#[test]
fn floor_rows_keep_the_arm_above_the_floor() {
    let model = ur5e_on_holonomic_base();
    let mut fk = FkState::new(&model);
    // A posture that puts the gripper through the floor ahead of the base: shoulder turned
    // forward, upper arm pointing down.
    let mut target = start();
    target[2] = std::f64::consts::PI;
    target[3] = 1.2;
    target[4] = 0.3;
    let run = |floor: bool, fk: &mut FkState| {
        let params = FilterParams {
            floor,
            self_collision: false,
            ..FilterParams::default()
        };
        let mut f = new_filter(params, bounds());
        let mut q = start();
        let mut lowest = Real::INFINITY;
        for _ in 0..400 {
            let u_nom = (target - q) * 2.0;
            let (u, _) = f
                .step(&q, &VectorN::zeros(), &u_nom, &[], DT)
                .expect("step");
            q += u * DT;
            lowest = lowest.min(arm_clearance(&model, fk, &q));
        }
        lowest
    };
    let unfiltered = run(false, &mut fk);
    assert!(
        unfiltered < -0.05,
        "the target must cross the floor: {unfiltered}"
    );
    let filtered = run(true, &mut fk);
    println!("lowest arm point: {unfiltered:.3} without floor rows, {filtered:.4} with");
    assert!(filtered >= 0.0, "the arm went {filtered} below the floor");
}

// ---------------------------------------------------------------------------------------------
// The observer inside the filter.

#[test]
fn the_observer_estimate_converges_to_a_constant_disturbance_and_reset_clears_it() {
    let mut f = new_filter(FilterParams::default(), bounds());
    let d = VectorN::from_column_slice(&[0.05, -0.1, 0.2, -0.15, 0.1, 0.0, -0.2, 0.3]);
    let (mut q, mut qdot) = (start(), VectorN::zeros());
    let u_nom = VectorN::from_column_slice(&[0.2, 0.1, 0.0, 0.0, 0.1, -0.1, 0.2, 0.0]);
    for _ in 0..200 {
        let (u, _) = f.step(&q, &qdot, &u_nom, &[], DT).expect("step");
        q += (u + d) * DT;
        qdot = u + d;
    }
    let error = (f.disturbance_estimate() - d).amax();
    assert!(error < 1e-9, "estimate off by {error}");

    f.reset();
    assert_eq!(*f.disturbance_estimate(), VectorN::zeros());
    // The first step after a reset has no previous state: the estimate stays zero.
    f.step(&q, &VectorN::zeros(), &u_nom, &[], DT)
        .expect("step");
    assert_eq!(*f.disturbance_estimate(), VectorN::zeros());
    // The second one starts estimating again.
    let (u, _) = f
        .step(&q, &VectorN::zeros(), &u_nom, &[], DT)
        .expect("step");
    let q_next = q + (u + d) * DT;
    f.step(&q_next, &VectorN::zeros(), &u_nom, &[], DT)
        .expect("step");
    assert!(f.disturbance_estimate().amax() > 0.0);
}

#[test]
fn the_shield_uses_the_estimate_projected_onto_the_disturbance_bound() {
    // A robot held in place (by a contact, say) while commanded to move: the observer reads
    // the missing motion as a disturbance, which grows past the bound omega0 the true one
    // stays within. The shield's rows use the estimate projected onto that ball; the paper's
    // filter, and the shield with `clamp_estimate = false`, the estimate as it is.
    let omega0 = 0.3;
    let q = start();
    let ball = Obstacle::sphere(
        Point3::new(0.6, 0.2, 0.4),
        0.1,
        Vector3::new(-0.2, 0.0, 0.0),
    )
    .expect("sphere");
    let u_nom = VectorN::from_column_slice(&[0.8, -0.6, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0]);
    for (feasibility, clamp, projected) in [
        (Feasibility::Backup, true, true),
        (Feasibility::Backup, false, false),
        (Feasibility::None, true, false),
    ] {
        let params = FilterParams {
            omega0,
            feasibility,
            clamp_estimate: clamp,
            ..FilterParams::default()
        };
        let mut f = new_filter(params, bounds());
        for _ in 0..40 {
            f.step(&q, &VectorN::zeros(), &u_nom, &[ball], DT)
                .expect("step");
        }
        let d_hat = *f.disturbance_estimate();
        assert!(d_hat.norm() > 2.0 * omega0, "estimate {}", d_hat.norm());
        // The rows of one more step, built from the estimate after its update.
        f.step(&q, &VectorN::zeros(), &u_nom, &[ball], DT)
            .expect("step");
        let d_hat = *f.disturbance_estimate();
        let clamped = d_hat * (omega0 / d_hat.norm());
        let used = if projected { clamped } else { d_hat };
        let other = if projected { d_hat } else { clamped };
        assert!(!f.constraints().is_empty());
        assert_rows_match_with(&f, &q, &VectorN::zeros(), &[ball], &used);
        // ... and not the other estimate's rows (the test tells the two apart).
        let rows = reference_rows(&f, &q, &VectorN::zeros(), &[ball], &other).rows;
        assert!(
            f.constraints()
                .iter()
                .zip(&rows)
                .any(|(row, (_, b))| !close(row.b, *b, 1e-6)),
            "{feasibility:?}, clamp {clamp}: the rows do not depend on the projection"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Logged closed-loop runs: report counts, rows against the reference.

fn recordings() -> Vec<Recording> {
    vec![
        record(scenario_a(), 300),
        record(scenario_b(), 300),
        record_wide(300),
    ]
}

#[test]
fn report_counts_are_consistent_on_logged_runs() {
    for rec in recordings() {
        println!("{}", filter_support::describe(&rec));
        let n_capsules = ur5e_on_holonomic_base().n_capsules();
        let mut intervened = 0;
        for s in &rec.steps {
            let r = &s.report;
            assert_eq!(r.n_candidates, s.obstacles.len() * n_capsules);
            assert!(r.n_evaluated <= r.n_candidates, "{r:?}");
            assert!(r.n_active <= r.n_constraints, "{r:?}");
            assert_eq!(r.n_constraints, s.constraints.len());
            assert!(close(r.correction, (s.u - s.u_nom).norm(), 1e-15));
            assert_eq!(
                r.intervened,
                r.correction > rec.params.intervention_tolerance
            );
            assert!(r.max_violation <= 1e-7 && r.slack == 0.0, "{r:?}");
            intervened += usize::from(r.intervened);
        }
        assert!(
            intervened > 0,
            "{}: the run never needed the filter",
            rec.scenario.name
        );
    }
}

#[test]
fn rows_and_h_min_match_an_independent_construction_on_logged_runs() {
    for rec in recordings() {
        let mut f = filter_support::filter(rec.limits, rec.params);
        let mut rows = 0;
        for s in &rec.steps {
            let (u, report) = f
                .step(&s.q, &s.qdot, &s.u_nom, &s.obstacles, s.dt)
                .expect("step");
            assert_eq!(u, s.u, "replaying the log gives the logged command");
            assert_rows_match(&f, &s.q, &s.qdot, &s.obstacles);
            let reference =
                reference_rows(&f, &s.q, &s.qdot, &s.obstacles, f.disturbance_estimate());
            assert_eq!(report.n_evaluated, reference.n_evaluated);
            assert!(
                close(report.h_min, reference.h_min, 1e-12),
                "{} vs {}",
                report.h_min,
                reference.h_min
            );
            rows += report.n_constraints;
        }
        println!("{}: {rows} rows checked", rec.scenario.name);
    }
}

// ---------------------------------------------------------------------------------------------
// No allocation in the step.

#[test]
fn the_counter_counts() {
    let before = allocations();
    let v: Vec<u8> = Vec::with_capacity(16);
    assert_eq!(allocations(), before + 1);
    drop(v);
}

#[test]
fn a_step_allocates_nothing_after_warm_up() {
    for rec in recordings() {
        let mut f = filter_support::filter(rec.limits, rec.params);
        for s in rec.steps.iter().take(20) {
            f.step(&s.q, &s.qdot, &s.u_nom, &s.obstacles, s.dt)
                .expect("step");
        }
        let before = allocations();
        let mut solved = 0;
        for s in &rec.steps {
            let (_, report) = f
                .step(&s.q, &s.qdot, &s.u_nom, &s.obstacles, s.dt)
                .expect("step");
            solved += usize::from(report.outcome == QpOutcome::Solved);
        }
        let counted = allocations() - before;
        println!(
            "{}: {counted} allocations in {} steps ({solved} on the fast path)",
            rec.scenario.name,
            rec.steps.len()
        );
        assert_eq!(
            solved,
            rec.steps.len(),
            "the log must stay on the fast path"
        );
        assert_eq!(counted, 0, "{}: {counted} allocations", rec.scenario.name);
    }
}

/// A static box centred at `(x, y)` on the floor, 1.2 m tall.
fn static_box(x: Real, y: Real, half_x: Real, half_y: Real) -> Obstacle {
    Obstacle::cuboid(
        Point3::new(x, y, 0.6),
        rdcbf::math::Matrix3::identity(),
        Vector3::new(half_x, half_y, 0.6),
        CuboidModel::Exact,
        Vector3::zeros(),
    )
    .expect("box")
}

#[test]
fn backup_direct_applies_an_unverified_escape_clear_of_structures_as_it_is() {
    // Posts close in from ahead faster than any escape verifiably outruns; a pillar stands
    // within the activation distance behind and to the left. The longest-surviving escape
    // flees back and to the right, clear of the pillar, and the QP's rows (re-solved with it
    // as nominal) bend it; `backup_direct` applies it unbent.
    let (q, qdot) = (start(), VectorN::zeros());
    let mut u_nom = VectorN::zeros();
    u_nom[0] = 0.5;
    let step = |direct: bool, obs: &[Obstacle]| {
        // The arm held, as the check assumes (`backup_arm_dodge` has its own test below).
        let p = FilterParams {
            backup_direct: direct,
            backup_arm_dodge: false,
            ..FilterParams::default()
        };
        let mut f = new_filter(p, bounds());
        let verdicts = f.explain_escapes(&q, &u_nom, obs, DT).expect("explain");
        let (u, report) = f.step(&q, &qdot, &u_nom, obs, DT).expect("step");
        (u, report, verdicts)
    };
    let base = |u: &VectorN| Vector3::new(u[0], u[1], 0.0);
    let mut open = closing_row(1.0, 0.9);
    open.push(static_box(-0.4, 0.4, 0.05, 0.05));
    let (u_qp, r_qp, verdicts) = step(false, &open);
    let (u_direct, r_direct, _) = step(true, &open);
    assert!(verdicts.iter().all(|e| !e.verdict.verified));
    for r in [&r_qp, &r_direct] {
        assert_eq!(r.backup, BackupUse::EscapeUnverified, "{r:?}");
        assert!(r.backup_survival > DT && r.backup_survival < 1.0, "{r:?}");
    }
    assert_eq!(r_qp.backup_survival, r_direct.backup_survival);
    // The direct answer is the longest-surviving escape, the arm held (no disturbance yet).
    let longest = verdicts
        .iter()
        .filter(|e| e.verdict.survival == r_direct.backup_survival)
        .map(|e| e.velocity)
        .collect::<Vec<_>>();
    assert!(
        longest.contains(&base(&u_direct)),
        "{u_direct:?} {longest:?}"
    );
    assert!(u_direct.rows(2, NDOF - 2).iter().all(|&x| x == 0.0));
    assert!(base(&u_direct).norm() > 1.0, "{u_direct:?}");
    // Through the QP it is slower; clear of the structures alone it verifies.
    assert!(
        base(&u_qp).norm() < base(&u_direct).norm() - 0.1,
        "{u_qp:?}"
    );
    let alone = step(false, &open[11..]).2;
    let clear = alone.iter().find(|e| e.velocity == base(&u_direct));
    assert!(clear.is_some_and(|e| e.verdict.verified), "{clear:?}");

    // A wall 1.2 m behind (beyond the activation distance: no rows of it) ends that escape
    // within the horizon; the QP answers as without the switch.
    let mut walled = open.clone();
    walled.push(static_box(-1.2, 0.0, 0.05, 3.0));
    let (u_qp_w, r_qp_w, _) = step(false, &walled);
    let (u_direct_w, r_direct_w, _) = step(true, &walled);
    assert_eq!((u_qp_w, r_qp_w), (u_direct_w, r_direct_w));
    assert_eq!(r_direct_w.backup, BackupUse::EscapeUnverified);
    let blocked = step(false, &walled[11..]).2;
    let escape = blocked.iter().find(|e| e.velocity == base(&u_direct));
    assert!(escape.is_some_and(|e| !e.verdict.verified), "{escape:?}");
    assert_ne!(base(&u_direct_w), base(&u_direct));

    // Where something verifies (the QP's answer, or with the default reserve a dogleg from
    // now), the switch changes nothing.
    let mut slower = closing_row(1.3, 0.8);
    slower.push(static_box(-0.4, 0.4, 0.05, 0.05));
    let (u_a, r_a, _) = step(false, &slower);
    let (u_b, r_b, _) = step(true, &slower);
    assert_eq!((u_a, r_a), (u_b, r_b));
    assert!(
        matches!(
            r_b.backup,
            BackupUse::QpVerified | BackupUse::Escape | BackupUse::Dogleg
        ),
        "{r_b:?}"
    );
}

/// `obs` one control period on, each moved by its measured velocity.
fn moved_on(obs: &[Obstacle]) -> Vec<Obstacle> {
    obs.iter()
        .map(|o| {
            o.moved_to(&(o.position() + o.velocity * DT), &o.velocity)
                .expect("moved")
        })
        .collect()
}

/// The nominal of the escape tests: the base ahead at 0.5 m/s, the arm still.
fn ahead() -> VectorN {
    let mut u = VectorN::zeros();
    u[0] = 0.5;
    u
}

/// The base velocity of the filter's answer `u` with the estimated disturbance added back: the
/// escape velocity it applied, when it applied one as it is.
fn applied_base(f: &Filter, u: &VectorN) -> Vector3 {
    let d_hat = f.disturbance_estimate();
    Vector3::new(u[0] + d_hat[0], u[1] + d_hat[1], 0.0)
}

/// Whether the search from now ranks unverified escapes by survival: none verifies (nor stops
/// short of a structure), and not every one fails at once.
fn ranks_unverified(verdicts: &[rdcbf::filter::EscapeVerdict]) -> bool {
    let none_verified = verdicts
        .iter()
        .all(|e| !e.verdict.verified && e.stop.is_none());
    none_verified && verdicts.iter().any(|e| e.verdict.survival > 0.0)
}

#[test]
fn backup_direct_movers_skips_the_structures_rows_only() {
    // Drawn traps: a closing row of posts, a mover from the side, pillars around the robot.
    // Where the direct escape is applied without the option, the option keeps it exactly when
    // the QP is infeasible or the escape keeps every row of every moving obstacle (the rows
    // rebuilt here independently of the filter); otherwise it answers as without the direct
    // escape (the second QP solve).
    let (q, qdot) = (start(), VectorN::zeros());
    let mut u_nom = VectorN::zeros();
    u_nom[0] = 0.5;
    let step = |direct: bool, movers: bool, obs: &[Obstacle]| {
        // Without the graded search's doglegs, which answer before the direct escape in some
        // of these traps (their own test is below).
        let p = FilterParams {
            backup_direct: direct,
            backup_direct_movers: movers,
            backup_graded_dogleg: false,
            ..FilterParams::default()
        };
        let mut f = new_filter(p, bounds());
        f.step(&q, &qdot, &u_nom, obs, DT).expect("step")
    };
    let reference = new_filter(FilterParams::default(), bounds());
    let mut rng = Rng::new(7);
    let (mut unchanged, mut kept, mut bent, mut infeasible) = (0, 0, 0, 0);
    for _ in 0..400 {
        let mut obs = drawn_trap(&mut rng);
        for _ in 0..rng.index(3) {
            let (x, y) = (rng.uniform(-1.0, 0.2), rng.uniform(-0.9, 0.9));
            if x.hypot(y) > 0.55 {
                obs.push(static_box(x, y, 0.05, 0.05));
            }
        }
        let (u_a, r_a) = step(true, false, &obs);
        let (u_b, r_b) = step(true, true, &obs);
        let (u_c, r_c) = step(false, false, &obs);
        if (u_a, r_a) == (u_c, r_c) {
            // The direct escape did not apply: nor does the option change anything.
            assert_eq!((u_b, r_b), (u_a, r_a));
            unchanged += 1;
            continue;
        }
        assert_eq!(r_a.backup, BackupUse::EscapeUnverified, "{r_a:?}");
        let moving = obs[..12].to_vec();
        let rows = reference_rows(&reference, &q, &qdot, &moving, &VectorN::zeros());
        let worst = rows.rows[..rows.n_obstacle_rows]
            .iter()
            .map(|(a, b)| a.dot(&u_a) - b)
            .fold(Real::INFINITY, Real::min);
        if worst.abs() < 1e-6 {
            continue;
        }
        if r_a.qp_infeasible() {
            assert_eq!((u_b, r_b), (u_a, r_a));
            infeasible += 1;
        } else if worst > 0.0 {
            assert_eq!((u_b, r_b), (u_a, r_a), "keeps the movers' rows by {worst}");
            kept += 1;
        } else {
            assert_eq!((u_b, r_b), (u_c, r_c), "breaks a mover's row by {worst}");
            bent += 1;
        }
    }
    println!("{unchanged} unchanged, {kept} kept, {bent} bent, {infeasible} infeasible");
    assert!(
        kept > 0 && bent > 0 && infeasible > 0,
        "{kept} {bent} {infeasible}"
    );
}

#[test]
fn backup_hysteresis_keeps_the_committed_unverified_escape_within_its_bonus() {
    // Drawn traps (a closing row of posts, a mover from the side; no structures, so the direct
    // escape applies): two steps, the obstacles moved on between them. At the second, with no
    // escape verified, the answer is the escape the rule picks from the independently
    // reported verdicts: the committed one (the first slot) ranks `backup_hysteresis` longer.
    let h = 0.1;
    let mut rng = Rng::new(11);
    let (mut held, mut switched, mut plain) = (0, 0, 0);
    for _ in 0..300 {
        let obs = drawn_trap(&mut rng);
        // (The hysteresis ranks the longest-surviving escapes, which backup_graded and the
        // dogleg search come before.)
        let p = FilterParams {
            backup_hysteresis: h,
            backup_graded: false,
            backup_dogleg: false,
            ..FilterParams::default()
        };
        let mut f = new_filter(p, bounds());
        let (q, qdot) = (start(), VectorN::zeros());
        let u_nom = ahead();
        let (u1, _) = f.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
        let q2 = q + u1 * DT;
        let moved = moved_on(&obs);
        let verdicts = f.explain_escapes(&q2, &u_nom, &moved, DT).expect("explain");
        let (u2, r2) = f.step(&q2, &u1, &u_nom, &moved, DT).expect("step");
        // (The QP's answer may still verify from the next state; an escape that fails at once
        // everywhere goes to the least-penetration rule.)
        if !ranks_unverified(&verdicts) || r2.backup == BackupUse::QpVerified {
            continue;
        }
        assert_eq!(r2.backup, BackupUse::EscapeUnverified, "{r2:?}");
        assert!(verdicts[0].committed);
        let rank = |k: usize, bonus: Real| {
            let s = verdicts[k].verdict.survival;
            (
                if s > 0.0 { s + bonus } else { s },
                verdicts[k].verdict.clearance,
            )
        };
        let pick = |bonus: Real| {
            (1..verdicts.len()).fold(0, |best, k| {
                if rank(k, 0.0) > rank(best, if best == 0 { bonus } else { 0.0 }) {
                    k
                } else {
                    best
                }
            })
        };
        let chosen = verdicts[pick(h)].velocity;
        let applied = applied_base(&f, &u2);
        assert!(
            (applied - chosen).norm() < 1e-9,
            "{applied:?} against {chosen:?}: {verdicts:?}"
        );
        if pick(0.0) == pick(h) {
            plain += 1;
        } else if pick(h) == 0 {
            held += 1;
        } else {
            switched += 1;
        }
    }
    println!("{held} held by the bonus, {plain} as without it, {switched} other");
    assert!(held > 0 && plain > 0, "{held} {plain}");
}

#[test]
fn backup_graded_prefers_the_escape_verified_under_the_largest_share_of_the_bounds() {
    // Drawn traps with no escape verified under the full bounds (no structures, so the direct
    // escape applies): the answer is, among the escapes that verify under the largest share of
    // the bounds (1/2, 1/4, 1/8) that any does, the longest-surviving under the full bounds.
    // Which escapes verify under a share is asked of filters whose parameters carry that share
    // of every uncertainty (eps_v, turn, along-error, acceleration), not of the graded search.
    let (q, qdot) = (start(), VectorN::zeros());
    let u_nom = ahead();
    // (The dogleg search comes before the graded one.)
    let full = FilterParams {
        backup_graded: false,
        backup_dogleg: false,
        ..FilterParams::default()
    };
    let scaled = |s: Real| FilterParams {
        eps_v_abs: full.eps_v_abs * s,
        eps_v_rel: full.eps_v_rel * s,
        backup_turn: full.backup_turn * s,
        backup_path_turn: full.backup_path_turn * s,
        backup_accel_scale: full.backup_accel_scale * s,
        ..full
    };
    let mut rng = Rng::new(23);
    let mut at_share = [0usize; 4];
    let mut changed = 0;
    for _ in 0..400 {
        let obs = drawn_trap(&mut rng);
        let graded = FilterParams {
            backup_graded: true,
            ..full
        };
        let mut f = new_filter(graded, bounds());
        let verdicts = f.explain_escapes(&q, &u_nom, &obs, DT).expect("explain");
        let (u, r) = f.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
        let mut plain = new_filter(full, bounds());
        let (u_plain, r_plain) = plain.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
        if !ranks_unverified(&verdicts) || r.backup == BackupUse::QpVerified {
            // Nothing for the graded search to decide: the answer is the plain one.
            assert_eq!((u, r), (u_plain, r_plain));
            continue;
        }
        let shares = [0.5, 0.25, 0.125];
        let shrunk: Vec<_> = shares
            .iter()
            .map(|&s| {
                let g = new_filter(scaled(s), bounds());
                let e = g.explain_escapes(&q, &u_nom, &obs, DT).expect("explain");
                assert_eq!(e.len(), verdicts.len());
                e
            })
            .collect();
        // What explain_escapes reports of each escape: the largest share it verifies under.
        for (k, e) in verdicts.iter().enumerate() {
            let want = (0..3)
                .find(|&l| shrunk[l][k].verdict.verified)
                .map(|l| shares[l]);
            assert_eq!(e.graded_share, want, "escape {k}");
        }
        let mut expected = None;
        for (level, shrunk) in shrunk.iter().enumerate() {
            // The first of the best in the search's order (ties: symmetric traps).
            let key = |k: usize| (verdicts[k].verdict.survival, verdicts[k].verdict.clearance);
            let best = (0..verdicts.len())
                .filter(|&k| shrunk[k].verdict.verified)
                .fold(None, |best: Option<usize>, k| match best {
                    Some(b) if key(k) <= key(b) => Some(b),
                    _ => Some(k),
                });
            if let Some(k) = best {
                expected = Some((level, k));
                break;
            }
        }
        let Some((level, k)) = expected else {
            // Nothing verifies even under an eighth: the ranking by survival alone.
            assert_eq!((u, r), (u_plain, r_plain));
            at_share[3] += 1;
            continue;
        };
        at_share[level] += 1;
        assert_eq!(r.backup, BackupUse::EscapeUnverified, "{r:?}");
        let applied = applied_base(&f, &u);
        let chosen = verdicts[k].velocity;
        assert!(
            (applied - chosen).norm() < 1e-9,
            "share {level}: {applied:?} against {chosen:?}: {verdicts:?}"
        );
        changed += usize::from(u != u_plain);
    }
    println!("verified at 1/2, 1/4, 1/8, none: {at_share:?}; {changed} differ from the plain");
    assert!(at_share[0] > 0 && changed > 0, "{at_share:?} {changed}");
}

#[test]
fn backup_structures_first_ranks_a_structures_penetration_before_a_movers() {
    // Drawn scenes where every escape fails at once and the QP is infeasible: the robot inside
    // the clearance of a pillar and of a mover coming at it. The least-penetration escape
    // answers (unless the QP's answer penetrates less): with `backup_structures_first` the one
    // with the least penetration of the structures, then of the movers, by the parts
    // `explain_escapes` reports; without it, the least of both at once.
    let (q, qdot) = (start(), VectorN::zeros());
    let u_nom = ahead();
    let mut rng = Rng::new(31);
    let (mut ranked, mut differ, mut qp) = (0, 0, 0);
    for _ in 0..600 {
        let mut obs = Vec::new();
        let angle = rng.uniform(0.0, std::f64::consts::TAU);
        let r = rng.uniform(0.35, 0.6);
        obs.push(static_box(r * angle.cos(), r * angle.sin(), 0.05, 0.05));
        let other = angle + rng.uniform(1.5, 4.7);
        let d = rng.uniform(0.45, 0.8);
        let centre = Point3::new(d * other.cos(), d * other.sin(), rng.uniform(0.3, 0.9));
        let speed = rng.uniform(0.3, 0.9);
        let velocity = Vector3::new(-other.cos(), -other.sin(), 0.0) * speed;
        obs.push(Obstacle::sphere(centre, rng.uniform(0.1, 0.2), velocity).expect("sphere"));
        let mut answers = Vec::new();
        for first in [false, true] {
            let p = FilterParams {
                backup_structures_first: first,
                ..FilterParams::default()
            };
            let mut f = new_filter(p, bounds());
            let verdicts = f.explain_escapes(&q, &u_nom, &obs, DT).expect("explain");
            let (u, report) = f.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
            let applied = applied_base(&f, &u);
            answers.push((verdicts, u, report, applied));
        }
        let (verdicts, _, report, _) = &answers[0];
        let at_once = verdicts.iter().all(|e| e.verdict.survival <= 0.0);
        if !(at_once && report.qp_infeasible()) {
            assert_eq!(
                answers[0].1, answers[1].1,
                "the option changes nothing else"
            );
            continue;
        }
        for (first, (verdicts, _, report, applied)) in [false, true].into_iter().zip(&answers) {
            assert_eq!(report.backup, BackupUse::EscapeUnverified, "{report:?}");
            let key = |k: usize| {
                let e = &verdicts[k].penetration;
                if first {
                    (e.structures, e.movers)
                } else {
                    (e.total, 0.0)
                }
            };
            let least = (1..verdicts.len()).fold(0, |b, k| if key(k) < key(b) { k } else { b });
            let candidate = verdicts
                .iter()
                .position(|e| (e.velocity - applied).norm() < 1e-9);
            match candidate {
                Some(k) => {
                    assert_eq!(key(k), key(least), "first {first}: {k} against {least}");
                    ranked += 1;
                }
                // The QP's answer, which penetrated less than the least-penetration escape.
                None => qp += 1,
            }
        }
        differ += usize::from(answers[0].1 != answers[1].1);
    }
    println!(
        "{ranked} ranked answers, {qp} QP answers, {differ} scenes where the option changes it"
    );
    assert!(ranked > 20 && differ > 0, "{ranked} {qp} {differ}");
}

/// One step from rest (`start()`, the nominal `ahead()`) into the trap `obs`, with the default
/// parameters and with `off`.
struct TrapStep {
    /// The default filter after its step (its `dogleg()`, a next step).
    f: Filter,
    /// The escapes its search from now checked, before the step.
    verdicts: Vec<EscapeVerdict>,
    /// The default filter's answer.
    on: (VectorN, Report),
    /// The answer with `off`.
    off: (VectorN, Report),
}

fn trap_step(obs: &[Obstacle], off: FilterParams) -> TrapStep {
    let (q, qdot, u_nom) = (start(), VectorN::zeros(), ahead());
    let mut f = new_filter(FilterParams::default(), bounds());
    let verdicts = f.explain_escapes(&q, &u_nom, obs, DT).expect("explain");
    let on = f.step(&q, &qdot, &u_nom, obs, DT).expect("step");
    let mut g = new_filter(off, bounds());
    let off = g.step(&q, &qdot, &u_nom, obs, DT).expect("step");
    TrapStep {
        f,
        verdicts,
        on,
        off,
    }
}

#[test]
fn the_graded_search_takes_a_dogleg_at_a_share_where_no_straight_escape_verifies() {
    // Drawn traps where nothing verifies under the full bounds. The graded search goes through
    // the shares 1/2, 1/4, 1/8 of every obstacle's uncertainty; at each one it takes the
    // straight escape verified under it if there is one, else a dogleg verified under it. A
    // dogleg's first leg is applied as it is (`dogleg_unverified`), and the filter without
    // doglegs never answers so.
    let off = FilterParams {
        backup_graded_dogleg: false,
        ..FilterParams::default()
    };
    let mut rng = Rng::new(7);
    let (mut graded, mut straight_at_half) = (0, 0);
    for _ in 0..400 {
        let obs = drawn_trap(&mut rng);
        let TrapStep {
            f,
            verdicts,
            on: (u, r),
            off: (_, r_off),
        } = trap_step(&obs, off);
        assert_ne!(r_off.backup, BackupUse::DoglegUnverified);
        let best_share = verdicts
            .iter()
            .filter_map(|e| e.graded_share)
            .fold(0.0, Real::max);
        if best_share >= 0.5 && !verdicts.iter().any(|e| e.verdict.verified) {
            // A straight escape verifies under half the bounds: it comes before any dogleg.
            straight_at_half += 1;
            assert_ne!(r.backup, BackupUse::DoglegUnverified, "{r:?}");
        }
        if r.backup != BackupUse::DoglegUnverified {
            continue;
        }
        graded += 1;
        assert!(
            best_share < 0.5,
            "a dogleg where a straight escape verifies at 1/2"
        );
        assert!(verdicts
            .iter()
            .all(|e| !e.verdict.verified && e.stop.is_none()));
        let path = f.dogleg().expect("the dogleg applied");
        assert!(path.switch.is_finite() && (path.then - path.first).norm() > 1e-9);
        assert!(
            (applied_base(&f, &u) - path.first).norm() < 1e-12,
            "{u:?} {path:?}"
        );
        assert!(r.backup.escaped() && r_off.backup != BackupUse::Dogleg);
    }
    println!("{graded} graded doglegs, {straight_at_half} straight escapes at half the bounds");
    assert!(
        graded > 3 && straight_at_half > 3,
        "{graded} {straight_at_half}"
    );
}

#[test]
fn backup_dogleg_turns_or_waits_where_no_straight_escape_verifies() {
    // Drawn traps (posts closing in, a sphere from the side). Where no straight or braking
    // escape verifies, the dogleg search may find a path that drives (or stands) at one escape
    // velocity for a whole number of control periods and then at another: the filter applies
    // its first leg as it is, a verified escape, where the filter without doglegs falls back to
    // an unverified one. Everywhere else the switch changes nothing. One step later, with the
    // obstacles moved on as measured, most answers are still verified.
    let (q, u_nom) = (start(), ahead());
    let off = FilterParams {
        backup_dogleg: false,
        ..FilterParams::default()
    };
    let mut rng = Rng::new(41);
    let (mut turned, mut waited, mut kept, mut none) = (0, 0, 0, 0);
    for _ in 0..300 {
        let obs = drawn_trap(&mut rng);
        let TrapStep {
            mut f,
            verdicts,
            on: (u, r),
            off: (u_off, r_off),
        } = trap_step(&obs, off);
        let straight = verdicts
            .iter()
            .any(|e| e.verdict.verified || e.stop.is_some());
        if r.backup == BackupUse::DoglegUnverified {
            // A dogleg verified under a share of the bounds only (the graded search's; the
            // next test): nothing straight verifies here either.
            assert!(!straight && f.dogleg().is_some());
            continue;
        }
        let Some(path) = f.dogleg() else {
            assert_eq!((u, r), (u_off, r_off));
            none += usize::from(!straight && r.backup != BackupUse::QpVerified);
            continue;
        };
        assert!(!straight, "a dogleg where a straight escape verifies");
        assert_eq!(r.backup, BackupUse::Dogleg, "{r:?}");
        assert_ne!(r_off.backup, BackupUse::Escape, "{r_off:?}");
        assert!(r_off.backup != BackupUse::QpVerified);
        // The first leg, applied as it is (no disturbance estimate yet), for whole periods.
        assert!(
            (applied_base(&f, &u) - path.first).norm() < 1e-12,
            "{u:?} {path:?}"
        );
        assert!(u.rows(2, NDOF - 2).iter().all(|&x| x == 0.0));
        let periods = path.switch / DT;
        assert!(periods >= 1.0 - 1e-9 && (periods - periods.round()).abs() < 1e-9);
        assert!((path.then - path.first).norm() > 1e-9);
        if path.first.norm() < 1e-12 {
            waited += 1;
        } else {
            turned += 1;
        }
        // One period on, every obstacle moved by its velocity, the robot by the command.
        let moved = moved_on(&obs);
        let q2 = q + u * DT;
        let (_, r2) = f.step(&q2, &u, &u_nom, &moved, DT).expect("step");
        kept += usize::from(matches!(
            r2.backup,
            BackupUse::Escape | BackupUse::Dogleg | BackupUse::QpVerified
        ));
    }
    println!(
        "{turned} turned, {waited} waited, {kept} verified a period on; {none} with no dogleg"
    );
    let doglegs = turned + waited;
    assert!(
        doglegs > 3 && 2 * kept > doglegs && none > 5,
        "{turned} {waited} {kept} {none}"
    );
}

#[test]
fn backup_arm_dodge_pins_the_escapes_base_and_lets_the_arm_keep_its_rows() {
    // Drawn traps with a sphere closing on the arm at its height. Where the filter without the
    // option applies an unverified escape as it is (the arm held: no disturbance estimate yet),
    // the option applies the same base velocity, to the bit, and the arm's joints chosen by
    // the QP: never a larger violation of the obstacle rows (rebuilt here independently of the
    // filter, in units of `u`) than the held arm's, the held escape itself when it keeps every row, and in some
    // traps a strictly smaller one.
    let (q, qdot) = (start(), VectorN::zeros());
    let u_nom = ahead();
    let step = |dodge: bool, obs: &[Obstacle]| {
        let p = FilterParams {
            backup_arm_dodge: dodge,
            ..FilterParams::default()
        };
        let mut f = new_filter(p, bounds());
        f.step(&q, &qdot, &u_nom, obs, DT).expect("step")
    };
    let reference = new_filter(FilterParams::default(), bounds());
    let model = reference.model();
    let mut fk = FkState::new(model);
    model.forward(&q, &mut fk).expect("fk");
    let last = model.n_capsules() - 1;
    let (e0, e1) = model.capsule_endpoints(&fk, last).expect("capsule");
    let hand = nalgebra::center(&e0, &e1);
    // The largest violation in units of `u`, as the least-violation QP measures it.
    let worst = |rows: &[(VectorN, Real)], u: &VectorN| {
        rows.iter()
            .map(|(a, b)| (b - a.dot(u)) / a.norm())
            .fold(0.0, Real::max)
    };
    let mut rng = Rng::new(23);
    let (mut applied, mut held_clear, mut dodged) = (0, 0, 0);
    for _ in 0..400 {
        let mut obs = drawn_trap(&mut rng);
        let angle = rng.uniform(-3.1, 3.1);
        let distance = rng.uniform(0.3, 0.5);
        let offset = Vector3::new(angle.cos(), angle.sin(), 0.0) * distance;
        let speed = rng.uniform(0.3, 0.9);
        obs.push(
            Obstacle::sphere(
                hand + offset,
                rng.uniform(0.05, 0.12),
                -offset * (speed / distance),
            )
            .expect("sphere"),
        );
        let (u_off, r_off) = step(false, &obs);
        let (u_on, r_on) = step(true, &obs);
        let unverified = matches!(
            r_off.backup,
            BackupUse::EscapeUnverified | BackupUse::DoglegUnverified
        );
        let held = u_off.rows(2, NDOF - 2).iter().all(|&x| x == 0.0);
        if !(unverified && held) {
            // Nothing applied as it is: the option changes nothing.
            assert_eq!((u_on, r_on), (u_off, r_off));
            continue;
        }
        assert_eq!(r_on.backup, r_off.backup);
        assert_eq!(
            (u_on[0], u_on[1]),
            (u_off[0], u_off[1]),
            "{u_on:?} {u_off:?}"
        );
        let rows = reference_rows(&reference, &q, &qdot, &obs, &VectorN::zeros());
        let obstacle_rows = &rows.rows[..rows.n_obstacle_rows];
        let (before, after) = (worst(obstacle_rows, &u_off), worst(obstacle_rows, &u_on));
        assert!(after <= before + 1e-7, "{after} > {before}: {u_on:?}");
        applied += 1;
        if worst(&rows.rows, &u_off) <= 1e-9 {
            assert!((u_on - u_off).norm() < 1e-9, "{u_on:?} {u_off:?}");
            held_clear += 1;
        } else if after < before - 1e-3 {
            dodged += 1;
        }
    }
    println!("{applied} applied as they are: {held_clear} with every row kept, {dodged} dodged");
    assert!(applied > 0 && dodged > 0, "{applied} {held_clear} {dodged}");
}

#[test]
fn backup_reserve_escapes_applies_the_first_escape_that_keeps_the_reserve() {
    // Drawn traps, with the rows closing from farther away than in the trap tests so that some
    // escapes verify. With `backup_reserve_escapes`, where the QP's answer does not verify,
    // the escape applied is the first in the search's order that verifies for the horizon
    // plus the reserve (asked of a filter whose own horizon is that long), reported with that
    // survival; where none does, the answer is the one without the switch.
    let (q, qdot) = (start(), VectorN::zeros());
    let u_nom = ahead();
    let on = FilterParams::default();
    assert!(on.backup_reserve_escapes && on.backup_reserve > 0.0);
    let off = FilterParams {
        backup_reserve_escapes: false,
        ..on
    };
    let long = FilterParams {
        backup_horizon: off.backup_horizon + off.backup_reserve,
        backup_reserve: 0.0,
        ..off
    };
    let mut rng = Rng::new(29);
    let (mut kept, mut changed) = (0, 0);
    for _ in 0..400 {
        let mut obs = drawn_trap(&mut rng);
        // Move the whole scene away by up to a metre: from some distances the row closes in
        // after the horizon but before the reserve runs out.
        let shift = Vector3::new(rng.uniform(0.0, 1.0), 0.0, 0.0);
        obs = obs
            .iter()
            .map(|o| {
                o.moved_to(&(o.position() + shift), &o.velocity)
                    .expect("moved")
            })
            .collect();
        let mut f_on = new_filter(on, bounds());
        let mut f_off = new_filter(off, bounds());
        let mine = f_on.explain_escapes(&q, &u_nom, &obs, DT).expect("explain");
        let (u_on, r_on) = f_on.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
        let (u_off, r_off) = f_off.step(&q, &qdot, &u_nom, &obs, DT).expect("step");
        let longer = new_filter(long, bounds())
            .explain_escapes(&q, &u_nom, &obs, DT)
            .expect("explain");
        // The explanation's own `keeps_reserve` is the longer filter's verdict.
        assert_eq!(mine.len(), longer.len());
        for (m, l) in mine.iter().zip(&longer) {
            assert_eq!(m.velocity, l.velocity);
            assert_eq!(
                m.keeps_reserve,
                l.verdict.verified || l.stop.is_some(),
                "{m:?}"
            );
        }
        let first = longer
            .iter()
            .find(|e| e.verdict.verified || e.stop.is_some());
        match first {
            Some(e) if r_off.backup != BackupUse::QpVerified => {
                assert_eq!(r_on.backup, BackupUse::Escape, "{r_on:?}");
                if r_on.backup_survival == off.backup_horizon {
                    // The herding rule answered first, the same with and without the switch.
                    assert_eq!((u_on, r_on), (u_off, r_off));
                    continue;
                }
                assert_eq!(r_on.backup_survival, long.backup_horizon, "{r_on:?}");
                let applied = applied_base(&f_on, &u_on);
                assert!(
                    (applied - e.velocity).norm() < 1e-9,
                    "{applied:?} against {:?}",
                    e.velocity
                );
                kept += 1;
                changed += usize::from(u_on != u_off);
            }
            _ => assert_eq!((u_on, r_on), (u_off, r_off)),
        }
    }
    println!("{kept} escapes kept the reserve, {changed} differ from the answer without it");
    assert!(kept > 0 && changed > 0, "{kept} {changed}");
}
