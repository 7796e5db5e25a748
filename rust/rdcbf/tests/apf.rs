//! The APF baseline against independent constructions: the repulsion equals minus the
//! finite-difference gradient of the potential (written out here from forward kinematics and
//! the point-segment query), the enclosing spheres cover their shapes (sampled points), no
//! repulsion beyond the influence distance, commands inside the velocity limits, typed errors
//! for bad parameters and inputs, and no allocation per command.

mod common;

use common::Rng;
use rdcbf::apf::{enclosing_spheres, Apf, ApfParams, CoverSphere};
use rdcbf::geometry::closest_points_point_segment;
use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState, RobotModel};
use rdcbf::math::{Matrix3, Point3, Real, Rotation3, Vector3, VectorN, NDOF};
use rdcbf::obstacle::{CuboidModel, Obstacle};
use rdcbf::RdcbfError;

crate::counting_allocator!();

/// The arm's driving posture (folded, gripper forward).
const HOME: [Real; 6] = [0.0, -2.4, 2.3, -1.5, -std::f64::consts::FRAC_PI_2, 0.0];

fn home() -> VectorN {
    let mut q = VectorN::zeros();
    q.rows_mut(2, 6).copy_from_slice(&HOME);
    q
}

fn limits() -> (VectorN, VectorN) {
    let hi = VectorN::from_column_slice(&[1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0]);
    (-hi, hi)
}

fn apf(params: ApfParams) -> Apf {
    let (lo, hi) = limits();
    Apf::new(ur5e_on_holonomic_base(), lo, hi, params).expect("valid APF")
}

/// Obstacles around the robot at home: a ball by the forearm, a post beside the base, a box
/// and a plate ahead.
fn scene() -> Vec<Obstacle> {
    let rot = *Rotation3::from_euler_angles(0.3, -0.2, 0.5).matrix();
    vec![
        Obstacle::sphere(Point3::new(0.45, 0.35, 0.75), 0.12, Vector3::zeros()).unwrap(),
        Obstacle::capsule(
            Point3::new(0.1, -0.55, 0.0),
            Point3::new(0.1, -0.55, 1.0),
            0.08,
            Vector3::zeros(),
        )
        .unwrap(),
        Obstacle::cuboid(
            Point3::new(0.75, -0.1, 0.5),
            rot,
            Vector3::new(0.15, 0.1, 0.03),
            CuboidModel::BoundingBox,
            Vector3::zeros(),
        )
        .unwrap(),
        Obstacle::plate(
            Point3::new(0.6, 0.1, 1.05),
            [Vector3::x(), Vector3::y()],
            [0.2, 0.15],
            Vector3::zeros(),
        )
        .unwrap()
        .with_safe_distance(0.01)
        .unwrap(),
    ]
}

/// The potential `sum 0.5 eta (1/d - 1/rho0)^2` written out: forward kinematics, then the
/// clearance of every (capsule, sphere) pair.
fn potential(model: &RobotModel, spheres: &[CoverSphere], p: &ApfParams, q: &VectorN) -> Real {
    let mut fk = FkState::new(model);
    model.forward(q, &mut fk).unwrap();
    let mut u = 0.0;
    for (c, [a0, a1]) in model.capsules().iter().zip(fk.capsule_segments()) {
        for s in spheres {
            let d = closest_points_point_segment(&s.center, a0, a1).d2.sqrt() - c.radius - s.radius;
            u += p.potential(d);
        }
    }
    u
}

// ---------------------------------------------------------------------------------------------
// The repulsion is the potential's negative gradient.

#[test]
fn repulsion_is_minus_the_finite_difference_gradient_of_the_potential() {
    let params = ApfParams::default();
    let mut a = apf(params);
    a.set_obstacles(&scene()).unwrap();
    let mut rng = Rng::new(7);
    let (h, mut checked) = (1e-6, 0);
    for _ in 0..200 {
        let mut q = home();
        for k in 0..NDOF {
            q[k] += rng.uniform(-0.3, 0.3);
        }
        let (rep, min_d, n_active, _) = a.repulsion(&q).unwrap();
        // The clamp makes the force flat below min_distance: compare where it is the gradient.
        if n_active == 0 || min_d < 1.5 * params.min_distance {
            continue;
        }
        checked += 1;
        let model = a.model().clone();
        for k in 0..NDOF {
            let (mut qp, mut qm) = (q, q);
            qp[k] += h;
            qm[k] -= h;
            let grad = (potential(&model, a.spheres(), &params, &qp)
                - potential(&model, a.spheres(), &params, &qm))
                / (2.0 * h);
            let tol = 1e-5 * (1.0 + grad.abs());
            assert!(
                (rep[k] + grad).abs() < tol,
                "dof {k}: J^T F = {}, -dU/dq = {} (q = {q:?})",
                rep[k],
                -grad
            );
        }
    }
    assert!(
        checked > 20,
        "only {checked} configurations had active pairs"
    );
}

#[test]
fn the_cull_keeps_min_distance_exact_below_the_influence_distance() {
    let params = ApfParams::default();
    let mut a = apf(params);
    a.set_obstacles(&scene()).unwrap();
    let model = a.model().clone();
    let mut fk = FkState::new(&model);
    let mut rng = Rng::new(5);
    for _ in 0..200 {
        let mut q = home();
        for k in 0..NDOF {
            q[k] += rng.uniform(-1.0, 1.0);
        }
        model.forward(&q, &mut fk).unwrap();
        let mut brute = Real::INFINITY;
        for (c, [a0, a1]) in model.capsules().iter().zip(fk.capsule_segments()) {
            for s in a.spheres() {
                let d = closest_points_point_segment(&s.center, a0, a1).d2.sqrt();
                brute = brute.min(d - c.radius - s.radius);
            }
        }
        let (_, min_d, _, _) = a.repulsion(&q).unwrap();
        if brute < params.influence {
            assert!((min_d - brute).abs() < 1e-12, "{min_d} != {brute}");
        } else {
            assert!(min_d <= brute + 1e-12 && min_d >= params.influence);
        }
    }
}

#[test]
fn force_is_clamped_below_min_distance_and_zero_beyond_influence() {
    let p = ApfParams::default();
    assert_eq!(p.force(p.influence), 0.0);
    assert_eq!(p.force(10.0), 0.0);
    assert_eq!(p.force(-1.0), p.force(p.min_distance));
    assert!(p.force(0.5 * p.influence) > 0.0);
    // Monotone in between.
    let f: Vec<Real> = (1..40)
        .map(|i| p.force(p.influence * i as Real / 40.0))
        .collect();
    assert!(f.windows(2).all(|w| w[0] >= w[1]));
}

// ---------------------------------------------------------------------------------------------
// The spheres cover their shapes.

fn covered(spheres: &[(Point3, Real)], x: &Point3) -> bool {
    spheres.iter().any(|(c, r)| (x - c).norm() <= r + 1e-12)
}

#[test]
fn enclosing_spheres_cover_sampled_points_of_every_shape() {
    let mut rng = Rng::new(3);
    for trial in 0..40 {
        let cell = rng.uniform(0.03, 0.3);
        let rot = Rotation3::from_euler_angles(
            rng.uniform(-3.0, 3.0),
            rng.uniform(-1.5, 1.5),
            rng.uniform(-3.0, 3.0),
        );
        let center = Point3::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), 0.5);
        let safe = if trial % 2 == 0 { 0.0 } else { 0.02 };

        // Capsule: a point of the axis plus a vector shorter than the radius.
        let (a, b, r) = (
            center,
            center + rot * Vector3::new(0.0, 0.0, rng.uniform(0.0, 1.5)),
            rng.uniform(0.0, 0.2),
        );
        let capsule = Obstacle::capsule(a, b, r, Vector3::zeros())
            .unwrap()
            .with_safe_distance(safe)
            .unwrap();
        let spheres = enclosing_spheres(&capsule, cell).unwrap();
        for _ in 0..300 {
            let t = rng.unit();
            let mut v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
            v *= (r + safe) * rng.unit().cbrt() / v.norm().max(1e-12);
            let x = a + (b - a) * t + v;
            assert!(covered(&spheres, &x), "capsule point {x:?} not covered");
        }

        // Cuboid: uniform in the box (with the safe distance: the box grown by it, roughly).
        let half = Vector3::new(
            rng.uniform(0.0, 0.6),
            rng.uniform(0.0, 0.6),
            rng.uniform(0.0, 0.3),
        );
        let cuboid = Obstacle::cuboid(
            center,
            *rot.matrix(),
            half,
            CuboidModel::Exact,
            Vector3::zeros(),
        )
        .unwrap();
        let spheres = enclosing_spheres(&cuboid, cell).unwrap();
        for _ in 0..300 {
            let local = Vector3::new(
                rng.uniform(-half.x, half.x),
                rng.uniform(-half.y, half.y),
                rng.uniform(-half.z, half.z),
            );
            let x = center + rot * local;
            assert!(covered(&spheres, &x), "cuboid point {local:?} not covered");
        }
        // Corners are the hardest points.
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let x = center + rot * Vector3::new(sx * half.x, sy * half.y, sz * half.z);
                    assert!(covered(&spheres, &x), "cuboid corner not covered");
                }
            }
        }

        // Plate: uniform in the rectangle.
        let hs = [rng.uniform(0.0, 0.7), rng.uniform(0.0, 0.7)];
        let axes = [rot * Vector3::x(), rot * Vector3::y()];
        let plate = Obstacle::plate(center, axes, hs, Vector3::zeros())
            .unwrap()
            .with_safe_distance(safe)
            .unwrap();
        let spheres = enclosing_spheres(&plate, cell).unwrap();
        for _ in 0..300 {
            let (s, t) = (rng.uniform(-hs[0], hs[0]), rng.uniform(-hs[1], hs[1]));
            let n = axes[0].cross(&axes[1]);
            let x = center + axes[0] * s + axes[1] * t + n * (safe * rng.uniform(-1.0, 1.0));
            assert!(covered(&spheres, &x), "plate point ({s}, {t}) not covered");
        }
    }
}

#[test]
fn a_sphere_is_enclosed_by_itself_grown_by_its_safe_distance() {
    let o = Obstacle::sphere(Point3::new(1.0, 2.0, 3.0), 0.2, Vector3::zeros())
        .unwrap()
        .with_safe_distance(0.05)
        .unwrap();
    let s = enclosing_spheres(&o, 0.1).unwrap();
    assert_eq!(s, vec![(Point3::new(1.0, 2.0, 3.0), 0.25)]);
}

#[test]
fn capsule_spacing_is_at_most_its_radius() {
    let o = Obstacle::capsule(
        Point3::origin(),
        Point3::new(0.0, 0.0, 1.4),
        0.12,
        Vector3::zeros(),
    )
    .unwrap();
    let s = enclosing_spheres(&o, 1.0).unwrap();
    for w in s.windows(2) {
        assert!((w[1].0 - w[0].0).norm() <= 0.12 + 1e-12);
    }
    assert_eq!(s.first().unwrap().0, Point3::origin());
    assert_eq!(s.last().unwrap().0, Point3::new(0.0, 0.0, 1.4));
}

#[test]
fn too_fine_a_cover_is_an_error_naming_obstacles() {
    let o = Obstacle::cuboid(
        Point3::origin(),
        Matrix3::identity(),
        Vector3::new(5.0, 5.0, 5.0),
        CuboidModel::Exact,
        Vector3::zeros(),
    )
    .unwrap();
    let mut a = apf(ApfParams::default());
    let e = a.set_obstacles(&[o]).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::InvalidArgument {
                name: "obstacles",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(a.n_obstacles(), 0);
}

// ---------------------------------------------------------------------------------------------
// Moving the obstacles.

#[test]
fn update_moves_the_spheres_with_their_obstacle() {
    let obstacles = scene();
    let mut a = apf(ApfParams::default());
    a.set_obstacles(&obstacles).unwrap();
    let shift = Vector3::new(0.3, -0.2, 0.1);
    let positions: Vec<Point3> = obstacles.iter().map(|o| o.position() + shift).collect();
    let velocities = vec![Vector3::x(); obstacles.len()];
    a.update_obstacles(&positions, &velocities).unwrap();
    let mut expected = Vec::new();
    for (o, p) in obstacles.iter().zip(&positions) {
        let moved = o.moved_to(p, &Vector3::zeros()).unwrap();
        expected.extend(enclosing_spheres(&moved, a.params().cell_size).unwrap());
    }
    assert_eq!(a.spheres().len(), expected.len());
    for (s, (c, r)) in a.spheres().iter().zip(&expected) {
        assert!((s.center - c).norm() < 1e-12 && (s.radius - r).abs() < 1e-15);
    }
}

#[test]
fn update_with_the_wrong_length_or_non_finite_values_names_the_argument() {
    let obstacles = scene();
    let mut a = apf(ApfParams::default());
    a.set_obstacles(&obstacles).unwrap();
    let n = obstacles.len();
    let p = vec![Point3::origin(); n];
    let v = vec![Vector3::zeros(); n];
    let before = a.spheres().to_vec();
    let e = a.update_obstacles(&p[..n - 1], &v).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::Shape {
                name: "positions",
                ..
            }
        ),
        "{e}"
    );
    let e = a.update_obstacles(&p, &v[..1]).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::Shape {
                name: "velocities",
                ..
            }
        ),
        "{e}"
    );
    let mut bad = p.clone();
    bad[1].x = Real::NAN;
    let e = a.update_obstacles(&bad, &v).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::NonFinite {
                name: "positions",
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(a.spheres(), &before[..], "a failed update moves nothing");
}

// ---------------------------------------------------------------------------------------------
// The command.

#[test]
fn no_repulsion_beyond_the_influence_distance() {
    let mut a = apf(ApfParams::default());
    let far: Vec<Obstacle> = scene()
        .iter()
        .map(|o| {
            o.moved_to(
                &(o.position() + Vector3::new(6.0, 0.0, 0.0)),
                &Vector3::zeros(),
            )
            .unwrap()
        })
        .collect();
    a.set_obstacles(&far).unwrap();
    let u_att = VectorN::from_column_slice(&[0.5, -0.3, 0.1, 0.2, -0.3, 0.0, 0.4, 0.1]);
    let (u, report) = a.command(&home(), &u_att).unwrap();
    assert_eq!(u, u_att);
    assert_eq!(report.n_active, 0);
    assert_eq!(report.repulsion, 0.0);
    assert_eq!(report.scale, 1.0);
    assert!(report.min_distance > a.params().influence);
    // Every obstacle is culled as a whole.
    assert_eq!(report.n_pairs, 0);
}

#[test]
fn without_obstacles_the_command_is_the_attractive_one() {
    let mut a = apf(ApfParams::default());
    let u_att = VectorN::repeat(0.1);
    let (u, report) = a.command(&home(), &u_att).unwrap();
    assert_eq!(u, u_att);
    assert_eq!(report.min_distance, Real::INFINITY);
    assert_eq!(report.n_pairs, 0);
}

#[test]
fn commands_stay_inside_the_velocity_limits() {
    let (lo, hi) = limits();
    let mut a = apf(ApfParams::default());
    a.set_obstacles(&scene()).unwrap();
    let mut rng = Rng::new(11);
    let mut saw_scaling = false;
    for _ in 0..300 {
        let mut q = home();
        for k in 0..NDOF {
            q[k] += rng.uniform(-0.5, 0.5);
        }
        let u_att = rng.gaussian() * 3.0;
        let (u, report) = a.command(&q, &u_att).unwrap();
        assert!(u.iter().all(|x| x.is_finite()));
        for k in 0..NDOF {
            assert!(lo[k] <= u[k] && u[k] <= hi[k], "dof {k}: {} outside", u[k]);
        }
        assert!(report.scale > 0.0 && report.scale <= 1.0);
        saw_scaling |= report.scale < 1.0;
    }
    assert!(saw_scaling);
}

#[test]
fn scaling_keeps_the_direction_of_the_base_and_of_the_arm() {
    let mut a = apf(ApfParams::default());
    let mut u_att = VectorN::zeros();
    u_att[0] = 3.0;
    u_att[1] = 1.5;
    u_att[2] = 1.0;
    u_att[4] = -6.0;
    let (u, report) = a.command(&home(), &u_att).unwrap();
    assert!((u[0] - 1.0).abs() < 1e-15 && (u[1] - 0.5).abs() < 1e-15);
    assert!((u[4] + 3.0).abs() < 1e-15 && (u[2] - 0.5).abs() < 1e-15);
    // Base by 1/3, arm by 1/2: the report gives the smaller.
    assert!((report.scale - 1.0 / 3.0).abs() < 1e-15);
}

#[test]
fn repulsion_moves_a_link_away_from_a_nearby_ball() {
    let mut a = apf(ApfParams::default());
    let q = home();
    let model = a.model().clone();
    let mut fk = FkState::new(&model);
    model.forward(&q, &mut fk).unwrap();
    let forearm = model.capsule_index("forearm").unwrap();
    let [p0, p1] = fk.capsule_segments()[forearm];
    let mid = nalgebra::center(&p0, &p1);
    let side = (p1 - p0).cross(&Vector3::z()).normalize();
    let r_link = model.capsules()[forearm].radius;
    let ball = Obstacle::sphere(mid + side * (r_link + 0.1 + 0.1), 0.1, Vector3::zeros()).unwrap();
    a.set_obstacles(&[ball]).unwrap();
    let (u, report) = a.command(&q, &VectorN::zeros()).unwrap();
    assert!(report.n_active > 0 && report.min_distance < 0.11);
    let step = q + u * 0.02;
    let (_, after, _, _) = a.repulsion(&step).unwrap();
    assert!(
        after > report.min_distance,
        "{after} <= {}",
        report.min_distance
    );
}

#[test]
fn the_degenerate_direction_still_repels() {
    // A sphere centred on a capsule's axis: the closest point is the centre itself.
    let mut a = apf(ApfParams::default());
    let model = a.model().clone();
    let fk = FkState::new(&model);
    let base = model.capsule_index("base").unwrap_or(0);
    let [p0, p1] = fk.capsule_segments()[base];
    let ball = Obstacle::sphere(p0 + (p1 - p0) * 0.25, 0.05, Vector3::zeros()).unwrap();
    a.set_obstacles(&[ball]).unwrap();
    let (u, report) = a.command(&VectorN::zeros(), &VectorN::zeros()).unwrap();
    assert!(u.iter().all(|x| x.is_finite()));
    assert!(report.repulsion > 0.0 && report.min_distance < 0.0);
}

#[test]
fn non_finite_inputs_name_the_argument() {
    let mut a = apf(ApfParams::default());
    let mut bad = VectorN::zeros();
    bad[3] = Real::NAN;
    let e = a.command(&bad, &VectorN::zeros()).unwrap_err();
    assert!(matches!(e, RdcbfError::NonFinite { name: "q", .. }), "{e}");
    let e = a.command(&VectorN::zeros(), &bad).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::NonFinite {
                name: "u_attractive",
                ..
            }
        ),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// Parameters.

#[test]
fn bad_parameters_are_errors_naming_the_field_and_value() {
    let base = ApfParams::default();
    let cases = [
        (
            ApfParams {
                influence: 0.0,
                ..base
            },
            "influence",
            "0",
        ),
        (ApfParams { gain: -2.0, ..base }, "gain", "-2"),
        (
            ApfParams {
                min_distance: Real::NAN,
                ..base
            },
            "min_distance",
            "NaN",
        ),
        (
            ApfParams {
                cell_size: Real::INFINITY,
                ..base
            },
            "cell_size",
            "inf",
        ),
        (
            ApfParams {
                min_distance: 0.5,
                influence: 0.4,
                ..base
            },
            "min_distance",
            "0.5",
        ),
    ];
    let (lo, hi) = limits();
    for (p, field, value) in cases {
        let e = p.validate().unwrap_err();
        let RdcbfError::InvalidArgument { name, reason } = &e else {
            panic!("{e:?} is not InvalidArgument");
        };
        assert_eq!(*name, field);
        assert!(reason.contains(value), "{reason} should show {value}");
        let e = Apf::new(ur5e_on_holonomic_base(), lo, hi, p).unwrap_err();
        assert!(e.to_string().contains(field));
    }
}

#[test]
fn bad_limits_are_errors_naming_them() {
    let (lo, hi) = limits();
    let p = ApfParams::default();
    let e = Apf::new(ur5e_on_holonomic_base(), hi, lo, p).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::InvalidArgument {
                name: "velocity_lo",
                ..
            }
        ),
        "{e}"
    );
    let mut nan = hi;
    nan[5] = Real::NAN;
    let e = Apf::new(ur5e_on_holonomic_base(), lo, nan, p).unwrap_err();
    assert!(
        matches!(
            e,
            RdcbfError::NonFinite {
                name: "velocity_hi",
                ..
            }
        ),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// No allocation per command.

#[test]
fn a_command_allocates_nothing() {
    let obstacles = scene();
    let mut a = apf(ApfParams::default());
    a.set_obstacles(&obstacles).unwrap();
    let positions: Vec<Point3> = obstacles.iter().map(|o| o.position()).collect();
    let velocities = vec![Vector3::zeros(); obstacles.len()];
    let (q, u_att) = (home(), VectorN::repeat(0.3));
    let before = allocations();
    let mut active = 0;
    for _ in 0..50 {
        a.update_obstacles(&positions, &velocities).unwrap();
        active += a.command(&q, &u_att).unwrap().1.n_active;
    }
    assert_eq!(allocations() - before, 0);
    assert!(active > 0);
}
