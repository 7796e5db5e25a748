//! The slack-relaxed QP: on infeasible random QPs the chain returns `Relaxed`, and its `u` and
//! slack match clarabel solving `min |u - u_nom|² + rho s²` s.t. `a_k . u + s >= b_k`,
//! `s >= 0`, `lo <= u <= hi` with the slack as a ninth variable (the chain instead scales the
//! slack by `sqrt(rho)` and solves a projection in N = 9 with its own active-set code).
//!
//! As written, clarabel's objective is dominated by `rho s²`, so its `u` is only accurate to
//! about `sqrt(gap rho s²)`; the reference therefore solves again in the shift from its first
//! slack (see `Relaxation::Refined`). At `rho = 1e2` and `1e4` that reaches 1e-6 everywhere.
//! At the default `rho = 1e6` the multipliers are about `2 rho s ~ 1e7`, and clarabel's
//! feasibility tolerance alone moves its `u` by ~1e-6; there `u` must agree to 1e-6 unless
//! clarabel's `u` is provably worse (its cost with the least feasible slack is higher), the
//! slack must agree to 1e-6, and the active-set solution's KKT conditions are checked directly.

mod qp_support;

use qp_support::{random_qp, reference, relaxed_cost, Kind, Qp, Reference, Relaxation, Rng};
use rdcbf::math::{Real, VectorN, NDOF};
use rdcbf::qp::{
    max_violation, ActiveSetQp, ActiveSetSettings, ActiveSetStatus, ConstraintId, Constraints,
    QpOutcome, QpSettings, QpSolver, Vector, DEFAULT_SLACK_PENALTY,
};

const SOLUTION_TOLERANCE: Real = 1e-6;
/// KKT residual (in units of x) of the relaxed solution. A stationarity residual `r` means
/// `x` is the exact projection of `x0 + r`, hence within `|r|` of the optimum; the residual
/// itself is rounding in `sum mu a` with multipliers up to `2 sqrt(rho) s' ~ 1e6` here.
const KKT_TOLERANCE: Real = 1e-7;
/// The same residual relative to the size of the terms that cancel, `max(1, sum mu |a|)`.
const KKT_RELATIVE_TOLERANCE: Real = 1e-13;

#[derive(Default)]
struct Summary {
    compared: usize,
    clarabel_worse: usize,
    unrefined_failed: usize,
    max_du: Real,
    max_ds: Real,
    max_slack: Real,
    max_kkt: Real,
    max_relative_kkt: Real,
}

/// The scaled relaxed problem built here from the QP (rows `[a, 1/sqrt(rho)] . x >= b`,
/// `x = (u, sqrt(rho) s)`), solved by the N = 9 active-set solver; returns `x` and the largest
/// KKT residual (feasibility, stationarity, complementarity, in units of x) and the
/// stationarity residual relative to `max(1, sum mu |a|)`.
fn relaxed_kkt(qp: &Qp, rho: Real) -> (Vector<9>, Real, Real) {
    let c = 1.0 / rho.sqrt();
    let mut rows = Constraints::<9>::new();
    for r in qp.cons.iter() {
        rows.push(
            &Vector::<9>::from_fn(|i, _| if i < NDOF { r.a[i] } else { c }),
            r.b,
            r.tag,
        );
    }
    let x0 = Vector::<9>::from_fn(|i, _| if i < NDOF { qp.u_nom[i] } else { 0.0 });
    let lo = Vector::<9>::from_fn(|i, _| if i < NDOF { qp.lo[i] } else { 0.0 });
    let hi = Vector::<9>::from_fn(|i, _| if i < NDOF { qp.hi[i] } else { Real::INFINITY });
    let mut fast = ActiveSetQp::<9>::with_capacity(256, ActiveSetSettings::default());
    let sol = fast.solve(&x0, &rows, &lo, &hi);
    assert_eq!(sol.status, ActiveSetStatus::Optimal);
    let mut g = sol.x - x0;
    let mut complementarity: Real = 0.0;
    let mut size: Real = 1.0;
    for (id, mu) in fast.active_set(&rows) {
        assert!(mu >= 0.0);
        size += mu
            * match id {
                ConstraintId::Row(k) => rows.norms()[k],
                _ => 1.0,
            };
        match id {
            ConstraintId::Row(k) => {
                let r = rows.row(k).unwrap();
                g -= r.a * mu;
                complementarity = complementarity.max((r.a.dot(&sol.x) - r.b).abs() / r.norm);
            }
            ConstraintId::Lower(i) => {
                g[i] -= mu;
                complementarity = complementarity.max((sol.x[i] - lo[i]).abs());
            }
            ConstraintId::Upper(i) => {
                g[i] += mu;
                complementarity = complementarity.max((hi[i] - sol.x[i]).abs());
            }
        }
    }
    let kkt = max_violation(&sol.x, &rows, &lo, &hi)
        .max(g.amax())
        .max(complementarity);
    (sol.x, kkt, g.amax() / size)
}

/// Runs the chain on infeasible QPs and compares with clarabel. With `strict`, `u` must agree
/// with the refined reference wherever that reached full accuracy; otherwise a disagreement is
/// allowed where clarabel's `u` has the higher least-slack cost.
fn check_relaxed_against_clarabel(rho: Real, problems: usize, seed: u64, strict: bool) -> Summary {
    let mut rng = Rng::new(seed);
    let settings = QpSettings {
        slack_penalty: rho,
        ..QpSettings::default()
    };
    let mut chain = QpSolver::with_capacity(256, settings).unwrap();
    let kinds = [
        Kind::InfeasiblePair,
        Kind::InfeasibleBox,
        Kind::InfeasibleTriple,
    ];
    let mut sum = Summary::default();
    let mut failures = Vec::new();
    for i in 0..problems {
        let kind = kinds[i % kinds.len()];
        let m = rng.index(201);
        let qp = random_qp(&mut rng, kind, m);
        let res = chain.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi).unwrap();
        if res.outcome != QpOutcome::Relaxed {
            failures.push(format!("#{i} {kind:?}: outcome {:?}", res.outcome));
            continue;
        }
        // The fast path certifies these clearly infeasible problems (gaps >= 1e-3) and solves
        // the relaxed QP itself.
        if res.fallback.is_some() {
            failures.push(format!(
                "#{i} {kind:?}: clarabel was needed ({:?})",
                res.fallback
            ));
        }
        sum.max_slack = sum.max_slack.max(res.slack);

        // The unrefined solve's slack is accurate.
        match reference(&qp, Relaxation::Unscaled(rho)) {
            (Reference::Solved(_), s_unrefined) => {
                let ds = (res.slack - s_unrefined).abs();
                sum.max_ds = sum.max_ds.max(ds);
                if ds > SOLUTION_TOLERANCE {
                    failures.push(format!("#{i} {kind:?} m={m}: |s - s_clarabel| = {ds:e}"));
                }
            }
            (Reference::Infeasible, _) => failures.push(format!("#{i}: relaxed QP infeasible?")),
            (Reference::Other(_), _) => sum.unrefined_failed += 1,
        }
        // The refined solve, wherever clarabel reaches its full accuracy on it (otherwise there
        // is nothing to compare with).
        if let (Reference::Solved(u_ref), s_ref) = reference(&qp, Relaxation::Refined(rho)) {
            sum.compared += 1;
            let (du, ds) = ((res.u - u_ref).amax(), (res.slack - s_ref).abs());
            sum.max_ds = sum.max_ds.max(ds);
            let worse = relaxed_cost(&qp, &u_ref, rho) >= relaxed_cost(&qp, &res.u, rho);
            if du > SOLUTION_TOLERANCE && !strict && worse {
                sum.clarabel_worse += 1;
            } else {
                sum.max_du = sum.max_du.max(du);
                if du > SOLUTION_TOLERANCE || ds > SOLUTION_TOLERANCE {
                    failures.push(format!("#{i} {kind:?} m={m}: |du| = {du:e}, |ds| = {ds:e}"));
                }
            }
        }

        // The chain's answer is the N = 9 active-set solution, which satisfies KKT.
        // (a cold N = 9 solve here, the chain's is warm-started: rounding differs)
        let (x, kkt, relative) = relaxed_kkt(&qp, rho);
        sum.max_kkt = sum.max_kkt.max(kkt);
        sum.max_relative_kkt = sum.max_relative_kkt.max(relative);
        assert!(kkt <= KKT_TOLERANCE, "#{i}: KKT residual {kkt:e}");
        assert!(
            relative <= KKT_RELATIVE_TOLERANCE,
            "#{i}: relative KKT residual {relative:e}"
        );
        assert!((x.fixed_rows::<NDOF>(0) - res.u).amax() <= KKT_TOLERANCE);
        assert!((x[NDOF] / rho.sqrt() - res.slack).abs() <= KKT_TOLERANCE);

        // The relaxed rows hold, the bounds hold exactly, and the reported violation is that
        // of the original rows.
        for row in qp.cons.iter() {
            assert!(row.a.dot(&res.u) + res.slack >= row.b - 1e-7 * row.norm.max(1.0));
        }
        assert!((0..NDOF).all(|j| qp.lo[j] <= res.u[j] && res.u[j] <= qp.hi[j]));
        assert!(
            res.slack > 0.0,
            "#{i}: an infeasible QP needs a positive slack"
        );
        assert_eq!(
            res.max_violation,
            max_violation(&res.u, &qp.cons, &qp.lo, &qp.hi)
        );
    }
    println!(
        "rho = {rho:e}: {problems} infeasible QPs, largest slack {:.3}; clarabel refined at full accuracy on {}: \
         max |u - u_ref| = {:.3e} (excluding {} where clarabel's u costs more), max |s - s_ref| = {:.3e}; \
         unrefined clarabel failed {} times; max KKT residual {:.3e} (relative {:.3e})",
        sum.max_slack, sum.compared, sum.max_du, sum.clarabel_worse, sum.max_ds, sum.unrefined_failed, sum.max_kkt,
        sum.max_relative_kkt
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures[..failures.len().min(20)].join("\n")
    );
    sum
}

#[test]
fn relaxed_qp_matches_clarabel_with_moderate_penalties() {
    for (rho, seed) in [(1e2, 8), (1e4, 9)] {
        let sum = check_relaxed_against_clarabel(rho, 600, seed, true);
        assert!(
            sum.compared >= 594,
            "only {} full-accuracy references",
            sum.compared
        );
    }
}

#[test]
fn relaxed_qp_matches_clarabel_with_the_default_penalty() {
    let sum = check_relaxed_against_clarabel(DEFAULT_SLACK_PENALTY, 1500, 7, false);
    // The comparison must not be vacuous.
    assert!(
        sum.compared >= 1000,
        "only {} full-accuracy references",
        sum.compared
    );
    assert!(sum.clarabel_worse <= sum.compared / 10);
}

#[test]
fn contradictory_pair_splits_the_difference() {
    // u_0 >= 1 and u_0 <= 0: the relaxed optimum has u_0 = 1/2 and s = 1/2 for any rho
    // large enough that the slack is cheaper than moving further... solve it by hand:
    // cost u_0² + rho s² with u_0 + s >= 1, -u_0 + s >= 0 gives u_0 = 1/2, s = 1/2 when both
    // rows bind, for every rho > 0 (the two rows pin s >= max(1 - u_0, u_0) >= 1/2).
    let mut cons = Constraints::new();
    cons.push(&VectorN::x(), 1.0, 0);
    cons.push(&-VectorN::x(), 0.0, 1);
    let (lo, hi) = (VectorN::repeat(-2.0), VectorN::repeat(2.0));
    for rho in [1.0, 1e3, 1e6, 1e9] {
        let settings = QpSettings {
            slack_penalty: rho,
            ..QpSettings::default()
        };
        let mut chain = QpSolver::new(settings).unwrap();
        let res = chain.solve(&VectorN::zeros(), &cons, &lo, &hi).unwrap();
        assert_eq!(res.outcome, QpOutcome::Relaxed);
        assert!((res.u[0] - 0.5).abs() < 1e-9, "rho {rho}: u = {}", res.u);
        assert!(
            (res.slack - 0.5).abs() < 1e-9,
            "rho {rho}: s = {}",
            res.slack
        );
        assert!(res.u.rows(1, 7).amax() < 1e-12);
        assert!((res.max_violation - 0.5).abs() < 1e-9);
    }
}
