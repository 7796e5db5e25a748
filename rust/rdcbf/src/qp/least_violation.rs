//! The least-violation relaxation of an infeasible QP
//! ([`Relaxation::LeastViolation`](super::Relaxation::LeastViolation)).
//!
//! Its method, constants and the reason for a sequence of small problems rather than one
//! weighted projection are documented on
//! [`Relaxation::LeastViolation`](super::Relaxation::LeastViolation); this module holds the
//! workspaces and the two stages.

use super::active_set::{ActiveSetQp, ActiveSetSettings, ActiveSetStatus};
use super::check::{count_active, max_violation_by_priority, max_violation_of_classes};
use super::clarabel_qp::{ClarabelQp, ClarabelStatus};
use super::constraints::{row_scale, Constraints, N_PRIORITIES};
use super::Vector;
use crate::math::{Real, VectorN, NDOF};

/// Dimension of stage A's problems: `u` and one class's violation `t`.
pub const NLEAST: usize = NDOF + 1;

/// The pull `M` of stage A: the class's violation `t` starts at `-M`, so each stage-A
/// projection minimises `M t + ½|u - u_ref|² + ½t²`.
///
/// The projection lands exactly on the least-violation face once `M` exceeds about
/// `|u_ref - u*| / lambda`, where `lambda` is the LP's smallest positive multiplier
/// (how much the violation falls per unit of a row's right-hand side): with commands of
/// order 1 and distances up to ~10 that covers `lambda >= 1e-3`, i.e. all but nearly parallel
/// contradictory rows (those take a repetition, see
/// [`Relaxation::LeastViolation`](super::Relaxation::LeastViolation)). The steps of the dual
/// active-set method grow with `M`, and with them the rounding of the answer (`~M x 1e-16`):
/// `1e4` keeps that at `1e-12`, of the order of the stages' row tolerance
/// ([`LEAST_VIOLATION_SOLVER_TOLERANCE`]) and two orders below the margin
/// ([`LEAST_VIOLATION_TOLERANCE`]).
pub const LEAST_VIOLATION_PULL: Real = 1e4;

/// The most stage-A projections per class (the first and its repetitions, see
/// [`Relaxation::LeastViolation`](super::Relaxation::LeastViolation)): the first usually
/// reaches the least violation and proves it (see [`LEAST_VIOLATION_CONE_TOLERANCE`]), finite
/// termination otherwise usually takes one repetition; a class still improving after eight
/// keeps its best answer, which is then not least but is reported as it is. Each repetition
/// moves the answer by about `M lambda` along a direction of small multiplier `lambda`: with
/// four, a row whose coefficient on one joint was 3e-5 of its norm (the proptest case in
/// `tests/qp_least_violation.proptest-regressions`) stopped 2.4e-5 above the least violation,
/// worse than the shared slack; it takes six.
pub const LEAST_VIOLATION_MAX_STEPS: usize = 8;

/// The margin (in units of `u`) by which stage B relaxes each class beyond its least
/// violation, and by which a stage-A repetition must lower the violation to count as
/// progress.
///
/// `1e-10`, a thousand times [`LEAST_VIOLATION_SOLVER_TOLERANCE`]: stage A's answer is then
/// feasible for stage B with a margin the solver resolves, so that stage B is not an empty
/// set by rounding, while each class's violation at the answer stays within about `1e-10`
/// of its least value (this margin, plus the solver's tolerance for stage A and for stage B
/// and rounding), far below anything physical (the filter's rows are in m/s and rad/s) and
/// below the `1e-7` to which answers of the chain are held.
pub const LEAST_VIOLATION_TOLERANCE: Real = 1e-10;

/// How far from the cone of the active constraints' normals the direction of the violation `t`
/// may be (the orthogonal part's length and the most negative coefficient, for unit normals)
/// for a stage-A projection to count as least without a repetition: rounding of the
/// factorisation (`~1e-15` for the well-conditioned active sets that pass) with room.
pub const LEAST_VIOLATION_CONE_TOLERANCE: Real = 1e-12;

/// The row tolerance of the active-set solver in both stages (in units of `u`), in place of
/// [`ActiveSetSettings::violation_tolerance`] (whose iteration cap and warm start the stages
/// do use).
///
/// Where a class's least violation is positive its rows meet on a face of lower dimension,
/// and stage B's feasible set is a sliver of width `2 x` [`LEAST_VIOLATION_TOLERANCE`]
/// around it, often with more than `N` rows tight at the answer. With the fast path's
/// `1e-10` the sliver is as thin as the tolerance and the dual method declares it empty
/// (about 1 QP in 500 with several classes in contradiction, and once in 200 steps of the
/// allocation test's sequence); at `1e-13`, three orders below the sliver and two above the
/// rounding of a residual of data of order 1 to 10 (`~1e-15`), that no longer happened in
/// 15 000 random infeasible QPs but once. It also keeps stage A's measured violations within
/// `~1e-13` of the solver's.
pub const LEAST_VIOLATION_SOLVER_TOLERANCE: Real = 1e-13;

/// The workspaces of the least-violation relaxation: one stage-A solver per class (each
/// warm-started by its own active set across steps), stage B's solver, and the rows of both
/// stages, rebuilt each call in reserved storage.
#[derive(Debug, Clone)]
pub(crate) struct LeastViolation {
    stage_a: [ActiveSetQp<NLEAST>; N_PRIORITIES],
    stage_b: ActiveSetQp<NDOF>,
    rows_a: Constraints<NLEAST>,
    rows_b: Constraints<NDOF>,
}

/// What [`LeastViolation::solve`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Answer {
    /// The command, inside the box.
    pub(crate) u: VectorN,
    /// The largest violation of each class's rows at `u` (see
    /// [`max_violation_by_priority`]).
    pub(crate) slacks: [Real; N_PRIORITIES],
    /// Iterations of every solve of both stages.
    pub(crate) iterations: usize,
    /// The final active set of stage B's fast path, else the rows and bounds of stage B's
    /// problem holding with equality to within the feasibility tolerance.
    pub(crate) n_active: usize,
    /// The status of clarabel, if stage B called it.
    pub(crate) fallback: Option<ClarabelStatus>,
}

impl LeastViolation {
    /// Workspaces with room for `capacity` rows.
    pub(crate) fn with_capacity(capacity: usize, settings: ActiveSetSettings) -> Self {
        let settings = ActiveSetSettings {
            violation_tolerance: LEAST_VIOLATION_SOLVER_TOLERANCE,
            ..settings
        };
        Self {
            stage_a: std::array::from_fn(|_| ActiveSetQp::with_capacity(capacity, settings)),
            stage_b: ActiveSetQp::with_capacity(capacity, settings),
            rows_a: Constraints::with_capacity(capacity),
            rows_b: Constraints::with_capacity(capacity),
        }
    }

    /// Forgets the warm starts of every stage.
    pub(crate) fn clear_warm_start(&mut self) {
        for qp in &mut self.stage_a {
            qp.clear_warm_start();
        }
        self.stage_b.clear_warm_start();
    }

    /// Stages A and B (see [`Relaxation::LeastViolation`](super::Relaxation::LeastViolation))
    /// on validated inputs.
    ///
    /// # Arguments
    /// * `u_nom`, `cons`, `lo`, `hi` - the QP (finite, `lo <= hi`).
    /// * `feasibility_tolerance` - for counting the active constraints of a clarabel answer.
    /// * `fallback` - clarabel, for stage B.
    pub(crate) fn solve(
        &mut self,
        u_nom: &VectorN,
        cons: &Constraints,
        lo: &VectorN,
        hi: &VectorN,
        feasibility_tolerance: Real,
        fallback: &mut ClarabelQp,
    ) -> Answer {
        let tol = LEAST_VIOLATION_TOLERANCE;
        // A class holds its fixed slack when it is violated by at most this beyond it.
        let margin = tol + 2.0 * LEAST_VIOLATION_SOLVER_TOLERANCE;
        let mut present = [false; N_PRIORITIES];
        for &p in cons.priorities() {
            present[usize::from(p)] = true;
        }
        let holds = |v: &[Real; N_PRIORITIES], fixed: &[Real; N_PRIORITIES], classes: usize| {
            (0..classes).all(|j| v[j] <= fixed[j] + margin)
        };

        // Stage A.
        let lo_a = lo.push(0.0);
        let hi_a = hi.push(Real::INFINITY);
        let mut fixed = [0.0; N_PRIORITIES];
        let mut u = clip(u_nom, lo, hi);
        let mut iterations = 0;
        let mut e_t = Vector::<NLEAST>::zeros();
        e_t[NDOF] = 1.0;
        for c in 0..N_PRIORITIES {
            if !present[c] {
                continue;
            }
            let mut violation = max_violation_of_classes(&u, cons, c..c + 1)[c];
            if violation <= tol {
                // Nothing to lower: the class holds at `u` to the tolerance.
                fixed[c] = violation.max(0.0);
                continue;
            }
            self.fill_stage_a(cons, c, &fixed);
            let qp = &mut self.stage_a[c];
            let mut x0 = u_nom.push(-LEAST_VIOLATION_PULL);
            for _ in 0..LEAST_VIOLATION_MAX_STEPS {
                let sol = qp.solve(&x0, &self.rows_a, &lo_a, &hi_a);
                iterations += sol.iterations;
                if sol.status != ActiveSetStatus::Optimal {
                    break;
                }
                let u_new = clip(&sol.x.fixed_rows::<NDOF>(0).into_owned(), lo, hi);
                let v_new = max_violation_of_classes(&u_new, cons, 0..c + 1);
                if !(holds(&v_new, &fixed, c) && v_new[c] < violation) {
                    break;
                }
                let progress = violation - v_new[c];
                (u, violation) = (u_new, v_new[c]);
                // Least for the class when `t` cannot fall along the active constraints:
                // `e_t` in their cone (the LP's optimality conditions), checked on the
                // factorisation at hand; otherwise another projection decides.
                let least = qp.active_cone_contains(&e_t, LEAST_VIOLATION_CONE_TOLERANCE);
                if violation <= tol || progress <= tol || least {
                    break;
                }
                x0 = u.push(sol.x[NDOF].max(0.0) - LEAST_VIOLATION_PULL);
            }
            fixed[c] = violation.max(0.0);
        }

        // Stage B.
        self.rows_b.clear();
        for row in cons.iter() {
            let relax = (fixed[usize::from(row.priority)] + tol) * row_scale(row.norm);
            self.rows_b
                .push_with_norm(row.a, row.b - relax, row.tag, row.priority, row.norm);
        }
        let accept = |x: &VectorN| {
            let u = clip(x, lo, hi);
            let v = max_violation_by_priority(&u, cons);
            holds(&v, &fixed, N_PRIORITIES).then_some((u, v))
        };
        let sol = self.stage_b.solve(u_nom, &self.rows_b, lo, hi);
        iterations += sol.iterations;
        if sol.status == ActiveSetStatus::Optimal {
            if let Some((u, slacks)) = accept(&sol.x) {
                return Answer {
                    u,
                    slacks: clamp(slacks),
                    iterations,
                    n_active: sol.n_active,
                    fallback: None,
                };
            }
        }
        let sol = fallback.solve(u_nom, &self.rows_b, lo, hi);
        iterations += sol.iterations;
        let answer = if sol.status.is_solved() {
            accept(&sol.x)
        } else {
            None
        };
        let (u, slacks) = answer.unwrap_or_else(|| (u, max_violation_by_priority(&u, cons)));
        Answer {
            u,
            slacks: clamp(slacks),
            iterations,
            n_active: count_active(&u, &self.rows_b, lo, hi, feasibility_tolerance),
            fallback: Some(sol.status),
        }
    }

    /// Stage A's rows for class `c`: its own rows with the violation `t` as the ninth
    /// variable, the higher classes at their fixed slacks, the lower classes left out.
    fn fill_stage_a(&mut self, cons: &Constraints, c: usize, fixed: &[Real; N_PRIORITIES]) {
        self.rows_a.clear();
        for row in cons.iter() {
            let p = usize::from(row.priority);
            let scale = row_scale(row.norm);
            if p == c {
                // |(a, scale)| = sqrt(|a|² + scale²): sqrt(2) |a|, or sqrt(|a|² + 1) for a null
                // row.
                let norm = if scale == row.norm {
                    std::f64::consts::SQRT_2 * row.norm
                } else {
                    (row.norm * row.norm + 1.0).sqrt()
                };
                self.rows_a
                    .push_with_norm(&row.a.push(scale), row.b, row.tag, 0, norm);
            } else if p < c {
                let b = row.b - (fixed[p] + LEAST_VIOLATION_TOLERANCE) * scale;
                self.rows_a
                    .push_with_norm(&row.a.push(0.0), b, row.tag, 0, row.norm);
            }
        }
    }
}

/// Violations as slacks: never negative.
fn clamp(v: [Real; N_PRIORITIES]) -> [Real; N_PRIORITIES] {
    v.map(|x| x.max(0.0))
}

/// `x` clipped into `[lo, hi]`.
fn clip<const N: usize>(x: &Vector<N>, lo: &Vector<N>, hi: &Vector<N>) -> Vector<N> {
    x.zip_zip_map(lo, hi, |v, l, h| v.max(l).min(h))
}

#[cfg(test)]
mod tests {
    use super::*;

    type V3 = Vector<3>;

    #[test]
    fn the_cone_check_recognises_a_linear_programs_optimum() {
        // Rows x_0 + x_2 >= 1 and -x_0 + x_2 >= 1 (the LP min x_2 has its optimum at x_2 = 1,
        // x_0 = 0), projected from far below along x_2.
        let mut rows = Constraints::<3>::new();
        rows.push(&V3::new(1.0, 0.0, 1.0), 1.0, 0);
        rows.push(&V3::new(-1.0, 0.0, 1.0), 1.0, 1);
        let inf = V3::repeat(Real::INFINITY);
        let mut qp = ActiveSetQp::<3>::with_capacity(2, ActiveSetSettings::default());
        let e = V3::z();
        let sol = qp.solve(
            &V3::new(0.3, 0.5, -LEAST_VIOLATION_PULL),
            &rows,
            &-inf,
            &inf,
        );
        assert_eq!(sol.status, ActiveSetStatus::Optimal);
        assert!((sol.x - V3::new(0.0, 0.5, 1.0)).amax() < 1e-12, "{}", sol.x);
        assert!(qp.active_cone_contains(&e, LEAST_VIOLATION_CONE_TOLERANCE));
        // From nearby only one row binds: the projection does not minimise x_2.
        let sol = qp.solve(&V3::new(3.0, 0.0, -1.0), &rows, &-inf, &inf);
        assert_eq!(sol.status, ActiveSetStatus::Optimal);
        assert_eq!(sol.n_active, 1);
        assert!(!qp.active_cone_contains(&e, LEAST_VIOLATION_CONE_TOLERANCE));
        // Nothing is claimed after a failed solve.
        rows.push(&V3::new(0.0, 0.0, -1.0), -0.5, 2); // x_2 <= 0.5
        let sol = qp.solve(&V3::zeros(), &rows, &-inf, &inf);
        assert_eq!(sol.status, ActiveSetStatus::Infeasible);
        assert!(!qp.active_cone_contains(&e, LEAST_VIOLATION_CONE_TOLERANCE));
    }
}
