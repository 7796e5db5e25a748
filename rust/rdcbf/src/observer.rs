//! The disturbance observer (DOB) of the paper, sampled exactly at the control period, and the
//! bounds on its estimation error.
//!
//! # The continuous observer
//! For `xdot = u + d` (f = 0, g = g_d = I) with `lambda = I` and `W = x`, the paper's DOB is
//! `d_hat = z + alpha x`, `zdot = -alpha (u + d_hat)`, `d_hat(0) = 0`. Hence
//! `d(d_hat)/dt = alpha (d - d_hat)`: a first-order low-pass filter of the disturbance, and
//! the error `e_d = d_hat - d` obeys `e_d' = -alpha e_d - d'`. With `|d'| <= omega1` and any
//! `0 < mu < 2 alpha`, `kappa = alpha - mu / 2`, the paper's eq. (etconverge) bounds it:
//!
//! ```text
//! |e_d(t)| <= B(t) = sqrt(|e_d(0)|^2 exp(-2 kappa t) + omega1^2 (1 - exp(-2 kappa t)) / (2 mu kappa))
//! ```
//!
//! ([`estimation_error_bound`]). The observer state is kept as `d_hat` itself; `z` is
//! `d_hat - alpha x` and never needed.
//!
//! # The sampled observer
//! The filter runs at a control period `dt`, holding `u` over each period, and sees `x` only
//! at the samples. Over a period with `d` taken constant the filter equation integrates
//! exactly to
//!
//! ```text
//! d_hat+ = a d_hat + (1 - a) d_bar,   a = exp(-alpha dt),   d_bar = (x+ - x) / dt - u,
//! ```
//!
//! which is stable for every `alpha dt > 0`; forward Euler on `z` gives `alpha dt` in place of
//! `1 - a` and diverges for `alpha dt > 2`. For `xdot = u + d` with `u` held, `d_bar` is
//! exactly the period average of `d`, so the sampled estimate lags `d(t_k)` by about `dt / 2`
//! and the continuous bound needs a sampling term.
//!
//! # The sampling term
//! Compare the sampled estimate `h_k` with the continuous observer `c(t)` driven by the same
//! `d(t)` (both start at 0). Over a period `[t_k, t_k + dt]`, with `w_u = (1 - a) / dt` the
//! uniform weight and `w_e(s) = alpha exp(-alpha (dt - s))` the continuous filter's weight,
//!
//! ```text
//! h_{k+1} = a h_k + int w_u d(t_k + s) ds,   c_{k+1} = a c_k + int w_e(s) d(t_k + s) ds.
//! ```
//!
//! Both weights integrate to `1 - a`, so `d(t_k + dt/2)` can be subtracted inside
//! `eps_k = int (w_u - w_e) d ds`, and `|d(t) - d(t')| <= omega1 |t - t'|` gives
//! `|eps_k| <= omega1 dt J` with (`beta = alpha dt`, `tau = s / dt`)
//!
//! ```text
//! J = int_0^1 |(1 - a) - beta exp(-beta (1 - tau))| |tau - 1/2| dtau.
//! ```
//!
//! Two bounds on `J`: the triangle inequality gives `J <= (1 - a)(1/4 + 1/2)`; writing
//! `1 - a = int_0^1 beta exp(-beta v) dv` and using `|exp(-beta v) - exp(-beta u)| <=
//! beta |u - v|` gives `J <= 3 beta^2 / 32` (exact to leading order: `J = beta^2 / 12 + ..`).
//! Summing the geometric series of `delta_{k+1} = a delta_k + eps_k` from `delta_0 = 0`,
//!
//! ```text
//! |h_k - c(t_k)| <= S(t_k) = omega1 dt rho(beta) (1 - exp(-alpha t_k)),
//!     rho(beta) = min(3/4, 3 beta^2 / (32 (1 - exp(-beta))))        (sampling_error_bound)
//! |h_k - d(t_k)| <= B(t_k) + S(t_k).
//! ```
//!
//! For `alpha dt << 1`, `S ~ (3/32) omega1 alpha dt^2` is negligible (scenario B at
//! `alpha = 10`, `dt = 0.01`: `omega1 = 3.35`, `S = 3.3e-4` against a steady `B = omega1 /
//! alpha = 0.335`). For larger `alpha dt` it is not: the estimate tends to the period average
//! of `d`, which lags `d(t_k)` by `dt / 2`, and with the scenario B disturbance `|e_k|` exceeds
//! `B` alone by 0.8% at `alpha dt = 0.4`, 47% at 2.5 and 6x at 12.5, while staying inside
//! `B + S` (measured in `tests/observer.rs`). A filter that certifies safety with `B` alone
//! should keep `alpha dt` well below 0.4 or add `S`.

use crate::error::{ensure_all_finite, ensure_finite, ensure_positive, RdcbfError, Result};
use crate::math::{Real, VectorN};

/// The large-`alpha dt` limit `3/4` of the sampling factor `rho` (module docs, "The sampling
/// term").
pub const SAMPLING_FACTOR_MAX: Real = 0.75;

/// The paper's disturbance observer for `xdot = u + d`, updated exactly once per control period.
#[derive(Debug, Clone, PartialEq)]
pub struct DisturbanceObserver {
    alpha: Real,
    d_hat: VectorN,
}

impl DisturbanceObserver {
    /// Creates an observer with gain `alpha` and estimate `d_hat = 0`.
    ///
    /// # Arguments
    /// * `alpha` - the observer gain (1/s), finite and > 0: the estimate's bandwidth.
    ///
    /// # Returns
    /// The observer, or `Err(NonFinite)` / `Err(InvalidArgument)` naming `alpha`.
    ///
    /// # Example
    /// ```
    /// use rdcbf::observer::DisturbanceObserver;
    /// let dob = DisturbanceObserver::new(10.0).unwrap();
    /// assert_eq!(dob.estimate().norm(), 0.0);
    /// assert!(DisturbanceObserver::new(0.0).is_err());
    /// ```
    pub fn new(alpha: Real) -> Result<Self> {
        ensure_positive("alpha", alpha)?;
        Ok(Self {
            alpha,
            d_hat: VectorN::zeros(),
        })
    }

    /// The observer gain.
    pub fn alpha(&self) -> Real {
        self.alpha
    }

    /// Sets the estimate back to `d_hat = 0` (the paper's initial condition).
    pub fn reset(&mut self) {
        self.d_hat = VectorN::zeros();
    }

    /// The current disturbance estimate `d_hat`.
    pub fn estimate(&self) -> &VectorN {
        &self.d_hat
    }

    /// Advances the estimate over one control period:
    /// `d_hat <- a d_hat + (1 - a) ((x_now - x_prev) / dt - u_applied)`, `a = exp(-alpha dt)`.
    ///
    /// # Arguments
    /// * `x_prev` - the state at the start of the period.
    /// * `u_applied` - the command held over the period (the one actually applied).
    /// * `x_now` - the state at the end of the period.
    /// * `dt` - the period length (s), finite and > 0.
    ///
    /// # Returns
    /// The new estimate, or a typed error naming the bad argument (`dt`, `x_prev`,
    /// `u_applied`, `x_now`, or `d_hat` if the result would overflow); the estimate is
    /// unchanged on error.
    ///
    /// # Example
    /// ```
    /// use rdcbf::observer::DisturbanceObserver;
    /// use rdcbf::math::VectorN;
    /// let mut dob = DisturbanceObserver::new(50.0).unwrap();
    /// let d = VectorN::from_element(0.2); // a constant disturbance
    /// let (u, dt) = (VectorN::from_element(1.0), 0.01);
    /// let mut x = VectorN::zeros();
    /// for _ in 0..100 {
    ///     let x_next = x + (u + d) * dt;
    ///     dob.update(&x, &u, &x_next, dt).unwrap();
    ///     x = x_next;
    /// }
    /// assert!((dob.estimate() - d).norm() < 1e-12);
    /// ```
    pub fn update(
        &mut self,
        x_prev: &VectorN,
        u_applied: &VectorN,
        x_now: &VectorN,
        dt: Real,
    ) -> Result<&VectorN> {
        ensure_positive("dt", dt)?;
        ensure_all_finite("x_prev", x_prev.iter())?;
        ensure_all_finite("u_applied", u_applied.iter())?;
        ensure_all_finite("x_now", x_now.iter())?;
        let decay = (-self.alpha * dt).exp();
        // 1 - exp(-alpha dt) without cancellation for small alpha dt.
        let gain = -(-self.alpha * dt).exp_m1();
        let period_average = (x_now - x_prev) / dt - u_applied;
        let next = self.d_hat * decay + period_average * gain;
        ensure_all_finite("d_hat", next.iter())?;
        self.d_hat = next;
        Ok(&self.d_hat)
    }
}

fn check_non_negative(name: &'static str, value: Real) -> Result<()> {
    ensure_finite(name, value)?;
    if value < 0.0 {
        return Err(RdcbfError::InvalidArgument {
            name,
            reason: format!("must be >= 0, got {value}"),
        });
    }
    Ok(())
}

/// The paper's bound (eq. etconverge) on the continuous observer's estimation error.
///
/// # Arguments
/// * `e0` - the initial error norm `|e_d(0)|` (`|d(0)| <= omega0` when `d_hat(0) = 0`), >= 0.
/// * `alpha` - the observer gain, > 0.
/// * `mu` - the free constant of the Lyapunov argument, `0 < mu < 2 alpha`.
/// * `omega1` - the bound on `|d'(t)|`, >= 0.
/// * `t` - time since the observer started, >= 0.
///
/// # Returns
/// `sqrt(e0^2 exp(-2 kappa t) + omega1^2 (1 - exp(-2 kappa t)) / (2 mu kappa))` with
/// `kappa = alpha - mu / 2`; `Err(Parameters)` if `mu` is outside `(0, 2 alpha)`, other typed
/// errors naming the argument for negative or non-finite values.
///
/// # Example
/// ```
/// use rdcbf::observer::estimation_error_bound;
/// // Starts at e0, tends to omega1 / sqrt(2 mu kappa) (= omega1 / alpha at mu = alpha).
/// assert_eq!(estimation_error_bound(0.5, 10.0, 10.0, 3.0, 0.0).unwrap(), 0.5);
/// let steady = estimation_error_bound(0.5, 10.0, 10.0, 3.0, 100.0).unwrap();
/// assert!((steady - 0.3).abs() < 1e-12);
/// assert!(estimation_error_bound(0.5, 10.0, 20.0, 3.0, 1.0).is_err());
/// ```
pub fn estimation_error_bound(
    e0: Real,
    alpha: Real,
    mu: Real,
    omega1: Real,
    t: Real,
) -> Result<Real> {
    check_non_negative("e0", e0)?;
    ensure_positive("alpha", alpha)?;
    ensure_finite("mu", mu)?;
    check_non_negative("omega1", omega1)?;
    check_non_negative("t", t)?;
    if !(mu > 0.0 && mu < 2.0 * alpha) {
        return Err(RdcbfError::Parameters(format!(
            "the observer bound needs 0 < mu < 2 alpha, got mu = {mu}, alpha = {alpha}"
        )));
    }
    let kappa = alpha - mu / 2.0;
    let decay = (-2.0 * kappa * t).exp();
    let rise = -(-2.0 * kappa * t).exp_m1();
    Ok((e0 * e0 * decay + omega1 * omega1 * rise / (2.0 * mu * kappa)).sqrt())
}

/// The factor `rho(beta) = min(3/4, 3 beta^2 / (32 (1 - exp(-beta))))` of the sampling term, with
/// `beta = alpha dt` >= 0 (module docs, "The sampling term"). It grows like `3 beta / 32` from 0
/// and saturates at [`SAMPLING_FACTOR_MAX`] near `beta = 2.9`.
///
/// # Example
/// ```
/// use rdcbf::observer::sampling_factor;
/// assert_eq!(sampling_factor(0.0), 0.0);
/// assert!((sampling_factor(1e-6) / (3e-6 / 32.0) - 1.0).abs() < 1e-6);
/// assert_eq!(sampling_factor(10.0), 0.75);
/// ```
pub fn sampling_factor(beta: Real) -> Real {
    if beta <= 0.0 {
        // The continuous observer: no sampling error (also avoids 0 / 0 below).
        return 0.0;
    }
    let quadratic = 3.0 * beta * beta / (32.0 * -(-beta).exp_m1());
    quadratic.min(SAMPLING_FACTOR_MAX)
}

/// The extra error of the sampled observer over the continuous one (module docs, "The sampling
/// term"): `|d_hat_k - d(t_k)| <= estimation_error_bound(..) + sampling_error_bound(..)`.
///
/// # Arguments
/// * `alpha` - the observer gain, > 0.
/// * `omega1` - the bound on `|d'(t)|`, >= 0.
/// * `dt` - the control period, >= 0 (0 gives the continuous observer).
/// * `t` - time since the observer started, >= 0.
///
/// # Returns
/// `omega1 dt rho(alpha dt) (1 - exp(-alpha t))` with `rho` = [`sampling_factor`], or a typed
/// error naming the bad argument.
///
/// # Example
/// ```
/// use rdcbf::observer::sampling_error_bound;
/// assert_eq!(sampling_error_bound(10.0, 3.0, 0.01, 0.0).unwrap(), 0.0);
/// // alpha dt = 0.1: about (3/32) omega1 alpha dt^2.
/// let s = sampling_error_bound(10.0, 3.0, 0.01, 1e3).unwrap();
/// assert!((s - 3.0 * 0.01 * 0.03 / (32.0 * (1.0 - (-0.1f64).exp()))).abs() < 1e-15);
/// // alpha dt = 10: the 3/4 omega1 dt limit.
/// assert!((sampling_error_bound(1000.0, 3.0, 0.01, 1e3).unwrap() - 0.0225).abs() < 1e-15);
/// ```
pub fn sampling_error_bound(alpha: Real, omega1: Real, dt: Real, t: Real) -> Result<Real> {
    ensure_positive("alpha", alpha)?;
    check_non_negative("omega1", omega1)?;
    check_non_negative("dt", dt)?;
    check_non_negative("t", t)?;
    Ok(omega1 * dt * sampling_factor(alpha * dt) * -(-alpha * t).exp_m1())
}
