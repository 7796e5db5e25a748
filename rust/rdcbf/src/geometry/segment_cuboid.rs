//! Exact closest points between a segment and a solid cuboid (the paper's "six rectangles"
//! option, section III-A-3, for obstacles that must be avoided accurately).
//!
//! In the box frame the segment is first clipped to the three slabs: a non-empty interval means
//! it enters the box (distance 0). Otherwise the closest pair `(a*, b*)` has `a* - b*` in the
//! normal cone of the box at `b*`, spanned by the outward normals of the faces through `b*`.
//! With one positive coefficient `a*` lies straight above a face it is beyond; with two or three,
//! `b*` is on an edge shared by two faces `a*` is beyond. So the candidates are, for every face
//! some endpoint lies strictly beyond, the part of the segment above that face (as in
//! [`closest_points_segment_rectangle`](super::closest_points_segment_rectangle)), and every edge
//! between two such faces (Algorithm 1). This is the minimum over the six faces with each shared
//! edge tried once and the faces the segment cannot be closest to left out.

use super::segment_rectangle::{clamp_half, clip_to_slabs, LocalHit, SegmentShape};
use super::shapes::Cuboid;
use crate::math::{Point3, Real, Vector3};

/// The closest point of the solid box `|x_k| <= h_k` to `q` (box frame).
#[inline]
fn clamp_to_box(q: &Point3, h: &Vector3) -> Point3 {
    Point3::new(
        clamp_half(q.x, h.x),
        clamp_half(q.y, h.y),
        clamp_half(q.z, h.z),
    )
}

/// Segment `q0 -> q1` against the solid box `|x_k| <= h_k`, all in the box frame.
pub(super) fn segment_cuboid_local(q0: &Point3, q1: &Point3, h: &Vector3) -> LocalHit {
    let dir = q1 - q0;

    // The segment enters the solid box: report its first point inside.
    if let Some((lo, _)) = clip_to_slabs(q0, &dir, [0, 1, 2], [h.x, h.y, h.z]) {
        let on_segment = q0 + dir * lo;
        return LocalHit {
            d2: 0.0,
            xi: lo,
            on_shape: clamp_to_box(&on_segment, h),
        };
    }

    // A valid starting candidate so that rounding can never leave the answer empty.
    let start = clamp_to_box(q0, h);
    let mut best = LocalHit {
        d2: (q0 - start).norm_squared(),
        xi: 0.0,
        on_shape: start,
    };

    // beyond[k][0]: some endpoint is strictly beyond face +k; beyond[k][1]: beyond face -k.
    let mut beyond = [[false; 2]; 3];
    for (k, b) in beyond.iter_mut().enumerate() {
        *b = [q0[k].max(q1[k]) > h[k], q0[k].min(q1[k]) < -h[k]];
    }
    const SIGNS: [Real; 2] = [1.0, -1.0];

    // Faces: the part of the segment above each face it is beyond.
    for k in 0..3 {
        let (i, j) = ((k + 1) % 3, (k + 2) % 3);
        for (side, sign) in SIGNS.iter().enumerate() {
            if !beyond[k][side] {
                continue;
            }
            if let Some((lo, hi)) = clip_to_slabs(q0, &dir, [i, j], [h[i], h[j]]) {
                let plane = sign * h[k];
                let (z_lo, z_hi) = (q0[k] + lo * dir[k] - plane, q0[k] + hi * dir[k] - plane);
                let lambda = if z_lo.abs() <= z_hi.abs() { lo } else { hi };
                let on_segment = q0 + dir * lambda;
                let on_shape = clamp_to_box(&on_segment, h);
                best.keep_better(LocalHit {
                    d2: (on_segment - on_shape).norm_squared(),
                    xi: lambda,
                    on_shape,
                });
            }
        }
    }

    // Edges along axis m between two faces the segment is beyond.
    for m in 0..3 {
        let (i, j) = ((m + 1) % 3, (m + 2) % 3);
        for (side_i, sign_i) in SIGNS.iter().enumerate() {
            for (side_j, sign_j) in SIGNS.iter().enumerate() {
                if !(beyond[i][side_i] && beyond[j][side_j]) {
                    continue;
                }
                let mut e0 = Point3::origin();
                e0[i] = sign_i * h[i];
                e0[j] = sign_j * h[j];
                e0[m] = -h[m];
                let mut e1 = e0;
                e1[m] = h[m];
                best.keep_better(LocalHit::from_edge(q0, q1, &e0, &e1));
            }
        }
    }
    best
}

/// Exact closest points between the segment `p0 -> p1` and a solid cuboid.
///
/// `d2 = 0` when the segment enters the box; the returned points are then a common point (the
/// first point of the segment inside the box). Otherwise it is the minimum over the six faces
/// (see the module documentation for the candidates tried). Degenerate boxes (zero half extents:
/// a plate, a segment or a point) are handled.
///
/// # Arguments
/// * `p0`, `p1` - the segment's endpoints.
/// * `cuboid` - the box (its rotation must be orthonormal, as [`Cuboid::new`] guarantees).
///
/// # Returns
/// The squared distance, the parameter `xi` on `p0 -> p1` and the closest point on each side.
///
/// # Example
/// ```
/// use rdcbf::geometry::{closest_points_segment_cuboid, Cuboid};
/// use rdcbf::math::{Matrix3, Point3, Vector3};
/// let cube = Cuboid::new(Point3::origin(), Matrix3::identity(), Vector3::repeat(1.0)).unwrap();
/// // A segment parallel to the x axis, passing one unit above the top edge along x.
/// let r = closest_points_segment_cuboid(
///     &Point3::new(-3.0, 2.0, 2.0),
///     &Point3::new(3.0, 2.0, 2.0),
///     &cube,
/// );
/// assert!((r.d2 - 2.0).abs() < 1e-15);
/// assert!((r.point_on_shape.y - 1.0).abs() < 1e-15 && (r.point_on_shape.z - 1.0).abs() < 1e-15);
/// // A segment through the box.
/// let r = closest_points_segment_cuboid(
///     &Point3::new(-3.0, 0.0, 0.0),
///     &Point3::new(3.0, 0.0, 0.0),
///     &cube,
/// );
/// assert_eq!(r.d2, 0.0);
/// assert_eq!(r.point_on_shape, Point3::new(-1.0, 0.0, 0.0));
/// ```
pub fn closest_points_segment_cuboid(p0: &Point3, p1: &Point3, cuboid: &Cuboid) -> SegmentShape {
    let q0 = Point3::from(cuboid.to_local(p0));
    let q1 = Point3::from(cuboid.to_local(p1));
    let hit = segment_cuboid_local(&q0, &q1, &cuboid.half_extents);
    SegmentShape {
        d2: hit.d2,
        xi: hit.xi,
        point_on_segment: p0 + (p1 - p0) * hit.xi,
        point_on_shape: cuboid.to_world(&hit.on_shape.coords),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::closest_points_segment_rectangle;
    use crate::math::Rotation3;

    #[test]
    fn matches_the_minimum_over_the_six_faces() {
        let rot = Rotation3::from_euler_angles(0.4, -0.2, 0.9);
        let c = Cuboid::new(
            Point3::new(0.3, -0.1, 0.2),
            *rot.matrix(),
            Vector3::new(0.7, 0.4, 0.1),
        )
        .unwrap();
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as Real / (1u64 << 53) as Real * 4.0 - 2.0
        };
        for _ in 0..2000 {
            let p0 = Point3::new(next(), next(), next());
            let p1 = Point3::new(next(), next(), next());
            let exact = closest_points_segment_cuboid(&p0, &p1, &c);
            if exact.d2 == 0.0 {
                continue;
            }
            let faces = c
                .faces()
                .iter()
                .map(|f| closest_points_segment_rectangle(&p0, &p1, f).d2)
                .fold(Real::INFINITY, Real::min);
            assert!((exact.d2 - faces).abs() < 1e-12, "{exact:?} vs {faces}");
        }
    }
}
