//! Closest point of a segment to a point: the projection onto the segment's line, clamped to
//! the segment. The building block of every other query (paper section III-A takes it as known).

use crate::math::{Point3, Real};

/// The closest point of a segment `a0 -> a1` to a point `p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointSegment {
    /// Squared distance `|p - point_on_segment|²`.
    pub d2: Real,
    /// Segment parameter in `[0, 1]`: `point_on_segment = a0 + xi (a1 - a0)`.
    pub xi: Real,
    /// The closest point on the segment.
    pub point_on_segment: Point3,
}

/// Closest point on the segment `a0 -> a1` to the point `p`.
///
/// The parameter is the orthogonal projection `xi = (p - a0)·(a1 - a0) / |a1 - a0|²` clamped to
/// `[0, 1]`. A zero-length segment (`a0 == a1`, including lengths whose square underflows) is
/// the point `a0` and reports `xi = 0`.
///
/// # Arguments
/// * `p` - the point.
/// * `a0`, `a1` - the segment's endpoints.
///
/// # Returns
/// The squared distance, the parameter `xi` in `[0, 1]` and the closest point. `d2` is computed
/// from the returned point, so `d2 == |p - point_on_segment|²`.
///
/// # Example
/// ```
/// use rdcbf::geometry::closest_points_point_segment;
/// use rdcbf::math::Point3;
/// let r = closest_points_point_segment(
///     &Point3::new(0.5, 2.0, 0.0),
///     &Point3::new(0.0, 0.0, 0.0),
///     &Point3::new(1.0, 0.0, 0.0),
/// );
/// assert_eq!(r.xi, 0.5);
/// assert_eq!(r.d2, 4.0);
/// assert_eq!(r.point_on_segment, Point3::new(0.5, 0.0, 0.0));
/// ```
#[inline]
pub fn closest_points_point_segment(p: &Point3, a0: &Point3, a1: &Point3) -> PointSegment {
    let d = a1 - a0;
    let len2 = d.norm_squared();
    let xi = if len2 > 0.0 {
        ((p - a0).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        // Zero-length segment: the point a0.
        0.0
    };
    let point_on_segment = a0 + d * xi;
    PointSegment {
        d2: (p - point_on_segment).norm_squared(),
        xi,
        point_on_segment,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamps_to_the_endpoints() {
        let (a0, a1) = (Point3::new(0.0, 0.0, 0.0), Point3::new(2.0, 0.0, 0.0));
        let before = closest_points_point_segment(&Point3::new(-1.0, 1.0, 0.0), &a0, &a1);
        assert_eq!((before.xi, before.d2), (0.0, 2.0));
        let after = closest_points_point_segment(&Point3::new(3.0, 0.0, 1.0), &a0, &a1);
        assert_eq!((after.xi, after.d2), (1.0, 2.0));
        assert_eq!(after.point_on_segment, a1);
    }

    #[test]
    fn zero_length_segment_is_its_point() {
        let a = Point3::new(1.0, 2.0, 3.0);
        let r = closest_points_point_segment(&Point3::new(1.0, 2.0, 5.0), &a, &a);
        assert_eq!((r.xi, r.d2, r.point_on_segment), (0.0, 4.0, a));
    }
}
