//! Warm starting changes the path, not the answer: over slowly changing QP sequences (as in a
//! control loop) and over unrelated QPs that reuse tags, the warm-started solver returns the
//! cold solver's solution; on the slowly changing sequences it needs fewer full scans for the
//! most violated constraint (and no more add/drop steps).

mod qp_support;

use qp_support::{random_qp, Kind, Rng, Sequence};
use rdcbf::math::{Real, NDOF};
use rdcbf::qp::{
    ActiveSetQp, ActiveSetSettings, ActiveSetStatus, Constraints, QpOutcome, QpSettings, QpSolver,
};

const SAME_ANSWER: Real = 1e-9;

fn cold() -> ActiveSetSettings {
    ActiveSetSettings {
        warm_start: false,
        ..ActiveSetSettings::default()
    }
}

/// Runs `steps` of a sequence through a warm and a cold solver; returns the mean iterations and
/// scans, warm then cold.
fn compare_on_sequence(
    m: usize,
    n_binding: usize,
    reach: Real,
    steps: usize,
    seed: u64,
) -> [Real; 4] {
    let mut rng = Rng::new(seed);
    let seq = Sequence::with_reach(&mut rng, m, n_binding, 400, reach);
    let mut cons = Constraints::with_capacity(m);
    let mut warm = ActiveSetQp::<NDOF>::with_capacity(m, ActiveSetSettings::default());
    let mut cold = ActiveSetQp::<NDOF>::with_capacity(m, cold());
    let (mut warm_iterations, mut cold_iterations, mut active) = (0, 0, 0);
    let (mut warm_scans, mut cold_scans) = (0, 0);
    for step in 0..steps {
        seq.fill(step, &mut cons);
        let w = warm.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi);
        let c = cold.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi);
        assert_eq!(w.status, ActiveSetStatus::Optimal, "step {step}");
        assert_eq!(c.status, ActiveSetStatus::Optimal, "step {step}");
        let d = (w.x - c.x).amax();
        assert!(
            d <= SAME_ANSWER,
            "step {step}: warm and cold differ by {d:e}"
        );
        assert_eq!(w.n_active, c.n_active, "step {step}");
        warm_iterations += w.iterations;
        cold_iterations += c.iterations;
        warm_scans += w.scans;
        cold_scans += c.scans;
        active += c.n_active;
    }
    let mean = |n: usize| n as Real / steps as Real;
    let out = [
        mean(warm_iterations),
        mean(cold_iterations),
        mean(warm_scans),
        mean(cold_scans),
    ];
    println!(
        "m = {m}, {n_binding} binding rows, reach {reach}, {steps} steps: mean active {:.2}; mean add/drop steps warm {:.2}, cold {:.2}; mean full scans warm {:.2}, cold {:.2}",
        mean(active), out[0], out[1], out[2], out[3]
    );
    out
}

#[test]
fn warm_start_matches_cold_start_on_slowly_changing_qps_with_less_work() {
    // Counts are deterministic for these seeded sequences (this is not a timing assertion).
    // Scenario-like sequences: few active rows, the most violated row is always one of them,
    // so cold and warm take the same add/drop steps and the warm start saves the scans.
    for (m, n_binding, seed) in [(30, 3, 1), (180, 6, 2), (180, 8, 3)] {
        let [w_steps, c_steps, w_scans, c_scans] =
            compare_on_sequence(m, n_binding, 0.15, 1200, seed);
        assert!(
            w_steps <= c_steps + 0.01,
            "warm start took more add/drop steps"
        );
        assert!(w_scans < c_scans, "warm start saved no scans");
    }
    // Hard sequences: u_nom far from the feasible set, many binding (partly redundant) rows,
    // where the cold start adds rows it later drops.
    for (m, n_binding, seed) in [(60, 20, 4), (180, 40, 5)] {
        let [w_steps, c_steps, w_scans, c_scans] =
            compare_on_sequence(m, n_binding, 1.0, 1200, seed);
        assert!(w_steps < c_steps, "warm start saved no add/drop steps");
        assert!(w_scans < c_scans, "warm start saved no scans");
    }
}

#[test]
fn warm_start_with_reused_tags_on_unrelated_qps_is_still_exact() {
    // Tags 0..m on every problem: the warm start tries constraints that have nothing to do with
    // the previous ones, which may cost steps but must not change the answer.
    let mut rng = Rng::new(3);
    let mut warm = ActiveSetQp::<NDOF>::with_capacity(256, ActiveSetSettings::default());
    let mut cold = ActiveSetQp::<NDOF>::with_capacity(256, cold());
    for i in 0..2000 {
        let kind = Kind::ALL[i % Kind::ALL.len()];
        let m = rng.index(120);
        let random = random_qp(&mut rng, kind, m);
        let mut cons = Constraints::with_capacity(m + 3);
        for (k, row) in random.cons.iter().enumerate() {
            cons.push(row.a, row.b, k as u64);
        }
        let w = warm.solve(&random.u_nom, &cons, &random.lo, &random.hi);
        let c = cold.solve(&random.u_nom, &cons, &random.lo, &random.hi);
        assert_eq!(w.status, c.status, "#{i} {kind:?}");
        if c.status == ActiveSetStatus::Optimal {
            let d = (w.x - c.x).amax();
            assert!(
                d <= SAME_ANSWER,
                "#{i} {kind:?}: warm and cold differ by {d:e}"
            );
        }
    }
}

#[test]
fn warm_started_chain_matches_cold_chain() {
    let mut rng = Rng::new(4);
    let seq = Sequence::new(&mut rng, 120, 5, 300);
    let mut cons = Constraints::with_capacity(120);
    let mut warm = QpSolver::with_capacity(120, QpSettings::default()).unwrap();
    let cold_settings = QpSettings {
        active_set: cold(),
        ..QpSettings::default()
    };
    let mut cold = QpSolver::with_capacity(120, cold_settings).unwrap();
    for step in 0..600 {
        seq.fill(step, &mut cons);
        let w = warm.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi).unwrap();
        let c = cold.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi).unwrap();
        assert_eq!(w.outcome, QpOutcome::Solved);
        assert_eq!(c.outcome, QpOutcome::Solved);
        assert!((w.u - c.u).amax() <= SAME_ANSWER, "step {step}");
    }
}

#[test]
fn clearing_the_warm_start_gives_a_cold_solve() {
    let mut rng = Rng::new(5);
    let seq = Sequence::new(&mut rng, 60, 4, 100);
    let mut cons = Constraints::with_capacity(60);
    let mut warm = ActiveSetQp::<NDOF>::with_capacity(60, ActiveSetSettings::default());
    let mut cold = ActiveSetQp::<NDOF>::with_capacity(60, cold());
    seq.fill(0, &mut cons);
    warm.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi);
    seq.fill(1, &mut cons);
    warm.clear_warm_start();
    let w = warm.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi);
    let c = cold.solve(&seq.u_nom, &cons, &seq.lo, &seq.hi);
    assert_eq!(
        w, c,
        "after clear_warm_start the solve must be the cold one, step for step"
    );
}
