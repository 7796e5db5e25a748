//! The paper's bounding shape of a cuboid (section III-A-3): a rectangle `R2` in the cuboid's
//! mid-plane, swept by a sphere of radius `r_e`, so that one segment-rectangle query replaces six.
//!
//! In half extents `a >= b >= h` (the paper's `a_r = 2a`, `b_r = 2b`, `h_r = 2h`), `R2` has half
//! sizes `a - d_re` and `b - d_re` along the longest and middle axes, and
//! `r_e = sqrt(2 d_re² + h²)` is the distance from each of its corners to the nearest cuboid
//! vertex. Every vertex is at exactly that distance from `R2`, and the distance to a convex set is
//! convex, so the whole cuboid lies in the swept shape. Its volume (paper eq. BoundingV) is
//!
//! ```text
//! V_b(d) = 2 x y r + pi r² (x + y) + 4/3 pi r³,   x = 2 (a - d), y = 2 (b - d), r = r_e(d),
//! ```
//!
//! and `d_re` minimises it over `[0, b]`.

use super::segment_rectangle::{segment_rectangle_local, SegmentShape};
use super::shapes::{Cuboid, Rectangle};
use crate::math::{Point3, Real, Vector3};
use std::f64::consts::PI;

/// Grid intervals over `[0, b]` on which `dV_b/dd` is sampled to bracket its roots. Over a wide
/// sweep of aspect ratios `V_b` has a single minimum; the grid only has to bracket it, and
/// several brackets would all be refined.
const ROOT_SCAN_INTERVALS: usize = 64;

/// Bisection steps on a bracket; 200 halvings exhaust any f64 interval (the loop stops as soon
/// as the midpoint equals an end).
const ROOT_BISECTION_STEPS: usize = 200;

/// The paper's bounding shape of a cuboid: `R2` swept by a sphere of radius `r_e`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CuboidBoundingBox {
    /// The optimal inset `d_re` in `[0, b]` of `R2` from the cuboid's outline.
    pub d_re: Real,
    /// The sweep radius `r_e = sqrt(2 d_re² + h²)`.
    pub r_e: Real,
    /// The volume `V_b(d_re)` of the swept shape.
    pub volume: Real,
    /// half sizes of the rectangle R2 along the cuboid's longest and middle axes: [a - d_re, b - d_re]
    pub rect_half_sizes: [Real; 2],
    /// indices (into the cuboid's local axes) of the longest, middle and shortest half extent
    pub axes_order: [usize; 3],
}

/// `V_b(d)` for half extents `a >= b >= h`.
#[inline]
fn volume(a: Real, b: Real, h: Real, d: Real) -> Real {
    let (x, y) = (2.0 * (a - d), 2.0 * (b - d));
    let r = (2.0 * d * d + h * h).sqrt();
    2.0 * x * y * r + PI * r * r * (x + y) + 4.0 / 3.0 * PI * r * r * r
}

/// `dV_b/dd` for half extents `a >= b >= h` (with `dx/dd = dy/dd = -2`, `dr/dd = 2d / r`).
#[inline]
fn volume_slope(a: Real, b: Real, h: Real, d: Real) -> Real {
    let (x, y) = (2.0 * (a - d), 2.0 * (b - d));
    let r = (2.0 * d * d + h * h).sqrt();
    // r = 0 only at d = 0 with h = 0 (or when 2d² + h² underflows); dr/dd then takes its limit
    // from the right, sqrt(2).
    let dr = if r > 0.0 { 2.0 * d / r } else { 2.0_f64.sqrt() };
    2.0 * (-2.0 * (x + y) * r + x * y * dr)
        + PI * (2.0 * r * dr * (x + y) - 4.0 * r * r)
        + 4.0 * PI * r * r * dr
}

/// The indices of `e` from the largest value to the smallest (ties keep index order).
fn descending_order(e: &Vector3) -> [usize; 3] {
    let mut order = [0, 1, 2];
    for i in 1..3 {
        let mut j = i;
        while j > 0 && e[order[j]] > e[order[j - 1]] {
            order.swap(j, j - 1);
            j -= 1;
        }
    }
    order
}

/// The root of `dV_b/dd` in the bracket `[lo, hi]` (slope `< 0` at `lo`, `>= 0` at `hi`), by
/// bisection to the last bit.
fn bisect_slope(a: Real, b: Real, h: Real, mut lo: Real, mut hi: Real) -> Real {
    for _ in 0..ROOT_BISECTION_STEPS {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if volume_slope(a, b, h, mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    // Of the two final ends, the one with the smaller volume.
    if volume(a, b, h, lo) < volume(a, b, h, hi) {
        lo
    } else {
        hi
    }
}

/// The paper's optimal bounding shape for a cuboid with the given half extents.
///
/// The half extents may come in any order: they are sorted into `a >= b >= h` (the order is
/// reported in `axes_order`). `d_re` minimises `V_b` over `[0, b]` (endpoints included): the
/// slope `dV_b/dd` is sampled on a grid, every bracket where it turns from negative to
/// non-negative is bisected to the last bit, and the candidate (roots and both ends) with the
/// smallest volume wins. A flat cuboid (`h = 0`) gets `d_re = 0`, `r_e = 0`: `R2` is the cuboid.
/// Half extents must be finite and non-negative ([`Cuboid::new`] checks this).
///
/// # Arguments
/// * `half_extents` - the cuboid's half extents along its local axes.
///
/// # Returns
/// `d_re`, `r_e`, the volume, the half sizes of `R2` and the axis order.
///
/// # Example
/// ```
/// use rdcbf::geometry::cuboid_bounding_box;
/// use rdcbf::math::Vector3;
/// let bb = cuboid_bounding_box(&Vector3::new(0.1, 1.0, 0.5));
/// assert_eq!(bb.axes_order, [1, 2, 0]);
/// assert!(bb.d_re >= 0.0 && bb.d_re <= 0.5);
/// assert!((bb.r_e - (2.0 * bb.d_re * bb.d_re + 0.01_f64).sqrt()).abs() < 1e-15);
/// assert_eq!(bb.rect_half_sizes, [1.0 - bb.d_re, 0.5 - bb.d_re]);
/// // The swept shape holds the box (volume 8 a b h = 0.4) and is no bigger than with d_re = 0.
/// let pi = std::f64::consts::PI;
/// assert!(bb.volume > 0.4 && bb.volume <= 0.4 + 0.03 * pi + 0.004 / 3.0 * pi);
/// ```
pub fn cuboid_bounding_box(half_extents: &Vector3) -> CuboidBoundingBox {
    let axes_order = descending_order(half_extents);
    let [a, b, h] = axes_order.map(|k| half_extents[k]);

    // Candidates: d = 0, d = b and every interior root of the slope; keep the smallest volume.
    let mut d_re = 0.0;
    let mut best = volume(a, b, h, 0.0);
    if h > 0.0 && b > 0.0 {
        let mut candidates = [b; ROOT_SCAN_INTERVALS + 1];
        let at = |i: usize| b * i as Real / ROOT_SCAN_INTERVALS as Real;
        let mut slope_lo = volume_slope(a, b, h, 0.0);
        for i in 0..ROOT_SCAN_INTERVALS {
            let (lo, hi) = (at(i), at(i + 1));
            let slope_hi = volume_slope(a, b, h, hi);
            if slope_lo < 0.0 && slope_hi >= 0.0 {
                candidates[i + 1] = bisect_slope(a, b, h, lo, hi);
            }
            slope_lo = slope_hi;
        }
        for d in candidates {
            let v = volume(a, b, h, d);
            if v < best {
                (best, d_re) = (v, d);
            }
        }
    }
    // else: h = 0 gives V_b(0) = 0, the global minimum; b = 0 leaves only d = 0.

    CuboidBoundingBox {
        d_re,
        r_e: (2.0 * d_re * d_re + h * h).sqrt(),
        volume: volume(a, b, h, d_re),
        rect_half_sizes: [a - d_re, b - d_re],
        axes_order,
    }
}

impl CuboidBoundingBox {
    /// The rectangle `R2` in world coordinates: centred on the cuboid, spanned by its longest and
    /// middle axes.
    ///
    /// # Arguments
    /// * `cuboid` - the cuboid this bounding box was computed for.
    ///
    /// # Returns
    /// `R2` as a [`Rectangle`] (axes: the cuboid's longest then middle axis).
    ///
    /// # Example
    /// ```
    /// use rdcbf::geometry::{cuboid_bounding_box, Cuboid};
    /// use rdcbf::math::{Matrix3, Point3, Vector3};
    /// let c = Cuboid::new(Point3::new(1.0, 0.0, 0.0), Matrix3::identity(), Vector3::new(0.2, 1.0, 0.5)).unwrap();
    /// let r2 = cuboid_bounding_box(&c.half_extents).rectangle(&c);
    /// assert_eq!(r2.center, c.center);
    /// assert_eq!(r2.axes, [Vector3::y(), Vector3::z()]);
    /// ```
    pub fn rectangle(&self, cuboid: &Cuboid) -> Rectangle {
        Rectangle {
            center: cuboid.center,
            axes: [
                cuboid.axis(self.axes_order[0]),
                cuboid.axis(self.axes_order[1]),
            ],
            half_sizes: self.rect_half_sizes,
        }
    }
}

/// Closest points between the segment `p0 -> p1` and the paper's bounding shape of a cuboid
/// (`R2` swept by `r_e`).
///
/// `d2 = max(0, |segment - R2| - r_e)²`. The swept shape contains the cuboid, so this never
/// exceeds [`closest_points_segment_cuboid`](super::closest_points_segment_cuboid)'s `d2`. When
/// the segment reaches into the swept shape, `d2 = 0` and `point_on_shape` is the segment's point
/// closest to `R2` (a common point); otherwise `point_on_shape` lies on the swept surface, so
/// `|point_on_segment - point_on_shape|² = d2` and the envelope gradient of
/// [`distance_gradient`](super::distance_gradient) applies unchanged.
///
/// # Arguments
/// * `p0`, `p1` - the segment's endpoints.
/// * `cuboid` - the cuboid.
/// * `bbox` - its bounding shape, from [`cuboid_bounding_box`] of `cuboid.half_extents`
///   (computed once per obstacle, as the half extents do not change).
///
/// # Returns
/// The squared distance to the swept shape, the parameter `xi` and the closest points.
///
/// # Example
/// ```
/// use rdcbf::geometry::{closest_points_segment_cuboid, closest_points_segment_cuboid_bounding, cuboid_bounding_box, Cuboid};
/// use rdcbf::math::{Matrix3, Point3, Vector3};
/// let c = Cuboid::new(Point3::origin(), Matrix3::identity(), Vector3::new(1.0, 0.5, 0.1)).unwrap();
/// let bb = cuboid_bounding_box(&c.half_extents);
/// let (p0, p1) = (Point3::new(-2.0, 0.0, 1.0), Point3::new(2.0, 0.0, 1.0));
/// let bounding = closest_points_segment_cuboid_bounding(&p0, &p1, &c, &bb);
/// let exact = closest_points_segment_cuboid(&p0, &p1, &c);
/// assert!((bounding.d2 - (1.0 - bb.r_e).powi(2)).abs() < 1e-14);
/// assert!(bounding.d2 <= exact.d2);
/// ```
pub fn closest_points_segment_cuboid_bounding(
    p0: &Point3,
    p1: &Point3,
    cuboid: &Cuboid,
    bbox: &CuboidBoundingBox,
) -> SegmentShape {
    let [i, j, k] = bbox.axes_order;
    let permuted = |l: Vector3| Point3::new(l[i], l[j], l[k]);
    let q0 = permuted(cuboid.to_local(p0));
    let q1 = permuted(cuboid.to_local(p1));
    let hit = segment_rectangle_local(&q0, &q1, bbox.rect_half_sizes);
    let point_on_segment = p0 + (p1 - p0) * hit.xi;
    let mut local = Vector3::zeros();
    local[i] = hit.on_shape.x;
    local[j] = hit.on_shape.y;
    let on_r2 = cuboid.to_world(&local);

    let dist = hit.d2.sqrt();
    if dist <= bbox.r_e {
        return SegmentShape {
            d2: 0.0,
            xi: hit.xi,
            point_on_segment,
            point_on_shape: point_on_segment,
        };
    }
    // Out along the closest pair's direction by r_e: the closest point of the swept surface.
    let gap = dist - bbox.r_e;
    SegmentShape {
        d2: gap * gap,
        xi: hit.xi,
        point_on_segment,
        point_on_shape: on_r2 + (point_on_segment - on_r2) * (bbox.r_e / dist),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_matches_central_differences_of_the_volume() {
        let (a, b, h) = (1.3, 0.7, 0.25);
        // Interior points only, so that every difference is central.
        for i in 1..20 {
            let d = b * i as Real / 20.0;
            let step = 1e-6;
            let fd = (volume(a, b, h, d + step) - volume(a, b, h, d - step)) / (2.0 * step);
            let an = volume_slope(a, b, h, d);
            assert!(
                (fd - an).abs() < 1e-6 * (1.0 + an.abs()),
                "d {d}: {fd} vs {an}"
            );
        }
    }

    #[test]
    fn order_is_descending_and_stable_on_ties() {
        assert_eq!(descending_order(&Vector3::new(1.0, 3.0, 2.0)), [1, 2, 0]);
        assert_eq!(descending_order(&Vector3::new(1.0, 1.0, 1.0)), [0, 1, 2]);
        assert_eq!(descending_order(&Vector3::new(0.0, 2.0, 2.0)), [1, 2, 0]);
    }

    #[test]
    fn flat_and_degenerate_cuboids() {
        let plate = cuboid_bounding_box(&Vector3::new(0.0, 1.0, 0.5));
        assert_eq!((plate.d_re, plate.r_e, plate.volume), (0.0, 0.0, 0.0));
        assert_eq!(plate.rect_half_sizes, [1.0, 0.5]);
        let point = cuboid_bounding_box(&Vector3::zeros());
        assert_eq!((point.d_re, point.r_e, point.volume), (0.0, 0.0, 0.0));
        let rod = cuboid_bounding_box(&Vector3::new(0.0, 2.0, 0.0));
        assert_eq!(rod.rect_half_sizes, [2.0, 0.0]);
    }
}
