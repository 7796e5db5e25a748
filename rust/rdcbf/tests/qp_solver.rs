//! The `QpSolver` chain stage by stage: typed errors, each outcome reached on purpose, the
//! degenerate inputs (no rows, null rows, a point box, an infeasibility below the tolerance).

mod qp_support;

use qp_support::{random_qp, reference, Kind, Reference, Relaxation, Rng};
use rdcbf::math::{Real, VectorN};
use rdcbf::qp::{
    max_violation, ActiveSetSettings, ActiveSetStatus, ClarabelSettings, ClarabelStatus,
    Constraints, QpOutcome, QpSettings, QpSolver, DEFAULT_FEASIBILITY_TOLERANCE,
    DEFAULT_SLACK_PENALTY,
};
use rdcbf::RdcbfError;

fn unit_box() -> (VectorN, VectorN) {
    (VectorN::repeat(-1.0), VectorN::repeat(1.0))
}

#[test]
fn non_finite_inputs_are_typed_errors_naming_the_argument() {
    let mut solver = QpSolver::default();
    let (lo, hi) = unit_box();
    let cons = Constraints::new();
    let mut bad = VectorN::zeros();
    bad[3] = Real::NAN;
    let name = |r: rdcbf::Result<_>| match r {
        Err(RdcbfError::NonFinite { name, .. }) => name,
        other => panic!("expected NonFinite, got {other:?}"),
    };
    assert_eq!(name(solver.solve(&bad, &cons, &lo, &hi)), "u_nom");
    let mut inf = hi;
    inf[0] = Real::INFINITY;
    assert_eq!(
        name(solver.solve(&VectorN::zeros(), &cons, &lo, &inf)),
        "hi"
    );
    assert_eq!(
        name(solver.solve(&VectorN::zeros(), &cons, &-inf, &hi)),
        "lo"
    );
    let mut rows = Constraints::new();
    rows.push(&VectorN::x(), 0.0, 0);
    rows.push(&bad, 0.0, 1);
    assert_eq!(
        name(solver.solve(&VectorN::zeros(), &rows, &lo, &hi)),
        "constraints"
    );
    let mut rows = Constraints::new();
    rows.push(&VectorN::x(), Real::NEG_INFINITY, 0);
    assert_eq!(
        name(solver.solve(&VectorN::zeros(), &rows, &lo, &hi)),
        "constraints"
    );
    // Finite entries whose norm overflows.
    let mut rows = Constraints::new();
    rows.push(&VectorN::repeat(1e300), 0.0, 0);
    assert_eq!(
        name(solver.solve(&VectorN::zeros(), &rows, &lo, &hi)),
        "constraints"
    );
}

#[test]
fn crossed_bounds_are_an_invalid_argument() {
    let mut solver = QpSolver::default();
    let (mut lo, hi) = unit_box();
    lo[5] = 1.5;
    match solver.solve(&VectorN::zeros(), &Constraints::new(), &lo, &hi) {
        Err(RdcbfError::InvalidArgument { name: "lo", reason }) => {
            assert!(reason.contains("lo[5]"), "{reason}")
        }
        other => panic!("expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn bad_settings_are_rejected() {
    for settings in [
        QpSettings {
            feasibility_tolerance: 0.0,
            ..QpSettings::default()
        },
        QpSettings {
            slack_penalty: Real::INFINITY,
            ..QpSettings::default()
        },
        QpSettings {
            fallback: ClarabelSettings {
                tolerance: Real::NAN,
                ..ClarabelSettings::default()
            },
            ..QpSettings::default()
        },
    ] {
        assert!(matches!(
            QpSolver::new(settings),
            Err(RdcbfError::InvalidArgument { .. })
        ));
    }
}

#[test]
fn no_rows_clips_u_nom_into_the_box() {
    let mut solver = QpSolver::default();
    let (lo, hi) = unit_box();
    let u_nom = VectorN::from_fn(|i, _| i as Real - 3.5);
    let res = solver.solve(&u_nom, &Constraints::new(), &lo, &hi).unwrap();
    assert_eq!(res.outcome, QpOutcome::Solved);
    assert_eq!(res.u, u_nom.map(|v| v.clamp(-1.0, 1.0)));
    assert_eq!(res.n_active, 6, "six coordinates end on a bound");
    assert_eq!((res.max_violation, res.slack), (0.0, 0.0));
}

#[test]
fn feasible_u_nom_is_returned_unchanged() {
    let mut solver = QpSolver::default();
    let (lo, hi) = unit_box();
    let mut cons = Constraints::new();
    cons.push(&VectorN::repeat(1.0), -1.0, 0);
    let u_nom = VectorN::repeat(0.1);
    let res = solver.solve(&u_nom, &cons, &lo, &hi).unwrap();
    assert_eq!(res.outcome, QpOutcome::Solved);
    assert_eq!(res.u, u_nom);
    assert_eq!((res.iterations, res.n_active), (0, 0));
}

#[test]
fn a_point_box_returns_the_point() {
    let mut solver = QpSolver::default();
    let point = VectorN::from_fn(|i, _| 0.1 * i as Real);
    let mut cons = Constraints::new();
    cons.push(&VectorN::x(), -1.0, 0);
    let res = solver
        .solve(&VectorN::repeat(5.0), &cons, &point, &point)
        .unwrap();
    assert_eq!(res.outcome, QpOutcome::Solved);
    assert_eq!(res.u, point);
}

#[test]
fn null_rows_are_ignored_when_they_hold_and_relaxed_when_they_do_not() {
    let mut solver = QpSolver::default();
    let (lo, hi) = unit_box();
    let mut cons = Constraints::new();
    cons.push(&VectorN::zeros(), -1.0, 0); // 0 >= -1
    let u_nom = VectorN::repeat(0.3);
    let res = solver.solve(&u_nom, &cons, &lo, &hi).unwrap();
    assert_eq!((res.outcome, res.u), (QpOutcome::Solved, u_nom));

    cons.push(&VectorN::zeros(), 0.25, 1); // 0 >= 0.25: only the slack can meet it
    let res = solver.solve(&u_nom, &cons, &lo, &hi).unwrap();
    assert_eq!(res.outcome, QpOutcome::Relaxed);
    assert_eq!(res.fast_path, ActiveSetStatus::Infeasible);
    assert_eq!(
        res.fallback, None,
        "a null row certifies its own infeasibility"
    );
    assert!((res.u - u_nom).amax() < 1e-12);
    assert!((res.slack - 0.25).abs() < 1e-12);
    assert!((res.max_violation - 0.25).abs() < 1e-12);
}

#[test]
fn an_infeasibility_below_the_tolerance_goes_through_clarabel_to_the_relaxed_qp() {
    // u_0 >= 1e-8 and u_0 <= 0: infeasible by 1e-8, below the 1e-7 acceptance tolerance.
    // The fast path says infeasible, its certificate does not beat the tolerance, so clarabel
    // decides. Clarabel (at 1e-10) does not find a point either (on this borderline problem it
    // stops with a numerical error), and the relaxed QP trades slack for distance:
    // u_0 = s = 0.5 / (1 + rho) = 5e-7 (the row u_0 >= 1e-8 is slack).
    let mut solver = QpSolver::default();
    let (lo, hi) = unit_box();
    let mut cons = Constraints::new();
    cons.push(&VectorN::x(), 1e-8, 0);
    cons.push(&-VectorN::x(), 0.0, 1);
    let res = solver
        .solve(&VectorN::repeat(0.5), &cons, &lo, &hi)
        .unwrap();
    assert_eq!(res.fast_path, ActiveSetStatus::Infeasible);
    assert!(res.fallback.is_some_and(|s| !s.is_solved()), "{res:?}");
    assert_eq!(res.outcome, QpOutcome::Relaxed, "{res:?}");
    let expected = 0.5 / (1.0 + DEFAULT_SLACK_PENALTY);
    assert!((res.u[0] - expected).abs() < 1e-12, "{res:?}");
    assert!((res.slack - expected).abs() < 1e-12, "{res:?}");
    assert!((res.max_violation - res.slack).abs() < 1e-12);
}

#[test]
fn fallback_solves_when_the_fast_path_is_capped() {
    let settings = QpSettings {
        active_set: ActiveSetSettings {
            max_iterations: 0,
            ..ActiveSetSettings::default()
        },
        ..QpSettings::default()
    };
    let mut solver = QpSolver::new(settings).unwrap();
    let mut rng = Rng::new(31);
    let mut compared = 0;
    for i in 0..200 {
        let kind = [Kind::Feasible, Kind::Corner, Kind::Duplicated][i % 3];
        let m = rng.index(150) + 1;
        let qp = random_qp(&mut rng, kind, m);
        let res = solver.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi).unwrap();
        if res.fast_path == ActiveSetStatus::Optimal {
            // u_nom was feasible: no step needed.
            assert_eq!(res.outcome, QpOutcome::Solved);
            continue;
        }
        assert_eq!(res.fast_path, ActiveSetStatus::IterationLimit);
        assert_eq!(res.outcome, QpOutcome::SolvedByFallback, "#{i}");
        assert!(res.fallback.is_some_and(ClarabelStatus::is_solved));
        assert!(res.max_violation <= DEFAULT_FEASIBILITY_TOLERANCE);
        assert_eq!(
            res.max_violation,
            max_violation(&res.u, &qp.cons, &qp.lo, &qp.hi)
        );
        if let (Reference::Solved(u_ref), _) = reference(&qp, Relaxation::None) {
            // The fallback runs at 1e-10: interior-point accuracy on weakly active rows.
            assert!((res.u - u_ref).amax() < 1e-4, "#{i}");
            compared += 1;
        }
    }
    assert!(compared > 150);
}

#[test]
fn braking_when_every_stage_fails() {
    let settings = QpSettings {
        active_set: ActiveSetSettings {
            max_iterations: 0,
            ..ActiveSetSettings::default()
        },
        fallback: ClarabelSettings {
            max_iterations: 1,
            ..ClarabelSettings::default()
        },
        ..QpSettings::default()
    };
    let mut solver = QpSolver::new(settings).unwrap();
    let lo = VectorN::from_fn(|i, _| if i == 0 { 0.2 } else { -1.0 });
    let hi = VectorN::repeat(1.0);
    let mut cons = Constraints::new();
    cons.push(&VectorN::repeat(1.0), 3.0, 0);
    let res = solver.solve(&VectorN::zeros(), &cons, &lo, &hi).unwrap();
    assert_eq!(res.outcome, QpOutcome::Braking);
    assert_eq!(res.fast_path, ActiveSetStatus::IterationLimit);
    assert_eq!(res.fallback, Some(ClarabelStatus::MaxIterations));
    // Zero clipped into the box: u_0 = 0.2, the rest 0.
    assert_eq!(res.u, VectorN::x() * 0.2);
    assert_eq!((res.iterations, res.slack), (0, 0.0));
    assert!((res.max_violation - 2.8 / 8f64.sqrt()).abs() < 1e-12);
}

#[test]
fn every_answer_lies_in_the_box_and_reports_its_violation() {
    let mut solver = QpSolver::default();
    let mut rng = Rng::new(32);
    for i in 0..900 {
        let kind = Kind::ALL[i % Kind::ALL.len()];
        let m = rng.index(200);
        let qp = random_qp(&mut rng, kind, m);
        let res = solver.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi).unwrap();
        assert!((0..8).all(|j| qp.lo[j] <= res.u[j] && res.u[j] <= qp.hi[j]));
        assert_eq!(
            res.max_violation,
            max_violation(&res.u, &qp.cons, &qp.lo, &qp.hi)
        );
        match res.outcome {
            QpOutcome::Solved | QpOutcome::SolvedByFallback => {
                assert!(res.max_violation <= DEFAULT_FEASIBILITY_TOLERANCE);
                assert_eq!(res.slack, 0.0);
                assert!(kind.feasible());
            }
            QpOutcome::Relaxed => {
                assert!(!kind.feasible() && res.slack > 0.0);
            }
            QpOutcome::Braking => panic!("#{i}: braking on a well-posed QP"),
        }
    }
}
