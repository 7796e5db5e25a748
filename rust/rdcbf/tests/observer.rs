//! Tests of the disturbance observer on `xdot = u + d` with the paper's scenario B disturbance,
//! integrated in closed form, against the paper's error bound plus the sampling term.

use std::f64::consts::TAU;

use rdcbf::math::{Real, VectorN, NDOF};
use rdcbf::observer::{
    estimation_error_bound, sampling_error_bound, sampling_factor, DisturbanceObserver,
    SAMPLING_FACTOR_MAX,
};
use rdcbf::RdcbfError;

/// SplitMix64: a small deterministic generator so that failures reproduce.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: Real, hi: Real) -> Real {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * ((z >> 11) as Real / (1u64 << 53) as Real)
    }
}

/// Scenario B amplitudes: [0.15, 0.20] m/s for the base, then the six joints in rad/s.
const AMPLITUDE: [Real; NDOF] = [0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45];
/// Frequencies (Hz), our choice in the 0.2 - 1 Hz range.
const FREQUENCY: [Real; NDOF] = [0.3, 0.5, 0.7, 0.4, 0.9, 0.6, 0.8, 0.2];
/// At this time every `d_i'` is at its maximum `A_i 2 pi f_i` at once, so `|d'|` reaches
/// `omega1` and the bound is tested where it is tightest.
const ALIGNED_AT: Real = 7.0;

/// `d_i(t) = A_i sin(2 pi f_i t + phase_i)`, phases chosen so that `d'` peaks at `ALIGNED_AT`.
struct Disturbance;

impl Disturbance {
    fn phase(i: usize) -> Real {
        -TAU * FREQUENCY[i] * ALIGNED_AT
    }
    fn at(t: Real) -> VectorN {
        VectorN::from_fn(|i, _| AMPLITUDE[i] * (TAU * FREQUENCY[i] * t + Self::phase(i)).sin())
    }
    /// The exact integral of `d` over `[t0, t1]`.
    fn integral(t0: Real, t1: Real) -> VectorN {
        VectorN::from_fn(|i, _| {
            let w = TAU * FREQUENCY[i];
            let p = Self::phase(i);
            AMPLITUDE[i] / w * ((w * t0 + p).cos() - (w * t1 + p).cos())
        })
    }
    /// `omega1`: the bound on `|d'(t)|`, `sqrt(sum (A_i 2 pi f_i)^2)`.
    fn omega1() -> Real {
        (0..NDOF)
            .map(|i| (AMPLITUDE[i] * TAU * FREQUENCY[i]).powi(2))
            .sum::<Real>()
            .sqrt()
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Update {
    /// The library's exact update.
    Exact,
    /// Forward Euler on the paper's `z`: `z+ = z - alpha dt (u + d_hat)`, `d_hat = z + alpha x`.
    ForwardEulerOnZ,
}

struct Outcome {
    /// max over samples of |e_k| / (B(t_k) + S(t_k)).
    worst_ratio: Real,
    /// max over samples of |e_k| / B(t_k) (continuous bound alone).
    worst_ratio_continuous: Real,
    /// max over samples of |e_k|.
    worst_error: Real,
    /// max of |e_k| / (B(t_k) + S(t_k)) after `STEADY_AFTER`, where the initial error no longer
    /// matters and only the `omega1` part of the bound is tested.
    worst_ratio_steady: Real,
}

/// Time after which the initial error has decayed below 1e-4 of itself for `alpha = mu >= 10`.
const STEADY_AFTER: Real = 2.0;

/// Runs `xdot = u + d` for `duration` with a random `u` held over each period `dt`, `x`
/// integrated in closed form; observer gain `alpha_run`; checks against the bound for
/// `alpha_bound` with `mu = alpha_bound` (the `mu` that makes the steady bound smallest,
/// `omega1 / alpha`).
fn run(alpha_run: Real, alpha_bound: Real, dt: Real, duration: Real, update: Update) -> Outcome {
    let omega1 = Disturbance::omega1();
    let e0 = Disturbance::at(0.0).norm();
    let mut rng = Rng(11);
    let mut dob = DisturbanceObserver::new(alpha_run).unwrap();
    let mut z = VectorN::zeros(); // for forward Euler: d_hat = z + alpha x
    let mut x = VectorN::from_fn(|_, _| rng.uniform(-1.0, 1.0));
    let steps = (duration / dt).round() as usize;
    let mut out = Outcome {
        worst_ratio: 0.0,
        worst_ratio_continuous: 0.0,
        worst_error: 0.0,
        worst_ratio_steady: 0.0,
    };
    z -= x * alpha_run;
    for k in 0..steps {
        let (t0, t1) = (k as Real * dt, (k + 1) as Real * dt);
        let u = VectorN::from_fn(|_, _| rng.uniform(-1.0, 1.0));
        let x_next = x + u * dt + Disturbance::integral(t0, t1);
        let d_hat = match update {
            Update::Exact => *dob.update(&x, &u, &x_next, dt).unwrap(),
            Update::ForwardEulerOnZ => {
                let d_hat = z + x * alpha_run;
                z -= (u + d_hat) * (alpha_run * dt);
                z + x_next * alpha_run
            }
        };
        x = x_next;
        let error = (d_hat - Disturbance::at(t1)).norm();
        let b = estimation_error_bound(e0, alpha_bound, alpha_bound, omega1, t1).unwrap();
        let s = sampling_error_bound(alpha_bound, omega1, dt, t1).unwrap();
        out.worst_ratio = out.worst_ratio.max(error / (b + s));
        out.worst_ratio_continuous = out.worst_ratio_continuous.max(error / b);
        out.worst_error = out.worst_error.max(error);
        if t1 >= STEADY_AFTER {
            out.worst_ratio_steady = out.worst_ratio_steady.max(error / (b + s));
        }
    }
    out
}

#[test]
fn scenario_b_error_stays_inside_the_bound_and_the_bound_is_tight() {
    let o = run(10.0, 10.0, 0.01, 20.0, Update::Exact);
    println!(
        "alpha 10, dt 0.01: omega1 {:.4}, worst |e| {:.4}, worst |e| / (B + S) {:.4}, \
         after {STEADY_AFTER} s {:.4}",
        Disturbance::omega1(),
        o.worst_error,
        o.worst_ratio,
        o.worst_ratio_steady
    );
    assert!(
        o.worst_ratio <= 1.0,
        "bound broken: ratio {}",
        o.worst_ratio
    );
    // Tight-ish: in steady state the error gets within 15% of the bound (near ALIGNED_AT,
    // where |d'| reaches omega1).
    assert!(
        o.worst_ratio_steady > 0.85,
        "bound too loose: ratio {}",
        o.worst_ratio_steady
    );
}

#[test]
fn error_stays_inside_the_bound_over_gains_and_periods() {
    for alpha in [1.0, 3.0, 10.0, 40.0, 250.0, 2000.0] {
        for dt in [0.001, 0.004, 0.01, 0.05] {
            let o = run(alpha, alpha, dt, 12.0, Update::Exact);
            println!(
                "alpha {alpha:6}, dt {dt:5}: |e| / (B + S) {:.3} (steady {:.3}), |e| / B {:.3}",
                o.worst_ratio, o.worst_ratio_steady, o.worst_ratio_continuous
            );
            assert!(
                o.worst_ratio <= 1.0,
                "alpha {alpha}, dt {dt}: |e| / (B + S) = {}",
                o.worst_ratio
            );
        }
    }
}

#[test]
fn a_much_smaller_gain_breaks_the_bound_of_the_chosen_gain() {
    let o = run(1.0, 10.0, 0.01, 20.0, Update::Exact);
    println!(
        "alpha 1 against the alpha 10 bound: |e| / (B + S) {:.3}",
        o.worst_ratio
    );
    assert!(o.worst_ratio > 1.5, "ratio {}", o.worst_ratio);
}

#[test]
fn forward_euler_at_alpha_dt_above_two_diverges_where_the_exact_update_holds() {
    let (alpha, dt) = (250.0, 0.01); // alpha dt = 2.5
    let euler = run(alpha, alpha, dt, 2.0, Update::ForwardEulerOnZ);
    println!(
        "forward Euler, alpha dt 2.5, 2 s: |e| / (B + S) {:.3e}",
        euler.worst_ratio
    );
    assert!(euler.worst_ratio > 1e3, "ratio {}", euler.worst_ratio);
    let exact = run(alpha, alpha, dt, 2.0, Update::Exact);
    assert!(exact.worst_ratio <= 1.0, "ratio {}", exact.worst_ratio);
    // Below alpha dt = 2 forward Euler is stable and close to the exact update.
    let stable = run(10.0, 10.0, 0.01, 20.0, Update::ForwardEulerOnZ);
    println!(
        "forward Euler, alpha dt 0.1: |e| / (B + S) {:.3}",
        stable.worst_ratio
    );
    assert!(stable.worst_ratio <= 1.05, "ratio {}", stable.worst_ratio);
}

#[test]
fn the_sampling_term_is_needed_when_alpha_dt_is_large() {
    // At alpha dt = 2.5 the estimate is nearly the period average of d, which lags d(t_k) by
    // dt / 2: about omega1 dt / 2 of error, more than the continuous bound omega1 / alpha.
    let o = run(250.0, 250.0, 0.01, 20.0, Update::Exact);
    assert!(
        o.worst_ratio_continuous > 1.0,
        "continuous bound alone held: {}",
        o.worst_ratio_continuous
    );
    assert!(
        o.worst_ratio <= 1.0,
        "with the sampling term: {}",
        o.worst_ratio
    );
}

/// The paper's continuous observer `zdot = -alpha (u + z + alpha x(t))` with the true `x(t)`,
/// integrated by RK4 with `substeps` per control period; returns `d_hat(t_k)` per period.
fn continuous_observer(alpha: Real, dt: Real, steps: usize, u: &[VectorN]) -> Vec<VectorN> {
    let substeps = 200;
    let h = dt / substeps as Real;
    let mut x0 = VectorN::zeros();
    let mut z = VectorN::zeros();
    let mut out = Vec::with_capacity(steps);
    for (k, uk) in u.iter().enumerate().take(steps) {
        let tk = k as Real * dt;
        let x_at = |t: Real| x0 + uk * (t - tk) + Disturbance::integral(tk, t);
        let f = |t: Real, z: &VectorN| -(uk + z + x_at(t) * alpha) * alpha;
        for s in 0..substeps {
            let t = tk + s as Real * h;
            let k1 = f(t, &z);
            let k2 = f(t + h / 2.0, &(z + k1 * (h / 2.0)));
            let k3 = f(t + h / 2.0, &(z + k2 * (h / 2.0)));
            let k4 = f(t + h, &(z + k3 * h));
            z += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        x0 = x_at(tk + dt);
        out.push(z + x0 * alpha);
    }
    out
}

#[test]
fn sampled_estimate_stays_within_the_sampling_term_of_the_continuous_observer() {
    let omega1 = Disturbance::omega1();
    // (alpha, dt, how much of S the gap must use): S is tight where alpha dt < 1; at larger
    // alpha dt both observers lag (by ~dt/2 and ~1/alpha) and their gap is well inside S.
    for (alpha, dt, tight) in [
        (10.0, 0.01, 0.4),
        (40.0, 0.02, 0.4),
        (3.0, 0.05, 0.4),
        (250.0, 0.01, 0.1),
        (100.0, 0.05, 0.1),
    ] {
        let steps = (4.0 / dt) as usize;
        let mut rng = Rng(5);
        let u: Vec<VectorN> = (0..steps)
            .map(|_| VectorN::from_fn(|_, _| rng.uniform(-1.0, 1.0)))
            .collect();
        let continuous = continuous_observer(alpha, dt, steps, &u);
        let mut dob = DisturbanceObserver::new(alpha).unwrap();
        let mut x = VectorN::zeros();
        let mut worst: Real = 0.0;
        for k in 0..steps {
            let (t0, t1) = (k as Real * dt, (k + 1) as Real * dt);
            let x_next = x + u[k] * dt + Disturbance::integral(t0, t1);
            let d_hat = *dob.update(&x, &u[k], &x_next, dt).unwrap();
            x = x_next;
            let s = sampling_error_bound(alpha, omega1, dt, t1).unwrap();
            let gap = (d_hat - continuous[k]).norm();
            assert!(
                gap <= s + 1e-9,
                "alpha {alpha}, dt {dt}, step {k}: {gap} > {s}"
            );
            if t1 >= 1.0 {
                worst = worst.max(gap / s);
            }
        }
        println!("alpha {alpha}, dt {dt}: worst |h_k - c(t_k)| / S(t_k) = {worst:.4}");
        assert!(
            worst > tight,
            "alpha {alpha}, dt {dt}: S loose, ratio {worst}"
        );
    }
}

/// `J(beta) = int_0^1 |(1 - a) - beta exp(-beta (1 - tau))| |tau - 1/2| dtau` by brute force
/// (composite midpoint rule).
fn j_by_quadrature(beta: Real) -> Real {
    let n = 200_000;
    let c = 1.0 - (-beta).exp();
    (0..n)
        .map(|i| {
            let tau = (i as Real + 0.5) / n as Real;
            (c - beta * (-beta * (1.0 - tau)).exp()).abs() * (tau - 0.5).abs()
        })
        .sum::<Real>()
        / n as Real
}

#[test]
fn sampling_factor_bounds_the_weight_mismatch_integral() {
    for beta in [
        1e-4, 1e-3, 0.01, 0.1, 0.3, 1.0, 2.0, 2.9, 3.0, 5.0, 20.0, 200.0,
    ] {
        let rho_exact = j_by_quadrature(beta) / (1.0 - (-beta).exp());
        let rho = sampling_factor(beta);
        assert!(
            rho_exact <= rho * (1.0 + 1e-6),
            "beta {beta}: {rho_exact} > {rho}"
        );
        // Tight for small beta (J = beta^2 / 12 + .. against 3 beta^2 / 32: ratio 8/9).
        if beta <= 0.01 {
            assert!(rho_exact / rho > 0.88, "beta {beta}: {rho_exact} vs {rho}");
        }
    }
    assert_eq!(sampling_factor(1e3), SAMPLING_FACTOR_MAX);
    assert_eq!(sampling_factor(0.0), 0.0);
}

#[test]
fn constant_disturbance_is_learned_at_the_exact_rate() {
    let alpha = 7.0;
    let dt = 0.02;
    let d = VectorN::from_fn(|i, _| 0.1 * (i as Real + 1.0) - 0.4);
    let mut dob = DisturbanceObserver::new(alpha).unwrap();
    let mut x = VectorN::from_element(0.3);
    let mut rng = Rng(3);
    for k in 1..=50 {
        let u = VectorN::from_fn(|_, _| rng.uniform(-2.0, 2.0));
        let x_next = x + (u + d) * dt;
        let d_hat = *dob.update(&x, &u, &x_next, dt).unwrap();
        x = x_next;
        // d_hat(t) = (1 - exp(-alpha t)) d exactly, as for the continuous observer.
        let expected = d * (1.0 - (-alpha * k as Real * dt).exp());
        assert!((d_hat - expected).norm() < 1e-12, "step {k}");
    }
    dob.reset();
    assert_eq!(*dob.estimate(), VectorN::zeros());
}

#[test]
fn bound_solves_the_comparison_equation() {
    // V = B^2 / 2 must satisfy Vdot = -2 kappa V + omega1^2 / (2 mu) (paper eq. Vderivate with
    // equality), V(0) = e0^2 / 2; checked by central differences.
    let (e0, alpha, mu, omega1) = (0.8, 6.0, 4.0, 2.5);
    let kappa = alpha - mu / 2.0;
    let v = |t: Real| {
        estimation_error_bound(e0, alpha, mu, omega1, t)
            .unwrap()
            .powi(2)
            / 2.0
    };
    assert!((v(0.0) - e0 * e0 / 2.0).abs() < 1e-15);
    for t in [0.01, 0.1, 0.5, 2.0] {
        let h = 1e-5;
        let vdot = (v(t + h) - v(t - h)) / (2.0 * h);
        let rhs = -2.0 * kappa * v(t) + omega1 * omega1 / (2.0 * mu);
        assert!((vdot - rhs).abs() < 1e-8, "t {t}: {vdot} vs {rhs}");
    }
    let steady = estimation_error_bound(e0, alpha, mu, omega1, 1e6).unwrap();
    assert!((steady - omega1 / (2.0 * mu * kappa).sqrt()).abs() < 1e-14);
}

#[test]
fn bounds_reject_bad_parameters() {
    let ok = estimation_error_bound(0.1, 2.0, 1.0, 1.0, 1.0);
    assert!(ok.is_ok());
    for mu in [0.0, -1.0, 4.0, 5.0] {
        assert!(matches!(
            estimation_error_bound(0.1, 2.0, mu, 1.0, 1.0),
            Err(RdcbfError::Parameters(_))
        ));
    }
    assert!(matches!(
        estimation_error_bound(0.1, 2.0, Real::NAN, 1.0, 1.0),
        Err(RdcbfError::NonFinite { name: "mu", .. })
    ));
    let named = |r: rdcbf::Result<Real>| match r {
        Err(RdcbfError::InvalidArgument { name, .. }) | Err(RdcbfError::NonFinite { name, .. }) => {
            name
        }
        other => panic!("expected a named error, got {other:?}"),
    };
    assert_eq!(
        named(estimation_error_bound(-0.1, 2.0, 1.0, 1.0, 1.0)),
        "e0"
    );
    assert_eq!(
        named(estimation_error_bound(0.1, 0.0, 1.0, 1.0, 1.0)),
        "alpha"
    );
    assert_eq!(
        named(estimation_error_bound(0.1, 2.0, 1.0, -1.0, 1.0)),
        "omega1"
    );
    assert_eq!(named(estimation_error_bound(0.1, 2.0, 1.0, 1.0, -1.0)), "t");
    assert_eq!(
        named(estimation_error_bound(0.1, 2.0, 1.0, 1.0, Real::INFINITY)),
        "t"
    );
    assert_eq!(named(sampling_error_bound(2.0, 1.0, -0.01, 1.0)), "dt");
    assert_eq!(
        named(sampling_error_bound(Real::NAN, 1.0, 0.01, 1.0)),
        "alpha"
    );
}

#[test]
fn observer_rejects_bad_inputs_and_keeps_its_estimate() {
    for alpha in [0.0, -1.0, Real::NAN, Real::INFINITY] {
        assert!(DisturbanceObserver::new(alpha).is_err(), "alpha {alpha}");
    }
    let mut dob = DisturbanceObserver::new(5.0).unwrap();
    let (x, u) = (VectorN::zeros(), VectorN::zeros());
    dob.update(&x, &u, &VectorN::from_element(0.01), 0.01)
        .unwrap();
    let before = *dob.estimate();
    assert!(before.norm() > 0.0);
    let mut bad = VectorN::zeros();
    bad[3] = Real::NAN;
    let name = |r: rdcbf::Result<&VectorN>| match r {
        Err(RdcbfError::InvalidArgument { name, .. }) | Err(RdcbfError::NonFinite { name, .. }) => {
            name
        }
        other => panic!("expected a named error, got {other:?}"),
    };
    assert_eq!(name(dob.update(&x, &u, &x, 0.0)), "dt");
    assert_eq!(name(dob.update(&x, &u, &x, -0.01)), "dt");
    assert_eq!(name(dob.update(&x, &u, &x, Real::NAN)), "dt");
    assert_eq!(name(dob.update(&bad, &u, &x, 0.01)), "x_prev");
    assert_eq!(name(dob.update(&x, &bad, &x, 0.01)), "u_applied");
    assert_eq!(name(dob.update(&x, &u, &bad, 0.01)), "x_now");
    // A finite but overflowing rate is caught on the result.
    let huge = VectorN::from_element(Real::MAX);
    assert_eq!(name(dob.update(&(-huge), &u, &huge, 0.01)), "d_hat");
    assert_eq!(*dob.estimate(), before);
    assert_eq!(dob.alpha(), 5.0);
}
