//! The chain the filter calls: fast active-set QP, clarabel fallback, slack-relaxed QP,
//! braking command; every answer re-checked against the constraints.

use super::active_set::{ActiveSetQp, ActiveSetSettings, ActiveSetStatus};
use super::check::{certifies_infeasibility, count_active, max_violation};
use super::clarabel_qp::{ClarabelQp, ClarabelSettings, ClarabelStatus};
use super::constraints::Constraints;
use super::Vector;
use crate::error::{ensure_all_finite, RdcbfError, Result};
use crate::math::{Real, VectorN, NDOF};

/// Dimension of the slack-relaxed QP: `u` and the scaled slack `s' = sqrt(rho) s`.
pub const NRELAXED: usize = NDOF + 1;
/// Default of [`QpSettings::feasibility_tolerance`].
pub const DEFAULT_FEASIBILITY_TOLERANCE: Real = 1e-7;
/// Default of [`QpSettings::slack_penalty`] (`rho`).
///
/// `1e6` makes a slack of `1e-3` (in the units of `b`, i.e. of `a . u`) cost as much as moving
/// `u` by `1`: the relaxed QP uses the slack only where the constraints really contradict each
/// other, while `sqrt(rho) = 1e3` keeps the scaled problem well conditioned.
pub const DEFAULT_SLACK_PENALTY: Real = 1e6;

/// Tunables of [`QpSolver`].
///
/// # Example
/// ```
/// use rdcbf::qp::QpSettings;
/// let s = QpSettings { slack_penalty: 1e8, ..QpSettings::default() };
/// assert_eq!(s.feasibility_tolerance, 1e-7);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSettings {
    /// The largest violation an answer may have to be accepted: `a_k . u >= b_k - tol |a_k|`
    /// for each row (`b_k <= tol` for a null row), `lo <= u <= hi` exactly (answers are
    /// clipped into the box). The relaxed answer is held to the same tolerance on the
    /// relaxed rows.
    pub feasibility_tolerance: Real,
    /// `rho` of the relaxed cost `|u - u_nom|² + rho s²` (see [`DEFAULT_SLACK_PENALTY`]).
    pub slack_penalty: Real,
    /// The fast path's settings (shared by the relaxed QP's fast path).
    pub active_set: ActiveSetSettings,
    /// The fallback's settings.
    pub fallback: ClarabelSettings,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            feasibility_tolerance: DEFAULT_FEASIBILITY_TOLERANCE,
            slack_penalty: DEFAULT_SLACK_PENALTY,
            active_set: ActiveSetSettings::default(),
            fallback: ClarabelSettings::default(),
        }
    }
}

impl QpSettings {
    /// Checks every tolerance and the penalty are finite and positive.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` naming the first bad field.
    ///
    /// # Example
    /// ```
    /// use rdcbf::qp::QpSettings;
    /// assert!(QpSettings::default().validate().is_ok());
    /// assert!(QpSettings { slack_penalty: -1.0, ..QpSettings::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("feasibility_tolerance", self.feasibility_tolerance),
            ("slack_penalty", self.slack_penalty),
            (
                "active_set.violation_tolerance",
                self.active_set.violation_tolerance,
            ),
            ("fallback.tolerance", self.fallback.tolerance),
            (
                "fallback.infeasibility_tolerance",
                self.fallback.infeasibility_tolerance,
            ),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(RdcbfError::InvalidArgument {
                    name,
                    reason: format!("must be finite and > 0, got {value}"),
                });
            }
        }
        Ok(())
    }
}

/// Which stage of the chain produced the answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum QpOutcome {
    /// The fast active-set solver, checked.
    Solved,
    /// Clarabel, checked, after the fast path failed or its answer failed the check.
    SolvedByFallback,
    /// The QP is infeasible (certified by the fast path's Farkas certificate or by clarabel)
    /// or both solvers failed on it; `u` solves the slack-relaxed QP and
    /// [`QpResult::slack`] is the slack it needed.
    Relaxed,
    /// Nothing worked: `u` is the braking command `0` clipped into `[lo, hi]`.
    Braking,
}

/// What [`QpSolver::solve`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpResult {
    /// The command, always finite and inside `[lo, hi]`.
    pub u: VectorN,
    /// Which stage produced `u`.
    pub outcome: QpOutcome,
    /// Iterations of the solver that produced `u` (active-set steps or clarabel interior
    /// point iterations; `0` for braking).
    pub iterations: usize,
    /// Constraints active at `u`: the final active set for the fast paths (rows, bounds and,
    /// for the relaxed QP, the slack's bound), else the rows and bounds holding with equality
    /// to within the feasibility tolerance.
    pub n_active: usize,
    /// [`max_violation`](super::max_violation) of `u` on the original (unrelaxed) rows and
    /// bounds: within the feasibility tolerance for `Solved` and `SolvedByFallback`, about
    /// the slack for `Relaxed`.
    pub max_violation: Real,
    /// The slack `s` of the relaxed QP (rows `a_k . u + s >= b_k`); `0` unless `Relaxed`.
    pub slack: Real,
    /// How the fast path on the original QP ended.
    pub fast_path: ActiveSetStatus,
    /// How the last clarabel solve of this call ended, if clarabel was called.
    pub fallback: Option<ClarabelStatus>,
}

/// The filter's QP solver: owns the workspaces of every stage.
///
/// Solves `minimize |u - u_nom|²  subject to  a_k . u >= b_k, lo <= u <= hi` by:
/// 1. the warm-started active-set solver; its answer is accepted after the check;
/// 2. clarabel, when the fast path fails, stops early, or its answer fails the check
///    (a fast-path infeasibility verdict whose certificate passes the check goes to 3);
/// 3. the slack-relaxed QP `minimize |u - u_nom|² + rho s²` subject to
///    `a_k . u + s >= b_k, s >= 0, lo <= u <= hi` when the QP is infeasible or both solvers
///    failed; with `s' = sqrt(rho) s` it is a projection in `N = 9`, solved by the active-set
///    solver and, failing that, by clarabel;
/// 4. the braking command.
///
/// After a warm-up solve at the largest row count, stages 1 and 3's fast path allocate
/// nothing.
///
/// # Example
/// ```
/// use rdcbf::math::VectorN;
/// use rdcbf::qp::{Constraints, QpOutcome, QpSolver};
/// let mut solver = QpSolver::default();
/// let mut cons = Constraints::with_capacity(32);
/// cons.push(&VectorN::x(), 0.5, 11); // u_0 >= 0.5
/// let (lo, hi) = (VectorN::repeat(-1.0), VectorN::repeat(1.0));
/// let res = solver.solve(&VectorN::zeros(), &cons, &lo, &hi).unwrap();
/// assert_eq!(res.outcome, QpOutcome::Solved);
/// assert!((res.u[0] - 0.5).abs() < 1e-12 && res.max_violation <= 1e-7);
///
/// cons.push(&-VectorN::x(), 0.0, 12); // u_0 <= 0 contradicts u_0 >= 0.5
/// let res = solver.solve(&VectorN::zeros(), &cons, &lo, &hi).unwrap();
/// assert_eq!(res.outcome, QpOutcome::Relaxed);
/// assert!((res.slack - 0.25).abs() < 1e-6); // u_0 = 0.25 misses both rows by 0.25
/// ```
#[derive(Debug, Clone)]
pub struct QpSolver {
    settings: QpSettings,
    fast: ActiveSetQp<NDOF>,
    relaxed_fast: ActiveSetQp<NRELAXED>,
    fallback: ClarabelQp,
    relaxed_rows: Constraints<NRELAXED>,
}

impl Default for QpSolver {
    fn default() -> Self {
        Self::build(0, QpSettings::default())
    }
}

impl QpSolver {
    /// A solver with the given settings.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` when the settings fail [`QpSettings::validate`].
    pub fn new(settings: QpSettings) -> Result<Self> {
        Self::with_capacity(0, settings)
    }

    /// A solver with room for `capacity` rows before any workspace allocates.
    ///
    /// # Arguments
    /// * `capacity` - the largest row count expected.
    /// * `settings` - the tunables.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` when the settings fail [`QpSettings::validate`].
    ///
    /// # Example
    /// ```
    /// use rdcbf::qp::{QpSettings, QpSolver};
    /// assert!(QpSolver::with_capacity(200, QpSettings::default()).is_ok());
    /// ```
    pub fn with_capacity(capacity: usize, settings: QpSettings) -> Result<Self> {
        settings.validate()?;
        Ok(Self::build(capacity, settings))
    }

    fn build(capacity: usize, settings: QpSettings) -> Self {
        Self {
            settings,
            fast: ActiveSetQp::with_capacity(capacity, settings.active_set),
            relaxed_fast: ActiveSetQp::with_capacity(capacity, settings.active_set),
            fallback: ClarabelQp::new(settings.fallback),
            relaxed_rows: Constraints::with_capacity(capacity),
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> &QpSettings {
        &self.settings
    }

    /// Forgets the warm starts of both fast paths.
    pub fn clear_warm_start(&mut self) {
        self.fast.clear_warm_start();
        self.relaxed_fast.clear_warm_start();
    }

    /// Solves the filter's QP (see the type's documentation for the chain).
    ///
    /// # Arguments
    /// * `u_nom` - the nominal command.
    /// * `cons` - the rows `a_k . u >= b_k` with their tags.
    /// * `lo`, `hi` - the command bounds (finite, `lo <= hi`).
    ///
    /// # Returns
    /// The answer and how it was found; `Err(NonFinite)` when an input is NaN or infinite and
    /// `Err(InvalidArgument)` when `lo > hi` somewhere. Never panics, never returns NaN.
    ///
    /// # Example
    /// ```
    /// use rdcbf::math::VectorN;
    /// use rdcbf::qp::{Constraints, QpSolver};
    /// use rdcbf::RdcbfError;
    /// let mut solver = QpSolver::default();
    /// let cons = Constraints::new();
    /// let (lo, hi) = (VectorN::repeat(1.0), VectorN::repeat(-1.0));
    /// let err = solver.solve(&VectorN::zeros(), &cons, &lo, &hi).unwrap_err();
    /// assert!(matches!(err, RdcbfError::InvalidArgument { name: "lo", .. }));
    /// ```
    pub fn solve(
        &mut self,
        u_nom: &VectorN,
        cons: &Constraints,
        lo: &VectorN,
        hi: &VectorN,
    ) -> Result<QpResult> {
        validate_inputs(u_nom, cons, lo, hi)?;
        let tol = self.settings.feasibility_tolerance;

        let fast = self.fast.solve(u_nom, cons, lo, hi);
        let mut infeasible = false;
        match fast.status {
            ActiveSetStatus::Optimal => {
                let u = clip(&fast.x, lo, hi);
                let violation = max_violation(&u, cons, lo, hi);
                if violation <= tol {
                    return Ok(QpResult {
                        u,
                        outcome: QpOutcome::Solved,
                        iterations: fast.iterations,
                        n_active: fast.n_active,
                        max_violation: violation,
                        slack: 0.0,
                        fast_path: fast.status,
                        fallback: None,
                    });
                }
            }
            ActiveSetStatus::Infeasible => {
                infeasible =
                    certifies_infeasibility(self.fast.certificate(cons), cons, lo, hi, tol);
            }
            ActiveSetStatus::IterationLimit
            | ActiveSetStatus::NumericalFailure
            | ActiveSetStatus::InvalidInput => {}
        }

        let mut fallback_status = None;
        if !infeasible {
            let sol = self.fallback.solve(u_nom, cons, lo, hi);
            fallback_status = Some(sol.status);
            if sol.status.is_solved() {
                let u = clip(&sol.x, lo, hi);
                let violation = max_violation(&u, cons, lo, hi);
                if violation <= tol {
                    return Ok(QpResult {
                        u,
                        outcome: QpOutcome::SolvedByFallback,
                        iterations: sol.iterations,
                        n_active: count_active(&u, cons, lo, hi, tol),
                        max_violation: violation,
                        slack: 0.0,
                        fast_path: fast.status,
                        fallback: fallback_status,
                    });
                }
            }
        }

        Ok(self.solve_relaxed(u_nom, cons, lo, hi, fast.status, fallback_status))
    }

    /// Stages 3 and 4: the slack-relaxed QP, then braking.
    fn solve_relaxed(
        &mut self,
        u_nom: &VectorN,
        cons: &Constraints,
        lo: &VectorN,
        hi: &VectorN,
        fast_path: ActiveSetStatus,
        mut fallback: Option<ClarabelStatus>,
    ) -> QpResult {
        let tol = self.settings.feasibility_tolerance;
        let root = self.settings.slack_penalty.sqrt();
        self.relaxed_rows.clear();
        for row in cons.iter() {
            self.relaxed_rows
                .push(&row.a.push(1.0 / root), row.b, row.tag);
        }
        let x0 = u_nom.push(0.0);
        let lo9 = lo.push(0.0);
        let hi9 = hi.push(Real::INFINITY);

        let accept = |x: &Vector<NRELAXED>, rows: &Constraints<NRELAXED>| {
            let u = clip(&x.fixed_rows::<NDOF>(0).into_owned(), lo, hi);
            let s_scaled = x[NDOF].max(0.0);
            let violation = max_violation(&u.push(s_scaled), rows, &lo9, &hi9);
            (violation <= tol).then_some((u, s_scaled / root))
        };

        let fast = self.relaxed_fast.solve(&x0, &self.relaxed_rows, &lo9, &hi9);
        let mut answer = None;
        if fast.status == ActiveSetStatus::Optimal {
            answer = accept(&fast.x, &self.relaxed_rows)
                .map(|(u, s)| (u, s, fast.iterations, Some(fast.n_active)));
        }
        if answer.is_none() {
            let sol = self.fallback.solve(&x0, &self.relaxed_rows, &lo9, &hi9);
            fallback = Some(sol.status);
            if sol.status.is_solved() {
                answer =
                    accept(&sol.x, &self.relaxed_rows).map(|(u, s)| (u, s, sol.iterations, None));
            }
        }
        match answer {
            Some((u, slack, iterations, n_active)) => QpResult {
                u,
                outcome: QpOutcome::Relaxed,
                iterations,
                n_active: n_active.unwrap_or_else(|| {
                    count_active(&u.push(slack * root), &self.relaxed_rows, &lo9, &hi9, tol)
                }),
                max_violation: max_violation(&u, cons, lo, hi),
                slack,
                fast_path,
                fallback,
            },
            None => {
                let u = clip(&VectorN::zeros(), lo, hi);
                QpResult {
                    u,
                    outcome: QpOutcome::Braking,
                    iterations: 0,
                    n_active: count_active(&u, cons, lo, hi, tol),
                    max_violation: max_violation(&u, cons, lo, hi),
                    slack: 0.0,
                    fast_path,
                    fallback,
                }
            }
        }
    }
}

/// `x` clipped into `[lo, hi]` (the bounds are hard; solvers meet them only to rounding).
fn clip<const N: usize>(x: &Vector<N>, lo: &Vector<N>, hi: &Vector<N>) -> Vector<N> {
    x.zip_zip_map(lo, hi, |v, l, h| v.max(l).min(h))
}

/// The typed errors of [`QpSolver::solve`].
fn validate_inputs(u_nom: &VectorN, cons: &Constraints, lo: &VectorN, hi: &VectorN) -> Result<()> {
    ensure_all_finite("u_nom", u_nom.iter())?;
    ensure_all_finite("lo", lo.iter())?;
    ensure_all_finite("hi", hi.iter())?;
    if !cons.is_finite() {
        for (k, row) in cons.iter().enumerate() {
            if !(row.b.is_finite() && row.a.iter().all(|v| v.is_finite())) {
                return Err(RdcbfError::NonFinite {
                    name: "constraints",
                    value: format!(
                        "row {k} (tag {}): a = {:?}, b = {}",
                        row.tag,
                        row.a.as_slice(),
                        row.b
                    ),
                });
            }
        }
        // Finite entries whose norm overflows.
        return Err(RdcbfError::NonFinite {
            name: "constraints",
            value: "a row norm overflows".to_string(),
        });
    }
    for i in 0..NDOF {
        if lo[i] > hi[i] {
            return Err(RdcbfError::InvalidArgument {
                name: "lo",
                reason: format!("lo[{i}] = {} > hi[{i}] = {}", lo[i], hi[i]),
            });
        }
    }
    Ok(())
}
