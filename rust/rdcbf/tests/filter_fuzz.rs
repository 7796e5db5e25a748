//! Fuzzing `Filter::new` and `Filter::step` with proptest: random and extreme states, commands,
//! periods, obstacles (huge, tiny, overlapping the robot, moving fast) and parameters. Neither
//! ever panics; `step` answers either with a finite command inside the velocity bounds and a
//! finite report, or with a typed error that names the bad argument; non-finite inputs are
//! always reported as such, naming the argument.

use proptest::prelude::*;
use rdcbf::filter::{Filter, Limits};
use rdcbf::kinematics::ur5e_on_holonomic_base;
use rdcbf::math::{Matrix3, Point3, Real, Rotation3, Vector3, VectorN, NDOF};
use rdcbf::obstacle::{CuboidModel, Obstacle};
use rdcbf::params::{Feasibility, FilterParams, ParamValue, Variant};
use rdcbf::RdcbfError;

/// Every parameter name `FilterParams::validate` may report.
const PARAMETER_NAMES: [&str; 26] = [
    "gamma",
    "alpha",
    "beta",
    "mu",
    "omega0",
    "omega1",
    "eps_v_abs",
    "eps_v_rel",
    "horizon",
    "robot_horizon",
    "margin",
    "activation_distance",
    "self_margin",
    "floor_margin",
    "min_row_norm",
    "intervention_tolerance",
    "backup_horizon",
    "backup_margin",
    "backup_buffer",
    "backup_turn",
    "backup_stop_share",
    "backup_band_share",
    "backup_accel_scale",
    "backup_reserve",
    "backup_path_turn",
    "backup_hysteresis",
];

/// Mostly ordinary magnitudes in `[-scale, scale]`, sometimes zero, tiny or large.
fn finite(scale: Real) -> impl Strategy<Value = Real> + Clone {
    prop_oneof![
        20 => -scale..scale,
        2 => Just(0.0),
        1 => -1e-300..1e-300f64,
        1 => prop_oneof![Just(1e6), Just(-1e6), Just(1e3 * scale), Just(-1e3 * scale)],
    ]
}

fn non_finite() -> impl Strategy<Value = Real> + Clone {
    prop_oneof![
        Just(Real::NAN),
        Just(Real::INFINITY),
        Just(Real::NEG_INFINITY)
    ]
}

fn vector(entry: impl Strategy<Value = Real> + Clone) -> impl Strategy<Value = VectorN> {
    prop::collection::vec(entry, NDOF).prop_map(|v| VectorN::from_column_slice(&v))
}

fn vector3(entry: impl Strategy<Value = Real> + Clone) -> impl Strategy<Value = Vector3> {
    (entry.clone(), entry.clone(), entry).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Near the robot (which starts at the origin), sometimes far.
fn position() -> impl Strategy<Value = Point3> {
    prop_oneof![
        8 => (-1.5..1.5f64, -1.5..1.5f64, -0.3..1.5f64).prop_map(|(x, y, z)| Point3::new(x, y, z)),
        1 => vector3(-1e4..1e4f64).prop_map(Point3::from),
    ]
}

/// Sizes from tiny to huge (a sphere that swallows the robot).
fn size() -> impl Strategy<Value = Real> {
    prop_oneof![
        8 => 0.01..0.6f64,
        1 => Just(0.0),
        1 => 1e-12..1e-6f64,
        1 => 5.0..1e3f64,
    ]
}

fn rotation() -> impl Strategy<Value = Matrix3> {
    (-3.2..3.2f64, -1.6..1.6f64, -3.2..3.2f64)
        .prop_map(|(r, p, y)| *Rotation3::from_euler_angles(r, p, y).matrix())
}

/// A valid obstacle of any kind, with its velocity and safe distance.
fn obstacle() -> impl Strategy<Value = Obstacle> {
    let velocity = vector3(finite(2.0));
    let kind = prop_oneof![
        (position(), size()).prop_map(|(c, r)| (0, c, c, r, Matrix3::identity(), [r; 3])),
        (position(), position(), size()).prop_map(|(a, b, r)| (
            1,
            a,
            b,
            r,
            Matrix3::identity(),
            [r; 3]
        )),
        (
            position(),
            rotation(),
            size(),
            size(),
            size(),
            any::<bool>()
        )
            .prop_map(|(c, rot, x, y, z, exact)| (
                if exact { 2 } else { 3 },
                c,
                c,
                0.0,
                rot,
                [x, y, z]
            )),
        (position(), rotation(), size(), size()).prop_map(|(c, rot, x, y)| (
            4,
            c,
            c,
            0.0,
            rot,
            [x, y, 0.0]
        )),
    ];
    (kind, velocity, 0.0..0.3f64).prop_map(|((k, a, b, r, rot, half), v, safe)| {
        let o = match k {
            0 => Obstacle::sphere(a, r, v),
            1 => Obstacle::capsule(a, b, r, v),
            2 | 3 => Obstacle::cuboid(
                a,
                rot,
                Vector3::new(half[0], half[1], half[2]),
                if k == 2 {
                    CuboidModel::Exact
                } else {
                    CuboidModel::BoundingBox
                },
                v,
            ),
            _ => Obstacle::plate(
                a,
                [rot.column(0).into_owned(), rot.column(1).into_owned()],
                [half[0], half[1]],
                v,
            ),
        };
        o.and_then(|o| o.with_safe_distance(safe))
            .expect("valid obstacle data")
    })
}

/// How many switches (`bool` fields) `FilterParams` has.
const SWITCHES: usize = 13;

/// A random setting of every switch.
fn switches() -> impl Strategy<Value = [bool; SWITCHES]> {
    prop::array::uniform13(any::<bool>())
}

/// The names of the switches (`bool` fields), in `FilterParams::names()` order.
fn switch_names() -> Vec<&'static str> {
    let p = FilterParams::default();
    FilterParams::names()
        .into_iter()
        .filter(|n| matches!(p.get(n), Some(ParamValue::Bool(_))))
        .collect()
}

/// `p` with the switches of [`switch_names`] set from `s`, in that order.
fn switched(mut p: FilterParams, s: [bool; SWITCHES]) -> FilterParams {
    for (name, on) in switch_names().into_iter().zip(s) {
        p.set(name, ParamValue::Bool(on)).expect("a switch");
    }
    p
}

#[test]
fn the_fuzz_sets_every_switch() {
    // Each of `switched`'s inputs sets one switch of its own, and there is one per switch.
    let names = switch_names();
    assert_eq!(names.len(), SWITCHES, "{names:?}");
    let bools = |p: &FilterParams| -> Vec<bool> {
        names
            .iter()
            .map(|n| p.get(n) == Some(ParamValue::Bool(true)))
            .collect()
    };
    let off = switched(FilterParams::default(), [false; SWITCHES]);
    assert!(bools(&off).iter().all(|b| !b));
    let mut seen = [false; SWITCHES];
    for k in 0..SWITCHES {
        let mut s = [false; SWITCHES];
        s[k] = true;
        let set = bools(&switched(FilterParams::default(), s));
        let on: Vec<usize> = (0..SWITCHES).filter(|&i| set[i]).collect();
        assert_eq!(on.len(), 1, "input {k} sets {on:?}");
        seen[on[0]] = true;
    }
    assert!(seen.iter().all(|&b| b));
}

/// Valid parameters of every variant, with random families switched on or off.
fn valid_params() -> impl Strategy<Value = FilterParams> {
    (
        prop::sample::select(Variant::ALL.to_vec()),
        (0.5..10.0f64, 0.0..0.5f64, 0.0..0.3f64, 0.05..1.5f64),
        (0.0..2.0f64, 0.0..4.0f64, 0.0..0.1f64, 0.0..1.0f64),
        switches(),
        prop::sample::select(Feasibility::ALL.to_vec()),
    )
        .prop_map(
            |(
                variant,
                (gamma, horizon, robot_horizon, act),
                (w0, w1, eps, rel),
                flags,
                feasibility,
            )| {
                let p = FilterParams {
                    variant,
                    feasibility,
                    gamma,
                    horizon,
                    robot_horizon,
                    activation_distance: act,
                    omega0: w0,
                    omega1: w1,
                    eps_v_abs: eps,
                    eps_v_rel: rel,
                    // alpha, mu and beta chosen to satisfy the theorem for these gammas.
                    alpha: 50.0,
                    mu: 40.0,
                    beta: 10.0 + w0 * w0 * 100.0,
                    ..FilterParams::default()
                };
                switched(p, flags)
            },
        )
}

/// Any parameters: each field sometimes out of its domain or breaking the theorem.
fn any_params() -> impl Strategy<Value = FilterParams> {
    let value = || {
        prop_oneof![
            8 => 0.0..100.0f64,
            1 => -10.0..0.0f64,
            1 => Just(0.0),
            1 => non_finite(),
        ]
    };
    (
        prop::sample::select(Variant::ALL.to_vec()),
        prop::collection::vec(value(), 26),
        switches(),
        prop::sample::select(Feasibility::ALL.to_vec()),
    )
        .prop_map(|(variant, v, flags, feasibility)| FilterParams {
            variant,
            feasibility,
            backup_horizon: v[16],
            backup_margin: v[17],
            backup_buffer: v[18],
            backup_turn: v[19],
            backup_stop_share: v[20],
            backup_band_share: v[21],
            backup_accel_scale: v[22],
            backup_reserve: v[23],
            backup_path_turn: v[24],
            backup_hysteresis: v[25],
            gamma: v[0],
            alpha: v[1],
            beta: v[2],
            mu: v[3],
            omega0: v[4],
            omega1: v[5],
            eps_v_abs: v[6],
            eps_v_rel: v[7],
            horizon: v[8],
            robot_horizon: v[9],
            margin: v[10],
            activation_distance: v[11],
            self_margin: v[12],
            floor_margin: v[13],
            min_row_norm: v[14],
            intervention_tolerance: v[15],
            ..switched(FilterParams::default(), flags)
        })
}

/// Velocity bounds with `lo <= hi` (sometimes equal), optional joint ranges and workspace.
fn valid_limits() -> impl Strategy<Value = Limits> {
    (
        vector(0.0..3.0f64),
        vector(0.0..3.0f64),
        prop::collection::vec(prop::option::of((-4.0..0.0f64, 0.01..4.0f64)), NDOF),
        prop::option::of((-5.0..-0.1f64, 0.1..5.0f64, -5.0..-0.1f64, 0.1..5.0f64)),
    )
        .prop_map(|(a, b, ranges, ws)| {
            let mut limits = Limits::velocity(-a, b);
            for (k, r) in ranges.into_iter().enumerate() {
                limits.position[k] = r.map(|(lo, w)| (lo, lo + w));
            }
            limits.workspace = ws.map(|(x0, x1, y0, y1)| [x0, x1, y0, y1]);
            limits
        })
}

/// One step's inputs: `q`, `qdot`, `u_nom`, obstacles, `dt`.
type StepInput = (VectorN, VectorN, VectorN, Vec<Obstacle>, Real);

fn step_input() -> impl Strategy<Value = StepInput> {
    (
        vector(finite(3.0)),
        vector(finite(3.0)),
        vector(finite(5.0)),
        prop::collection::vec(obstacle(), 0..8),
        prop_oneof![8 => 1e-3..0.1f64, 1 => 1e-9..1e-3f64, 1 => 0.1..100.0f64],
    )
}

/// What a step may legitimately fail with on finite inputs: nothing but typed errors naming
/// an argument or the observer state the arguments drive out of range.
fn assert_typed(e: &RdcbfError) {
    match e {
        RdcbfError::NonFinite { name, .. } | RdcbfError::InvalidArgument { name, .. } => {
            assert!(
                ["q", "qdot", "u_nom", "dt", "d_hat"].contains(name),
                "unexpected argument name in {e}"
            );
        }
        other => panic!("unexpected error kind: {other}"),
    }
}

/// A successful step's command is finite and inside the bounds, and its report is finite.
fn assert_sound(filter: &Filter, u: &VectorN, report: &rdcbf::filter::Report) {
    let l = filter.limits();
    for k in 0..NDOF {
        assert!(u[k].is_finite(), "u = {u:?}");
        assert!(
            l.velocity_lo[k] <= u[k] && u[k] <= l.velocity_hi[k],
            "u[{k}] = {} outside [{}, {}]",
            u[k],
            l.velocity_lo[k],
            l.velocity_hi[k]
        );
    }
    assert!(report.correction.is_finite() && report.correction >= 0.0);
    assert!(
        report.slack.is_finite() && report.slack >= 0.0,
        "{report:?}"
    );
    assert!(report.max_violation.is_finite(), "{report:?}");
    assert!(!report.h_min.is_nan(), "{report:?}");
    assert!(report.n_evaluated <= report.n_candidates, "{report:?}");
    assert!(
        report.n_active <= report.n_constraints + 2 * NDOF + 1,
        "{report:?}"
    );
    assert_eq!(report.n_constraints, filter.constraints().len());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn new_accepts_valid_and_names_invalid_parameters(params in any_params(), limits in valid_limits()) {
        match Filter::new(ur5e_on_holonomic_base(), limits, params) {
            Ok(f) => prop_assert!(f.params().validate().is_ok()),
            Err(RdcbfError::InvalidArgument { name, .. }) | Err(RdcbfError::NonFinite { name, .. }) => {
                prop_assert!(PARAMETER_NAMES.contains(&name), "unexpected name {name}");
                prop_assert!(params.validate().is_err());
            }
            Err(RdcbfError::Parameters(msg)) => {
                prop_assert!(params.variant.disturbance_term(), "{msg}");
                prop_assert!(
                    ["mu", "alpha", "beta"].iter().any(|n| msg.contains(n)),
                    "the message names no parameter: {msg}"
                );
            }
            Err(other) => prop_assert!(false, "unexpected error {other}"),
        }
    }

    #[test]
    fn new_names_bad_limits(
        lo in vector(-3.0..3.0f64),
        hi in vector(-3.0..3.0f64),
        k in 0..NDOF,
        bad in non_finite(),
        which in 0..4usize,
    ) {
        let mut limits = Limits::velocity(lo, hi);
        let expected = match which {
            0 => { limits.velocity_lo[k] = bad; "velocity_lo" }
            1 => { limits.velocity_hi[k] = bad; "velocity_hi" }
            2 => { limits.position[k] = Some((1.0, bad)); "position" }
            _ => { limits.workspace = Some([0.0, bad, 0.0, 1.0]); "workspace" }
        };
        // Crossed velocity bounds are reported too, under `velocity_lo`.
        let crossed = (0..NDOF).any(|i| lo[i] > hi[i]);
        match Filter::new(ur5e_on_holonomic_base(), limits, FilterParams::default()) {
            Err(RdcbfError::NonFinite { name, .. }) | Err(RdcbfError::InvalidArgument { name, .. }) => {
                prop_assert!(name == expected || (crossed && name == "velocity_lo"),
                    "got {name}, expected {expected}");
            }
            other => prop_assert!(false, "bad limits accepted: {:?}", other.map(|_| ())),
        }
    }

    #[test]
    fn step_never_panics_and_answers_soundly(
        params in valid_params(),
        limits in valid_limits(),
        inputs in prop::collection::vec(step_input(), 1..4),
    ) {
        let mut f = Filter::new(ur5e_on_holonomic_base(), limits, params).expect("valid");
        for (q, qdot, u_nom, obstacles, dt) in &inputs {
            match f.step(q, qdot, u_nom, obstacles, *dt) {
                Ok((u, report)) => assert_sound(&f, &u, &report),
                Err(e) => assert_typed(&e),
            }
        }
    }

    #[test]
    fn step_on_ordinary_inputs_always_answers(
        params in valid_params(),
        limits in valid_limits(),
        q in vector(-2.0..2.0f64),
        u_nom in vector(-3.0..3.0f64),
        obstacles in prop::collection::vec(obstacle(), 0..8),
        steps in 1..4usize,
    ) {
        // Physical magnitudes: the filter must not fail, whatever it meets.
        let mut f = Filter::new(ur5e_on_holonomic_base(), limits, params).expect("valid");
        let mut q = q;
        for _ in 0..steps {
            let (u, report) = f.step(&q, &VectorN::zeros(), &u_nom, &obstacles, 0.02)
                .map_err(|e| TestCaseError::fail(format!("{e}")))?;
            assert_sound(&f, &u, &report);
            q += u * 0.02;
        }
    }

    #[test]
    fn non_finite_inputs_are_named(
        (q, qdot, u_nom, obstacles, dt) in step_input(),
        which in 0..4usize,
        k in 0..NDOF,
        bad in non_finite(),
        warm in any::<bool>(),
    ) {
        let mut f = Filter::new(
            ur5e_on_holonomic_base(),
            Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0)),
            FilterParams::default(),
        ).expect("valid");
        if warm {
            // A previous step, so the observer would update.
            let _ = f.step(&VectorN::zeros(), &VectorN::zeros(), &VectorN::zeros(), &[], 0.02);
        }
        let before = *f.disturbance_estimate();
        let (mut q, mut qdot, mut u_nom, mut dt) = (q, qdot, u_nom, dt);
        let expected = match which {
            0 => { q[k] = bad; "q" }
            1 => { qdot[k] = bad; "qdot" }
            2 => { u_nom[k] = bad; "u_nom" }
            _ => { dt = bad; "dt" }
        };
        match f.step(&q, &qdot, &u_nom, &obstacles, dt) {
            Err(RdcbfError::NonFinite { name, .. }) => prop_assert_eq!(name, expected),
            other => prop_assert!(false, "expected NonFinite({expected}), got {:?}", other.map(|r| r.0)),
        }
        prop_assert_eq!(*f.disturbance_estimate(), before, "a rejected step changed the observer");
    }

    #[test]
    fn non_positive_periods_are_named(dt in prop_oneof![Just(0.0), Just(-0.0), -10.0..0.0f64]) {
        let mut f = Filter::new(
            ur5e_on_holonomic_base(),
            Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0)),
            FilterParams::default(),
        ).expect("valid");
        let r = f.step(&VectorN::zeros(), &VectorN::zeros(), &VectorN::zeros(), &[], dt);
        prop_assert!(matches!(r, Err(RdcbfError::InvalidArgument { name: "dt", .. })), "{r:?}");
    }

    #[test]
    fn obstacles_with_non_finite_data_are_rejected_at_construction(
        c in position(),
        v in vector3(-2.0..2.0f64),
        k in 0..3usize,
        bad in non_finite(),
        kind in 0..4usize,
    ) {
        let mut v_bad = v;
        v_bad[k] = bad;
        let axes = [Vector3::x(), Vector3::y()];
        let half = Vector3::new(0.1, 0.2, 0.3);
        let r = match kind {
            0 => Obstacle::sphere(c, 0.1, v_bad),
            1 => Obstacle::capsule(c, c + Vector3::z(), 0.1, v_bad),
            2 => Obstacle::cuboid(c, Matrix3::identity(), half, CuboidModel::BoundingBox, v_bad),
            _ => Obstacle::plate(c, axes, [0.1, 0.2], v_bad),
        };
        prop_assert!(matches!(r, Err(RdcbfError::NonFinite { name: "velocity", .. })), "{r:?}");

        let mut c_bad = c;
        c_bad[k] = bad;
        let r = match kind {
            0 => Obstacle::sphere(c_bad, 0.1, v),
            1 => Obstacle::capsule(c, c_bad, 0.1, v),
            2 => Obstacle::cuboid(c_bad, Matrix3::identity(), half, CuboidModel::Exact, v),
            _ => Obstacle::plate(c_bad, axes, [0.1, 0.2], v),
        };
        let names: &[&str] = &["center", "b"];
        prop_assert!(
            matches!(&r, Err(RdcbfError::NonFinite { name, .. }) if names.contains(name)),
            "{r:?}"
        );
        let r = match kind {
            0 => Obstacle::sphere(c, bad, v),
            1 => Obstacle::capsule(c, c, -1.0, v),
            2 => Obstacle::cuboid(c, Matrix3::identity(), Vector3::new(0.1, bad, 0.1), CuboidModel::Exact, v),
            _ => Obstacle::plate(c, axes, [bad, 0.2], v),
        };
        prop_assert!(r.is_err(), "{r:?}");
    }
}
