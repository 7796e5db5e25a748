//! Fuzzing with proptest: random, extreme and non-finite inputs never make the solvers panic
//! or return NaN; the chain answers with a typed error exactly when an input is non-finite or
//! the bounds cross, and otherwise with a finite command inside the bounds.

use proptest::prelude::*;
use rdcbf::math::{Real, VectorN, NDOF};
use rdcbf::qp::{
    ActiveSetQp, ActiveSetSettings, ActiveSetStatus, ClarabelQp, ClarabelSettings, Constraints,
    QpOutcome, QpSolver,
};
use rdcbf::RdcbfError;

/// Mostly ordinary numbers, sometimes zero, tiny, huge or non-finite.
fn number() -> impl Strategy<Value = Real> + Clone {
    prop_oneof![
        20 => -3.0..3.0f64,
        2 => Just(0.0),
        1 => -1e-300..1e-300f64,
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(1e154), Just(-1e154)],
        1 => prop_oneof![Just(Real::NAN), Just(Real::INFINITY), Just(Real::NEG_INFINITY)],
    ]
}

fn finite_number() -> impl Strategy<Value = Real> + Clone {
    prop_oneof![
        20 => -3.0..3.0f64,
        2 => Just(0.0),
        1 => -1e-300..1e-300f64,
        1 => prop_oneof![Just(1e150), Just(-1e150), Just(1e12), Just(-1e12)],
    ]
}

fn vector(entry: impl Strategy<Value = Real> + Clone) -> impl Strategy<Value = VectorN> {
    prop::collection::vec(entry, NDOF).prop_map(|v| VectorN::from_column_slice(&v))
}

fn rows(
    entry: impl Strategy<Value = Real> + Clone,
    max: usize,
) -> impl Strategy<Value = Vec<(VectorN, Real)>> {
    prop::collection::vec((vector(entry.clone()), entry), 0..max)
}

fn constraints(rows: &[(VectorN, Real)]) -> Constraints {
    let mut cons = Constraints::with_capacity(rows.len());
    for (k, (a, b)) in rows.iter().enumerate() {
        cons.push(a, *b, k as u64);
    }
    cons
}

/// Bounds from two vectors: sorted per entry when `sort`, so they may or may not cross.
fn bounds(x: VectorN, y: VectorN, sort: bool) -> (VectorN, VectorN) {
    if sort {
        (x.zip_map(&y, Real::min), x.zip_map(&y, Real::max))
    } else {
        (x, y)
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn chain_never_panics_and_never_returns_nan(
        u_nom in vector(number()),
        x in vector(number()),
        y in vector(number()),
        sort in prop::bool::weighted(0.9),
        rows in rows(number(), 40),
    ) {
        let (lo, hi) = bounds(x, y, sort);
        let cons = constraints(&rows);
        let mut solver = QpSolver::default();
        let non_finite = !u_nom.iter().chain(lo.iter()).chain(hi.iter()).all(|v| v.is_finite())
            || !cons.is_finite();
        let crossed = (0..NDOF).any(|i| lo[i] > hi[i]);
        match solver.solve(&u_nom, &cons, &lo, &hi) {
            Err(RdcbfError::NonFinite { .. }) => prop_assert!(non_finite),
            Err(RdcbfError::InvalidArgument { name, .. }) => {
                prop_assert!(!non_finite && crossed && name == "lo")
            }
            Err(other) => prop_assert!(false, "unexpected error {other:?}"),
            Ok(res) => {
                prop_assert!(!non_finite && !crossed);
                prop_assert!(res.u.iter().all(|v| v.is_finite()));
                prop_assert!((0..NDOF).all(|i| lo[i] <= res.u[i] && res.u[i] <= hi[i]));
                prop_assert!(!res.max_violation.is_nan() && res.max_violation >= 0.0);
                prop_assert!(res.slack.is_finite() && res.slack >= 0.0);
                if res.outcome != QpOutcome::Relaxed {
                    prop_assert_eq!(res.slack, 0.0);
                }
            }
        }
    }

    #[test]
    fn chain_on_finite_extreme_inputs_always_answers(
        u_nom in vector(finite_number()),
        x in vector(finite_number()),
        y in vector(finite_number()),
        rows in rows(finite_number(), 40),
    ) {
        let (lo, hi) = bounds(x, y, true);
        let cons = constraints(&rows);
        let mut solver = QpSolver::default();
        match solver.solve(&u_nom, &cons, &lo, &hi) {
            Ok(res) => {
                prop_assert!(res.u.iter().all(|v| v.is_finite()));
                prop_assert!((0..NDOF).all(|i| lo[i] <= res.u[i] && res.u[i] <= hi[i]));
                prop_assert!(!res.max_violation.is_nan() && !res.slack.is_nan());
            }
            // Finite rows whose norm overflows (entries ~1e150 squared and summed).
            Err(RdcbfError::NonFinite { name, .. }) => prop_assert_eq!(name, "constraints"),
            Err(other) => prop_assert!(false, "unexpected error {other:?}"),
        }
    }

    #[test]
    fn active_set_solver_never_panics_and_returns_a_finite_point(
        x0 in vector(number()),
        x in vector(number()),
        y in vector(number()),
        sort in prop::bool::weighted(0.8),
        rows in rows(number(), 40),
        warm in any::<bool>(),
    ) {
        let (lo, hi) = bounds(x, y, sort);
        let cons = constraints(&rows);
        let settings = ActiveSetSettings { warm_start: warm, ..ActiveSetSettings::default() };
        let mut qp = ActiveSetQp::<NDOF>::with_capacity(0, settings);
        for _ in 0..2 {
            let sol = qp.solve(&x0, &cons, &lo, &hi);
            prop_assert!(sol.x.iter().all(|v| v.is_finite()));
            prop_assert!(sol.n_active <= NDOF);
            let inputs_finite = x0.iter().all(|v| v.is_finite()) && cons.is_finite()
                && lo.iter().chain(hi.iter()).all(|v| !v.is_nan());
            if !inputs_finite {
                prop_assert_eq!(sol.status, ActiveSetStatus::InvalidInput);
            }
            // The accessors are safe whatever the status.
            prop_assert!(qp.active_set(&cons).all(|(_, mu)| mu.is_finite() && mu >= 0.0));
            prop_assert!(qp.certificate(&cons).all(|(_, y)| y.is_finite() && y >= 0.0));
        }
    }

    #[test]
    fn clarabel_wrapper_never_panics_on_finite_inputs(
        x0 in vector(finite_number()),
        x in vector(finite_number()),
        y in vector(finite_number()),
        rows in rows(-3.0..3.0f64, 30),
    ) {
        let (lo, hi) = bounds(x, y, true);
        let cons = constraints(&rows);
        let mut qp = ClarabelQp::new(ClarabelSettings::default());
        let sol = qp.solve(&x0, &cons, &lo, &hi);
        prop_assert!(sol.x.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn infinite_bounds_mean_no_bound_in_the_generic_solver() {
    let mut qp = ActiveSetQp::<NDOF>::with_capacity(1, ActiveSetSettings::default());
    let mut cons = Constraints::new();
    cons.push(&VectorN::x(), 1e6, 0);
    let inf = VectorN::repeat(Real::INFINITY);
    let sol = qp.solve(&VectorN::zeros(), &cons, &-inf, &inf);
    assert_eq!(sol.status, ActiveSetStatus::Optimal);
    assert_eq!(sol.x, VectorN::x() * 1e6);
    // lo = +inf (or hi = -inf) is not a bound but an impossible one: invalid input.
    let sol = qp.solve(&VectorN::zeros(), &cons, &inf, &inf);
    assert_eq!(sol.status, ActiveSetStatus::InvalidInput);
}
