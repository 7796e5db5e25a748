//! The reference and fallback solver: the same projection QP handed to clarabel's interior
//! point method, which also certifies infeasibility.
//!
//! Clarabel solves `min ½ xᵀPx + qᵀx` subject to `Ax + s = b`, `s >= 0`. It is given the
//! projection in the shift `d = x - x0`: `P = I`, `q = 0`, and each constraint becomes one row
//! of `A d <= b`, namely `-a_k . d <= a_k . x0 - b_k` for a row and `-d_i <= x0_i - lo_i`,
//! `d_i <= hi_i - x0_i` for the finite bounds. Without the shift the objective carries the
//! constant `-½|x0|²`, clarabel's relative gap is measured against it, and when the projection
//! barely moves `x0` (weakly active rows) the answer is off by about `sqrt(gap |x0|²)`, i.e.
//! `1e-6`.
//!
//! The CSC arrays are rebuilt in buffers kept across calls; clarabel itself is constructed anew
//! each call (its data-update API needs an unchanged sparsity pattern, i.e. the same row count)
//! and allocates inside, which is acceptable on the fallback path.
//!
//! Accuracy: at the default tolerance `1e-10` the answer is within about `1e-8` of the
//! projection on well-posed problems, but up to `~1e-5` when rows are weakly active
//! (interior-point methods converge as the square root of the gap there). Every answer is
//! re-checked for feasibility by [`QpSolver`](super::QpSolver), so this costs optimality, never
//! safety.

use super::constraints::Constraints;
use super::Vector;
use crate::math::Real;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// Default of [`ClarabelSettings::tolerance`].
pub const DEFAULT_FALLBACK_TOLERANCE: Real = 1e-10;
/// Default of [`ClarabelSettings::infeasibility_tolerance`].
pub const DEFAULT_FALLBACK_INFEASIBILITY_TOLERANCE: Real = 1e-8;
/// Default of [`ClarabelSettings::max_iterations`].
pub const DEFAULT_FALLBACK_MAX_ITERATIONS: u32 = 200;

/// The clarabel settings that matter here; everything else is clarabel's default, except that
/// printing and presolve are always off.
///
/// # Example
/// ```
/// use rdcbf::qp::ClarabelSettings;
/// let s = ClarabelSettings::default();
/// assert_eq!(s.tolerance, 1e-10);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClarabelSettings {
    /// Absolute and relative duality-gap tolerance and feasibility tolerance (`tol_gap_abs`,
    /// `tol_gap_rel`, `tol_feas`).
    pub tolerance: Real,
    /// Absolute and relative infeasibility tolerance (`tol_infeas_abs`, `tol_infeas_rel`).
    pub infeasibility_tolerance: Real,
    /// Interior-point iteration cap (`max_iter`).
    pub max_iterations: u32,
}

impl Default for ClarabelSettings {
    fn default() -> Self {
        Self {
            tolerance: DEFAULT_FALLBACK_TOLERANCE,
            infeasibility_tolerance: DEFAULT_FALLBACK_INFEASIBILITY_TOLERANCE,
            max_iterations: DEFAULT_FALLBACK_MAX_ITERATIONS,
        }
    }
}

/// How a clarabel solve ended (clarabel's `SolverStatus`, plus setup failure).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ClarabelStatus {
    /// Solved to the requested tolerance.
    Solved,
    /// Solved to clarabel's reduced tolerance.
    AlmostSolved,
    /// Certified primal infeasible.
    PrimalInfeasible,
    /// Primal infeasible at clarabel's reduced tolerance.
    AlmostPrimalInfeasible,
    /// The iteration cap was reached.
    MaxIterations,
    /// Clarabel stopped for a numerical error or a lack of progress.
    NumericalError,
    /// Any other clarabel status (dual infeasible, time limit, unsolved): not expected for a
    /// strongly convex QP, reported rather than hidden.
    Other,
    /// Clarabel refused to build the problem.
    SetupFailed,
}

impl ClarabelStatus {
    fn from_clarabel(status: SolverStatus) -> Self {
        match status {
            SolverStatus::Solved => Self::Solved,
            SolverStatus::AlmostSolved => Self::AlmostSolved,
            SolverStatus::PrimalInfeasible => Self::PrimalInfeasible,
            SolverStatus::AlmostPrimalInfeasible => Self::AlmostPrimalInfeasible,
            SolverStatus::MaxIterations => Self::MaxIterations,
            SolverStatus::NumericalError | SolverStatus::InsufficientProgress => {
                Self::NumericalError
            }
            SolverStatus::Unsolved
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostDualInfeasible
            | SolverStatus::MaxTime
            | SolverStatus::CallbackTerminated => Self::Other,
        }
    }

    /// Whether clarabel returned a primal solution (at full or reduced accuracy).
    pub fn is_solved(self) -> bool {
        matches!(self, Self::Solved | Self::AlmostSolved)
    }

    /// Whether clarabel reported primal infeasibility (at full or reduced accuracy).
    pub fn is_infeasible(self) -> bool {
        matches!(self, Self::PrimalInfeasible | Self::AlmostPrimalInfeasible)
    }
}

/// The outcome of one [`ClarabelQp::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClarabelSolution<const N: usize> {
    /// Clarabel's `x` when it is finite and the status says solved; `x0` otherwise.
    pub x: Vector<N>,
    /// How the solve ended.
    pub status: ClarabelStatus,
    /// Interior-point iterations.
    pub iterations: usize,
}

/// The projection QP through clarabel, with its problem buffers kept across calls.
///
/// # Example
/// ```
/// use rdcbf::math::VectorN;
/// use rdcbf::qp::{ClarabelQp, ClarabelSettings, ClarabelStatus, Constraints};
/// let mut cons = Constraints::new();
/// cons.push(&VectorN::repeat(1.0), 4.0, 0); // sum(u) >= 4
/// let mut qp = ClarabelQp::new(ClarabelSettings::default());
/// let (lo, hi) = (VectorN::repeat(-1.0), VectorN::repeat(1.0));
/// let sol = qp.solve(&VectorN::zeros(), &cons, &lo, &hi);
/// assert_eq!(sol.status, ClarabelStatus::Solved);
/// assert!((sol.x - VectorN::repeat(0.5)).norm() < 1e-7);
/// ```
#[derive(Debug, Clone)]
pub struct ClarabelQp {
    settings: ClarabelSettings,
    p: CscMatrix<Real>,
    a: CscMatrix<Real>,
    q: Vec<Real>,
    b: Vec<Real>,
}

impl ClarabelQp {
    /// A solver with empty buffers.
    ///
    /// # Arguments
    /// * `settings` - tolerances and iteration cap.
    pub fn new(settings: ClarabelSettings) -> Self {
        Self {
            settings,
            p: CscMatrix::zeros((0, 0)),
            a: CscMatrix::zeros((0, 0)),
            q: Vec::new(),
            b: Vec::new(),
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> &ClarabelSettings {
        &self.settings
    }

    /// The full clarabel settings: ours, printing and presolve off, the rest clarabel's.
    fn clarabel_settings(&self) -> DefaultSettings<Real> {
        let s = &self.settings;
        DefaultSettings {
            verbose: false,
            presolve_enable: false,
            max_iter: s.max_iterations,
            tol_gap_abs: s.tolerance,
            tol_gap_rel: s.tolerance,
            tol_feas: s.tolerance,
            tol_infeas_abs: s.infeasibility_tolerance,
            tol_infeas_rel: s.infeasibility_tolerance,
            ..DefaultSettings::default()
        }
    }

    /// Fills `P`, `q`, `A`, `b` for the projection of `x0` in the shift `d = x - x0`; returns
    /// the row count of `A`.
    fn build<const N: usize>(
        &mut self,
        x0: &Vector<N>,
        cons: &Constraints<N>,
        lo: &Vector<N>,
        hi: &Vector<N>,
    ) -> usize {
        let m = cons.len();
        // Row indices of the finite bounds, after the constraint rows.
        let mut lower_row = [None; N];
        let mut upper_row = [None; N];
        let mut rows = m;
        for i in 0..N {
            if lo[i].is_finite() {
                lower_row[i] = Some(rows);
                rows += 1;
            }
            if hi[i].is_finite() {
                upper_row[i] = Some(rows);
                rows += 1;
            }
        }

        let p = &mut self.p;
        (p.m, p.n) = (N, N);
        p.colptr.clear();
        p.colptr.extend(0..=N);
        p.rowval.clear();
        p.rowval.extend(0..N);
        p.nzval.clear();
        p.nzval.resize(N, 1.0);

        self.q.clear();
        self.q.resize(N, 0.0);

        let a = &mut self.a;
        (a.m, a.n) = (rows, N);
        a.colptr.clear();
        a.rowval.clear();
        a.nzval.clear();
        a.colptr.push(0);
        for j in 0..N {
            for (k, normal) in cons.normals().iter().enumerate() {
                a.rowval.push(k);
                a.nzval.push(-normal[j]);
            }
            if let Some(r) = lower_row[j] {
                a.rowval.push(r);
                a.nzval.push(-1.0);
            }
            if let Some(r) = upper_row[j] {
                a.rowval.push(r);
                a.nzval.push(1.0);
            }
            a.colptr.push(a.rowval.len());
        }

        self.b.clear();
        self.b.extend(cons.iter().map(|row| row.a.dot(x0) - row.b));
        for i in 0..N {
            if lower_row[i].is_some() {
                self.b.push(x0[i] - lo[i]);
            }
            if upper_row[i].is_some() {
                self.b.push(hi[i] - x0[i]);
            }
        }
        rows
    }

    /// Projects `x0` onto `{x : a_k . x >= b_k, lo <= x <= hi}` with clarabel.
    ///
    /// # Arguments
    /// * `x0` - the point to project.
    /// * `cons` - the rows.
    /// * `lo`, `hi` - the bounds; infinite entries are left out of the problem.
    ///
    /// # Returns
    /// Clarabel's answer with its status mapped to [`ClarabelStatus`]. Inputs are not
    /// validated here ([`QpSolver`](super::QpSolver) does that); with no constraint at all the
    /// answer is `x0` without calling clarabel.
    pub fn solve<const N: usize>(
        &mut self,
        x0: &Vector<N>,
        cons: &Constraints<N>,
        lo: &Vector<N>,
        hi: &Vector<N>,
    ) -> ClarabelSolution<N> {
        let rows = self.build(x0, cons, lo, hi);
        if rows == 0 {
            return ClarabelSolution {
                x: *x0,
                status: ClarabelStatus::Solved,
                iterations: 0,
            };
        }
        let cones = [SupportedConeT::NonnegativeConeT(rows)];
        let settings = self.clarabel_settings();
        let mut solver =
            match DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &cones, settings) {
                Ok(solver) => solver,
                Err(_) => {
                    return ClarabelSolution {
                        x: *x0,
                        status: ClarabelStatus::SetupFailed,
                        iterations: 0,
                    }
                }
            };
        solver.solve();
        let solution = &solver.solution;
        let mut status = ClarabelStatus::from_clarabel(solution.status);
        let iterations = solution.iterations as usize;
        let mut x = *x0;
        if status.is_solved() {
            if solution.x.len() == N && solution.x.iter().all(|v| v.is_finite()) {
                x += Vector::<N>::from_column_slice(&solution.x);
            } else {
                status = ClarabelStatus::NumericalError;
            }
        }
        ClarabelSolution {
            x,
            status,
            iterations,
        }
    }
}
