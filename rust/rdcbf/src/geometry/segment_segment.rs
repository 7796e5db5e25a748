//! Closest points between two segments: the paper's Algorithm 1 (section III-A-1).
//!
//! With `A(xi) = A0 + xi (A1 - A0)` and `B(tau) = B0 + tau (B1 - B0)`, the squared distance
//!
//! ```text
//! D(xi, tau) = z1 xi² - 2 z2 xi tau + z3 tau² + 2 z4 xi - 2 z5 tau + z6
//! ```
//!
//! is a convex quadratic on the unit square whose level curves are ellipses around the centre
//! `(xi_bar, tau_bar)`, the closest points of the two infinite lines. If the centre lies in the
//! square it is the minimiser. Otherwise the minimum is on the boundary of the square, on a side
//! the centre lies beyond (see [`closest_points_segment_segment`] for why), and each side is a
//! point-to-segment query. Parallel segments (`Delta = z1 z3 - z2² ~ 0`) and zero-length
//! segments have their own branches.

use super::point_segment::closest_points_point_segment;
use crate::math::{Point3, Real};

/// Segments whose directions satisfy `Delta <= PARALLEL_TOLERANCE * z1 * z3`, i.e.
/// `sin²(angle) <= PARALLEL_TOLERANCE` (angles below 1e-8 rad), are treated as parallel.
///
/// The parallel branch returns the best endpoint-to-segment pair, which can exceed the true
/// minimum only when the (almost parallel) segments overlap, and then by at most
/// `PARALLEL_TOLERANCE * max(|A1 - A0|², |B1 - B0|²) / 4`: `2.5e-17` of the squared length,
/// rounding level. Above the threshold `Delta`, computed as `|dA x dB|²` (whose rounding error
/// is about `1e-16 |dA| |dB|` on `|dA x dB|`), still has eight correct digits, enough to place the
/// ellipse centre relative to the unit square.
pub const PARALLEL_TOLERANCE: Real = 1e-16;

/// The closest points between segments `A0 -> A1` and `B0 -> B1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentSegment {
    /// Squared distance `|point_a - point_b|²`.
    pub d2: Real,
    /// Parameter on `A` in `[0, 1]`: `point_a = A0 + xi (A1 - A0)`.
    pub xi: Real,
    /// Parameter on `B` in `[0, 1]`: `point_b = B0 + tau (B1 - B0)`.
    pub tau: Real,
    /// The closest point on `A`.
    pub point_a: Point3,
    /// The closest point on `B`.
    pub point_b: Point3,
}

impl SegmentSegment {
    /// Builds the result from the two parameters, computing the points and `d2` from them.
    #[inline]
    fn at(a0: &Point3, a1: &Point3, b0: &Point3, b1: &Point3, xi: Real, tau: Real) -> Self {
        let point_a = a0 + (a1 - a0) * xi;
        let point_b = b0 + (b1 - b0) * tau;
        Self {
            d2: (point_a - point_b).norm_squared(),
            xi,
            tau,
            point_a,
            point_b,
        }
    }
}

/// Which side of the unit square a boundary candidate lies on.
#[derive(Clone, Copy)]
enum Side {
    /// `xi` fixed at 0 or 1: an endpoint of `A` against segment `B`.
    EndOfA(Real),
    /// `tau` fixed at 0 or 1: an endpoint of `B` against segment `A`.
    EndOfB(Real),
}

/// Minimum of `D` on one side of the unit square, as a point-to-segment query.
#[inline]
fn on_side(a0: &Point3, a1: &Point3, b0: &Point3, b1: &Point3, side: Side) -> SegmentSegment {
    match side {
        Side::EndOfA(xi) => {
            let p = if xi == 0.0 { a0 } else { a1 };
            let ps = closest_points_point_segment(p, b0, b1);
            SegmentSegment {
                d2: ps.d2,
                xi,
                tau: ps.xi,
                point_a: *p,
                point_b: ps.point_on_segment,
            }
        }
        Side::EndOfB(tau) => {
            let p = if tau == 0.0 { b0 } else { b1 };
            let ps = closest_points_point_segment(p, a0, a1);
            SegmentSegment {
                d2: ps.d2,
                xi: ps.xi,
                tau,
                point_a: ps.point_on_segment,
                point_b: *p,
            }
        }
    }
}

/// The better (smaller `d2`; the first on ties) of two candidates.
#[inline]
fn better(x: SegmentSegment, y: SegmentSegment) -> SegmentSegment {
    if y.d2 < x.d2 {
        y
    } else {
        x
    }
}

/// Closest points between the segments `A0 -> A1` and `B0 -> B1` (paper Algorithm 1).
///
/// Branches, in order:
/// 1. both segments of zero length: the two points;
/// 2. one segment of zero length: point-to-segment;
/// 3. parallel (`Delta <= PARALLEL_TOLERANCE z1 z3`): the best of the four endpoint-to-segment
///    queries (the paper lists only `A0` and `A1` against `B`, which misses a short `B` lying
///    beside the middle of `A`);
/// 4. otherwise the ellipse centre `(xi_bar, tau_bar)`; if it lies in `[0, 1]²` it is the
///    answer, else the critical point on the boundary: the minimum over the sides the centre
///    lies beyond (`xi_bar < 0` gives side `xi = 0`, and so on; one or two point-to-segment
///    queries). Those sides suffice: at the minimiser `x*` the optimality conditions read
///    `H (x* - x_bar) = m`, `m = sum mu_i n_i` over the active sides (inward normals `n_i`,
///    multipliers `mu_i >= 0`, `H` positive definite), so `m·(x* - x_bar) = mᵀ H⁻¹ m > 0` and
///    some active side with `mu_i > 0` has `n_i·x_bar < n_i·x*`: the centre lies beyond a side
///    through `x*`.
///
/// `Delta` and the centre use the cross-product forms `Delta = |dA x dB|²`,
/// `xi_bar = ((B0 - A0) x dB)·(dA x dB) / Delta`, `tau_bar = ((B0 - A0) x dA)·(dA x dB) / Delta`,
/// equal to the paper's `z1 z3 - z2²`, `(z2 z5 - z3 z4) / Delta` and `(z1 z5 - z2 z4) / Delta` by
/// Lagrange's identity but free of their cancellation for nearly parallel segments.
///
/// # Arguments
/// * `a0`, `a1` - endpoints of segment `A` (on the robot, `xi` is its parameter).
/// * `b0`, `b1` - endpoints of segment `B`.
///
/// # Returns
/// `d2`, the parameters `xi`, `tau` in `[0, 1]` and the two closest points; `d2` is computed
/// from the returned points.
///
/// # Example
/// ```
/// use rdcbf::geometry::closest_points_segment_segment;
/// use rdcbf::math::Point3;
/// // Two skew segments one unit apart, crossing at their middles when seen from above.
/// let r = closest_points_segment_segment(
///     &Point3::new(-1.0, 0.0, 0.0),
///     &Point3::new(1.0, 0.0, 0.0),
///     &Point3::new(0.0, -1.0, 1.0),
///     &Point3::new(0.0, 1.0, 1.0),
/// );
/// assert_eq!((r.xi, r.tau, r.d2), (0.5, 0.5, 1.0));
/// ```
pub fn closest_points_segment_segment(
    a0: &Point3,
    a1: &Point3,
    b0: &Point3,
    b1: &Point3,
) -> SegmentSegment {
    let da = a1 - a0;
    let db = b1 - b0;
    let z1 = da.norm_squared();
    let z3 = db.norm_squared();

    // Branches 1 and 2: zero-length segments.
    if z1 <= 0.0 && z3 <= 0.0 {
        return SegmentSegment::at(a0, a1, b0, b1, 0.0, 0.0);
    }
    if z1 <= 0.0 {
        return on_side(a0, a1, b0, b1, Side::EndOfA(0.0));
    }
    if z3 <= 0.0 {
        return on_side(a0, a1, b0, b1, Side::EndOfB(0.0));
    }

    let n = da.cross(&db);
    let delta = n.norm_squared();

    // Branch 3: parallel segments; the minimum lies on the boundary of the square (or, if the
    // segments overlap, along a whole segment of the square that reaches the boundary).
    if delta <= PARALLEL_TOLERANCE * z1 * z3 {
        let a_ends = better(
            on_side(a0, a1, b0, b1, Side::EndOfA(0.0)),
            on_side(a0, a1, b0, b1, Side::EndOfA(1.0)),
        );
        let b_ends = better(
            on_side(a0, a1, b0, b1, Side::EndOfB(0.0)),
            on_side(a0, a1, b0, b1, Side::EndOfB(1.0)),
        );
        return better(a_ends, b_ends);
    }

    // Branch 4: the ellipse centre, then the boundary if it lies outside the square.
    let w = b0 - a0;
    let xi_bar = w.cross(&db).dot(&n) / delta;
    let tau_bar = w.cross(&da).dot(&n) / delta;
    let xi_inside = (0.0..=1.0).contains(&xi_bar);
    let tau_inside = (0.0..=1.0).contains(&tau_bar);
    if xi_inside && tau_inside {
        return SegmentSegment::at(a0, a1, b0, b1, xi_bar, tau_bar);
    }
    let side_of_a = (!xi_inside).then_some(Side::EndOfA(if xi_bar < 0.0 { 0.0 } else { 1.0 }));
    let side_of_b = (!tau_inside).then_some(Side::EndOfB(if tau_bar < 0.0 { 0.0 } else { 1.0 }));
    match (side_of_a, side_of_b) {
        (Some(sa), Some(sb)) => better(on_side(a0, a1, b0, b1, sa), on_side(a0, a1, b0, b1, sb)),
        (Some(s), None) | (None, Some(s)) => on_side(a0, a1, b0, b1, s),
        // Unreachable for finite input (one of the two is outside); NaN input lands here and
        // yields NaN through the centre.
        (None, None) => SegmentSegment::at(a0, a1, b0, b1, xi_bar, tau_bar),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_overlapping_short_b_beside_the_middle_of_a() {
        // The paper's parallel rule (A0, A1 against B only) would report 1 + 1 = 2 here.
        let r = closest_points_segment_segment(
            &Point3::new(-2.0, 0.0, 0.0),
            &Point3::new(2.0, 0.0, 0.0),
            &Point3::new(-0.5, 1.0, 0.0),
            &Point3::new(0.5, 1.0, 0.0),
        );
        assert_eq!(r.d2, 1.0);
    }

    #[test]
    fn centre_beyond_one_side() {
        // Lines cross at xi = 1.5 (beyond A1): the answer is A1 against B.
        let r = closest_points_segment_segment(
            &Point3::new(0.0, 0.0, 0.0),
            &Point3::new(1.0, 0.0, 0.0),
            &Point3::new(1.5, -1.0, 0.0),
            &Point3::new(1.5, 1.0, 0.0),
        );
        assert_eq!((r.xi, r.tau, r.d2), (1.0, 0.5, 0.25));
    }
}
