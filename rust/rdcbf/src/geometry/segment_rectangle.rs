//! Closest points between a segment and a rectangle in space: the paper's Algorithm 2
//! (section III-A-2), made exact.
//!
//! In the rectangle's frame (in-plane coordinates `s`, `t`, height `z` along the normal) the
//! projection `l_proj` of the segment is clipped to the rectangle. The clipped part is the
//! paper's `l_c` for one intersection point (`I` to the inner projected endpoint) and for two
//! (`I0` to `I1`), or the whole projection when it lies inside. Over the points of the segment
//! above `l_c` the distance is the height `|z|`, linear along the segment: a sign change means the
//! segment pierces the rectangle (distance 0), else the better end of the clipped interval wins.
//!
//! The paper's `l_c` alone is not enough: a segment can leave the region above the rectangle and
//! come closer to an edge than to any point of `l_c` (regression test
//! `paper_lc_alone_misses_the_edge_minimum`). So, as for `n = 0`, every edge the segment passes
//! beyond (some endpoint strictly outside that edge's line) is also tried with Algorithm 1, and
//! the minimum of all candidates is returned. This is exact: at the closest pair `(a*, b*)`,
//! `a* - b*` lies in the normal cone of the rectangle at `b*`; if it has an in-plane component
//! outward across an edge, `a*` lies beyond that edge and `b*` is on it; if not, `a*` projects
//! onto `b*` and lies above `l_c`.

use super::segment_segment::closest_points_segment_segment;
use super::shapes::Rectangle;
use crate::math::{Point3, Real, Vector3};

/// The closest points between a segment `p0 -> p1` and a shape (rectangle, cuboid, bounding box).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentShape {
    /// Squared distance between the segment and the shape (0 when they touch or overlap).
    pub d2: Real,
    /// Parameter in `[0, 1]` on the segment `p0 -> p1`: `point_on_segment = p0 + xi (p1 - p0)`.
    pub xi: Real,
    /// The closest point on the segment.
    pub point_on_segment: Point3,
    /// The closest point on the shape (a common point when `d2 == 0`).
    pub point_on_shape: Point3,
}

/// A closest pair found in a shape's own frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct LocalHit {
    /// Squared distance.
    pub d2: Real,
    /// Parameter on the segment.
    pub xi: Real,
    /// The closest point on the shape, in the local frame.
    pub on_shape: Point3,
}

impl LocalHit {
    /// Keeps `other` if it is strictly closer.
    #[inline]
    pub(super) fn keep_better(&mut self, other: LocalHit) {
        if other.d2 < self.d2 {
            *self = other;
        }
    }

    /// A segment-segment result against a piece of the shape, as a local hit.
    #[inline]
    pub(super) fn from_edge(q0: &Point3, q1: &Point3, e0: &Point3, e1: &Point3) -> LocalHit {
        let ss = closest_points_segment_segment(q0, q1, e0, e1);
        LocalHit {
            d2: ss.d2,
            xi: ss.xi,
            on_shape: ss.point_b,
        }
    }
}

/// The parameter interval `[lo, hi]` of `q0 + lambda dir`, `lambda in [0, 1]`, on which the
/// coordinates `axes[m]` stay within `[-half[m], half[m]]` (slab clipping, Liang-Barsky), or
/// `None` when it is empty. An axis along which the segment does not move is an explicit branch.
#[inline]
pub(super) fn clip_to_slabs<const N: usize>(
    q0: &Point3,
    dir: &Vector3,
    axes: [usize; N],
    half: [Real; N],
) -> Option<(Real, Real)> {
    let (mut lo, mut hi): (Real, Real) = (0.0, 1.0);
    for m in 0..N {
        let (p, d, h) = (q0[axes[m]], dir[axes[m]], half[m]);
        if d == 0.0 {
            if p.abs() > h {
                return None;
            }
        } else {
            let (e0, e1) = ((-h - p) / d, (h - p) / d);
            let (enter, exit) = if d > 0.0 { (e0, e1) } else { (e1, e0) };
            lo = lo.max(enter);
            hi = hi.min(exit);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// `x` clamped to `[-h, h]`; unlike `f64::clamp` it cannot panic (on a negative or NaN `h`).
#[inline]
pub(super) fn clamp_half(x: Real, h: Real) -> Real {
    x.max(-h).min(h)
}

/// Segment `q0 -> q1` against the rectangle `|x| <= half[0]`, `|y| <= half[1]`, `z = 0`, both in
/// the rectangle's frame (the exact Algorithm 2 described in the module documentation).
pub(super) fn segment_rectangle_local(q0: &Point3, q1: &Point3, half: [Real; 2]) -> LocalHit {
    let [hu, hv] = half;
    let dir = q1 - q0;
    let on_rectangle = |q: &Point3| Point3::new(clamp_half(q.x, hu), clamp_half(q.y, hv), 0.0);

    // A valid starting candidate (p0 against its clamped projection), so that rounding in the
    // tests below can never leave the answer empty.
    let start = on_rectangle(q0);
    let mut best = LocalHit {
        d2: (q0 - start).norm_squared(),
        xi: 0.0,
        on_shape: start,
    };

    // The part of the segment above the rectangle (the paper's l_c is its projection).
    if let Some((lo, hi)) = clip_to_slabs(q0, &dir, [0, 1], [hu, hv]) {
        let (z_lo, z_hi) = (q0.z + lo * dir.z, q0.z + hi * dir.z);
        let pierces = (z_lo <= 0.0 && z_hi >= 0.0) || (z_lo >= 0.0 && z_hi <= 0.0);
        if pierces {
            // The height changes sign above the rectangle: the piercing point.
            let lambda = if z_lo == z_hi {
                lo
            } else {
                (lo + (hi - lo) * (z_lo / (z_lo - z_hi))).clamp(lo, hi)
            };
            let on_segment = q0 + dir * lambda;
            return LocalHit {
                d2: 0.0,
                xi: lambda,
                on_shape: on_rectangle(&on_segment),
            };
        }
        let lambda = if z_lo.abs() <= z_hi.abs() { lo } else { hi };
        let on_segment = q0 + dir * lambda;
        let on_shape = on_rectangle(&on_segment);
        best.keep_better(LocalHit {
            d2: (on_segment - on_shape).norm_squared(),
            xi: lambda,
            on_shape,
        });
    }

    // The edges the segment passes beyond (the paper's n = 0 candidates).
    let corner = |s: Real, t: Real| Point3::new(s * hu, t * hv, 0.0);
    let (s_max, s_min) = (q0.x.max(q1.x), q0.x.min(q1.x));
    let (t_max, t_min) = (q0.y.max(q1.y), q0.y.min(q1.y));
    let beyond_plus_s = s_max > hu;
    // With a zero half size both lines coincide: try that edge once.
    let beyond_minus_s = s_min < -hu && !(hu == 0.0 && beyond_plus_s);
    let beyond_plus_t = t_max > hv;
    let beyond_minus_t = t_min < -hv && !(hv == 0.0 && beyond_plus_t);
    if beyond_plus_s {
        best.keep_better(LocalHit::from_edge(
            q0,
            q1,
            &corner(1.0, -1.0),
            &corner(1.0, 1.0),
        ));
    }
    if beyond_minus_s {
        best.keep_better(LocalHit::from_edge(
            q0,
            q1,
            &corner(-1.0, -1.0),
            &corner(-1.0, 1.0),
        ));
    }
    if beyond_plus_t {
        best.keep_better(LocalHit::from_edge(
            q0,
            q1,
            &corner(-1.0, 1.0),
            &corner(1.0, 1.0),
        ));
    }
    if beyond_minus_t {
        best.keep_better(LocalHit::from_edge(
            q0,
            q1,
            &corner(-1.0, -1.0),
            &corner(1.0, -1.0),
        ));
    }
    best
}

/// Closest points between the segment `p0 -> p1` and a rectangle in space (paper Algorithm 2,
/// exact; see the module documentation for the cases and why the edges are needed).
///
/// Handles segments that pierce the rectangle (`d2 = 0`, the piercing point on both sides),
/// segments parallel to its plane or lying in it, segments perpendicular to it (the projection is
/// a point), zero-length segments and degenerate rectangles (zero half sizes).
///
/// # Arguments
/// * `p0`, `p1` - the segment's endpoints.
/// * `rect` - the rectangle; its axes must be orthonormal (as [`Rectangle::new`] guarantees).
///
/// # Returns
/// The squared distance, the parameter `xi` on `p0 -> p1` and the closest point on each side.
///
/// # Example
/// ```
/// use rdcbf::geometry::{closest_points_segment_rectangle, Rectangle};
/// use rdcbf::math::{Point3, Vector3};
/// let plate = Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [1.0, 1.0]).unwrap();
/// // A segment hanging above the plate, its lower end 0.5 above the plate's middle.
/// let r = closest_points_segment_rectangle(
///     &Point3::new(0.0, 0.0, 2.0),
///     &Point3::new(0.0, 0.0, 0.5),
///     &plate,
/// );
/// assert_eq!((r.d2, r.xi), (0.25, 1.0));
/// assert_eq!(r.point_on_shape, Point3::origin());
/// // The same segment pushed through the plate.
/// let r = closest_points_segment_rectangle(
///     &Point3::new(0.5, 0.0, 1.0),
///     &Point3::new(0.5, 0.0, -1.0),
///     &plate,
/// );
/// assert_eq!((r.d2, r.xi), (0.0, 0.5));
/// ```
pub fn closest_points_segment_rectangle(
    p0: &Point3,
    p1: &Point3,
    rect: &Rectangle,
) -> SegmentShape {
    let [u, v] = rect.axes;
    let n = u.cross(&v);
    let to_local = |p: &Point3| {
        let r = p - rect.center;
        Point3::new(r.dot(&u), r.dot(&v), r.dot(&n))
    };
    let hit = segment_rectangle_local(&to_local(p0), &to_local(p1), rect.half_sizes);
    SegmentShape {
        d2: hit.d2,
        xi: hit.xi,
        point_on_segment: p0 + (p1 - p0) * hit.xi,
        point_on_shape: rect.center + u * hit.on_shape.x + v * hit.on_shape.y,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> Rectangle {
        Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [1.0, 1.0]).unwrap()
    }

    #[test]
    fn paper_lc_alone_misses_the_edge_minimum() {
        // One intersection point: the segment starts above the square and leaves it across the
        // edge s = 1 while descending. The closest pair is beyond that edge, off l_c.
        let (p0, p1) = (Point3::new(0.5, 0.5, 1.0), Point3::new(3.0, 0.6, 0.0));
        let r = closest_points_segment_rectangle(&p0, &p1, &unit_square());
        // Minimise (2.5 l - 0.5)² + (1 - l)² over l: l = 9/29, D = 464/841.
        assert!((r.d2 - 464.0 / 841.0).abs() < 1e-15, "{r:?}");
        assert!((r.xi - 9.0 / 29.0).abs() < 1e-14, "{r:?}");
        // The paper's answer, Algorithm 1 between l and l_c = (I, inner projected endpoint).
        let lc = closest_points_segment_segment(
            &p0,
            &p1,
            &Point3::new(1.0, 0.52, 0.0),
            &Point3::new(0.5, 0.5, 0.0),
        );
        assert!(lc.d2 > r.d2 + 1e-4, "l_c alone: {}, exact: {}", lc.d2, r.d2);
    }

    #[test]
    fn in_plane_segment_crossing_the_rectangle() {
        let r = closest_points_segment_rectangle(
            &Point3::new(-3.0, 0.2, 0.0),
            &Point3::new(3.0, 0.2, 0.0),
            &unit_square(),
        );
        assert_eq!(r.d2, 0.0);
        assert!((r.point_on_segment - r.point_on_shape).norm() < 1e-15);
    }

    #[test]
    fn clip_handles_axis_parallel_motion() {
        let q0 = Point3::new(0.5, -2.0, 0.0);
        let clip = clip_to_slabs(&q0, &Vector3::new(0.0, 4.0, 0.0), [0, 1], [1.0, 1.0]);
        assert_eq!(clip, Some((0.25, 0.75)));
        let outside = Point3::new(1.5, -2.0, 0.0);
        assert_eq!(
            clip_to_slabs(&outside, &Vector3::new(0.0, 4.0, 0.0), [0, 1], [1.0, 1.0]),
            None
        );
    }
}
