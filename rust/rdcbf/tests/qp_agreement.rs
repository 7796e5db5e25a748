//! The fast active-set QP against clarabel on 10,800 random QPs (n = 8, m = 0..=200): the same
//! solution within 1e-6 and the same feasibility verdict, on feasible, near-degenerate and
//! infeasible problems. Also checks the fast path's KKT conditions and infeasibility
//! certificates directly, and the whole `QpSolver` chain on the same problems.

mod qp_support;

use qp_support::{random_qp, reference, Kind, Qp, Reference, Relaxation, Rng};
use rdcbf::math::{Real, VectorN, NDOF};
use rdcbf::qp::{
    max_violation, ActiveSetQp, ActiveSetSettings, ActiveSetStatus, ClarabelQp, ClarabelSettings,
    ClarabelStatus, ConstraintId, QpOutcome, QpSolver,
};
use std::collections::BTreeMap;

const PROBLEMS: usize = 10_800;
const SOLUTION_TOLERANCE: Real = 1e-6;
/// KKT residuals of the fast path, in units of u.
const KKT_TOLERANCE: Real = 1e-9;

#[derive(Default, Debug)]
struct Tally {
    problems: usize,
    verdict_mismatches: usize,
    construction_mismatches: usize,
    reference_failures: usize,
    max_difference: Real,
    chain_max_difference: Real,
    iterations: usize,
    active: usize,
    fallbacks: usize,
}

/// `x - u_nom - sum mu_k a_k` over the active set (`mu >= 0` by construction of the API).
fn stationarity_residual(qp: &Qp, x: &VectorN, active: &[(ConstraintId, Real)]) -> Real {
    let mut g = x - qp.u_nom;
    for &(id, mu) in active {
        match id {
            ConstraintId::Row(k) => g -= qp.cons.normals()[k] * mu,
            ConstraintId::Lower(i) => g[i] -= mu,
            ConstraintId::Upper(i) => g[i] += mu,
        }
    }
    g.amax()
}

/// The residual of an active constraint (must be ~0), in units of u.
fn active_residual(qp: &Qp, x: &VectorN, id: ConstraintId) -> Real {
    match id {
        ConstraintId::Row(k) => {
            let r = qp.cons.row(k).unwrap();
            (r.a.dot(x) - r.b).abs() / r.norm
        }
        ConstraintId::Lower(i) => (x[i] - qp.lo[i]).abs(),
        ConstraintId::Upper(i) => (qp.hi[i] - x[i]).abs(),
    }
}

/// Checks a Farkas certificate independently: `w = sum y a`, `g = sum y b`; no point of the
/// box satisfies `w . x >= g` when `sup_box w . x < g`.
fn certificate_proves_infeasibility(qp: &Qp, y: &[(ConstraintId, Real)]) -> bool {
    let mut w = VectorN::zeros();
    let mut g = 0.0;
    for &(id, weight) in y {
        assert!(weight >= 0.0, "negative certificate weight {weight}");
        match id {
            ConstraintId::Row(k) => {
                w += qp.cons.normals()[k] * weight;
                g += qp.cons.rhs()[k] * weight;
            }
            ConstraintId::Lower(i) => {
                w[i] += weight;
                g += qp.lo[i] * weight;
            }
            ConstraintId::Upper(i) => {
                w[i] -= weight;
                g -= qp.hi[i] * weight;
            }
        }
    }
    let sup: Real = (0..NDOF)
        .map(|i| (w[i] * qp.lo[i]).max(w[i] * qp.hi[i]))
        .sum();
    sup < g
}

#[test]
fn fast_qp_agrees_with_clarabel_on_10800_random_qps() {
    let mut rng = Rng::new(20240611);
    let mut fast = ActiveSetQp::<NDOF>::with_capacity(256, ActiveSetSettings::default());
    let mut chain = QpSolver::default();
    // At clarabel's default-ish 1e-10 the interior point answer on weakly active rows is off by
    // up to ~1e-5 (sqrt of the gap); 1e-12 checks the wrapper's formulation to 1e-6.
    let mut wrapper = ClarabelQp::new(ClarabelSettings {
        tolerance: 1e-12,
        ..ClarabelSettings::default()
    });
    let mut wrapper_max_difference: Real = 0.0;
    let mut tally: BTreeMap<Kind, Tally> = BTreeMap::new();
    let mut failures = Vec::new();

    for i in 0..PROBLEMS {
        let kind = Kind::ALL[i % Kind::ALL.len()];
        let m = rng.index(201);
        let qp = random_qp(&mut rng, kind, m);
        let t = tally.entry(kind).or_default();
        t.problems += 1;

        let sol = fast.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi);
        let (verdict, _) = reference(&qp, Relaxation::None);
        t.iterations += sol.iterations;
        t.active += sol.n_active;

        let fast_feasible = match sol.status {
            ActiveSetStatus::Optimal => true,
            ActiveSetStatus::Infeasible => false,
            other => {
                failures.push(format!("#{i} {kind:?} m={m}: fast path ended {other:?}"));
                continue;
            }
        };
        if fast_feasible != kind.feasible() {
            t.construction_mismatches += 1;
            failures.push(format!(
                "#{i} {kind:?} m={m}: fast verdict {fast_feasible} against construction"
            ));
        }
        match (&verdict, fast_feasible) {
            (Reference::Solved(x_ref), true) => {
                let d = (sol.x - x_ref).amax();
                t.max_difference = t.max_difference.max(d);
                if d > SOLUTION_TOLERANCE {
                    failures.push(format!("#{i} {kind:?} m={m}: |x - x_ref| = {d:e}"));
                }
            }
            (Reference::Infeasible, false) => {}
            (Reference::Other(status), _) => {
                t.reference_failures += 1;
                failures.push(format!("#{i} {kind:?} m={m}: clarabel ended {status:?}"));
            }
            _ => {
                t.verdict_mismatches += 1;
                failures.push(format!(
                    "#{i} {kind:?} m={m}: fast feasible = {fast_feasible}, clarabel {verdict:?}"
                ));
            }
        }

        if fast_feasible {
            let active: Vec<_> = fast.active_set(&qp.cons).collect();
            assert_eq!(active.len(), sol.n_active);
            let v = max_violation(&sol.x, &qp.cons, &qp.lo, &qp.hi);
            let s = stationarity_residual(&qp, &sol.x, &active);
            let c = active
                .iter()
                .map(|&(id, _)| active_residual(&qp, &sol.x, id))
                .fold(0.0, Real::max);
            if v > KKT_TOLERANCE || s > KKT_TOLERANCE || c > KKT_TOLERANCE {
                failures.push(format!(
                    "#{i} {kind:?} m={m}: KKT violation {v:e}, stationarity {s:e}, complementarity {c:e}"
                ));
            }
        } else {
            let y: Vec<_> = fast.certificate(&qp.cons).collect();
            if !certificate_proves_infeasibility(&qp, &y) {
                failures.push(format!(
                    "#{i} {kind:?} m={m}: certificate {y:?} proves nothing"
                ));
            }
        }

        // The crate's own clarabel wrapper (the fallback) on every fifth problem.
        if i % 5 == 0 {
            let w = wrapper.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi);
            match (&verdict, w.status) {
                (Reference::Solved(x_ref), ClarabelStatus::Solved) => {
                    let d = (w.x - x_ref).amax();
                    wrapper_max_difference = wrapper_max_difference.max(d);
                    if d > SOLUTION_TOLERANCE {
                        failures.push(format!("#{i} {kind:?} m={m}: wrapper |x - x_ref| = {d:e}"));
                    }
                }
                (Reference::Infeasible, ClarabelStatus::PrimalInfeasible) => {}
                (_, status) => failures.push(format!(
                    "#{i} {kind:?} m={m}: wrapper {status:?}, reference {verdict:?}"
                )),
            }
        }

        let res = chain.solve(&qp.u_nom, &qp.cons, &qp.lo, &qp.hi).unwrap();
        if res.outcome == QpOutcome::SolvedByFallback {
            t.fallbacks += 1;
        }
        match (&verdict, res.outcome) {
            (Reference::Solved(x_ref), QpOutcome::Solved | QpOutcome::SolvedByFallback) => {
                let d = (res.u - x_ref).amax();
                t.chain_max_difference = t.chain_max_difference.max(d);
                if d > SOLUTION_TOLERANCE {
                    failures.push(format!("#{i} {kind:?} m={m}: chain |u - x_ref| = {d:e}"));
                }
            }
            (Reference::Infeasible, QpOutcome::Relaxed) => {}
            (_, outcome) => failures.push(format!(
                "#{i} {kind:?} m={m}: chain {outcome:?}, clarabel {verdict:?}"
            )),
        }
    }

    println!(
        "{:<18} {:>6} {:>9} {:>9} {:>9} {:>11} {:>11} {:>8} {:>8} {:>9}",
        "kind",
        "QPs",
        "verdict≠",
        "constr≠",
        "ref fail",
        "max|dx|",
        "chain|du|",
        "iters",
        "active",
        "fallback"
    );
    let mut total = Tally::default();
    for (kind, t) in &tally {
        println!(
            "{:<18} {:>6} {:>9} {:>9} {:>9} {:>11.3e} {:>11.3e} {:>8.2} {:>8.2} {:>9}",
            format!("{kind:?}"),
            t.problems,
            t.verdict_mismatches,
            t.construction_mismatches,
            t.reference_failures,
            t.max_difference,
            t.chain_max_difference,
            t.iterations as Real / t.problems as Real,
            t.active as Real / t.problems as Real,
            t.fallbacks
        );
        total.problems += t.problems;
        total.verdict_mismatches += t.verdict_mismatches;
        total.max_difference = total.max_difference.max(t.max_difference);
        total.chain_max_difference = total.chain_max_difference.max(t.chain_max_difference);
    }
    println!(
        "total: {} QPs, {} verdict mismatches, max |x_fast - x_clarabel| = {:.3e}, max |u_chain - x_clarabel| = {:.3e}",
        total.problems, total.verdict_mismatches, total.max_difference, total.chain_max_difference
    );
    println!("crate clarabel wrapper on every fifth QP: max |x - x_clarabel| = {wrapper_max_difference:.3e}");
    assert_eq!(total.problems, PROBLEMS);
    assert!(
        failures.is_empty(),
        "{} failures, first ones:\n{}",
        failures.len(),
        failures[..failures.len().min(20)].join("\n")
    );
}
