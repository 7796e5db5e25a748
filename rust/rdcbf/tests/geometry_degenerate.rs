//! Degenerate configurations with known answers: zero-length segments, parallel and collinear
//! segments, angles down to 1e-12 rad, scales from 1e-4 to 1e3 m, touching and piercing
//! segments, segments inside cuboids, degenerate rectangles and cuboids. Every result is also
//! checked for finite outputs, parameters in `[0, 1]` and witness consistency.

mod geometry_support;

use approx::assert_relative_eq;
use geometry_support::{point_cuboid_d2, point_rectangle_d2};
use rdcbf::geometry::*;
use rdcbf::math::{Matrix3, Point3, Real, Rotation3, Vector3};

const SCALES: [Real; 5] = [1e-4, 1e-2, 1.0, 1e2, 1e3];
const ANGLES: [Real; 7] = [1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0];

fn p(x: Real, y: Real, z: Real) -> Point3 {
    Point3::new(x, y, z)
}

/// Finite outputs, parameters in [0, 1], points on the segment, `d2 = |pa - pb|²` (relative
/// 1e-9, floor `1e-24 scale²` for contact).
fn check_witness(
    p0: &Point3,
    p1: &Point3,
    xi: Real,
    on_seg: &Point3,
    on_other: &Point3,
    d2: Real,
    scale: Real,
) {
    assert!(d2.is_finite() && d2 >= 0.0, "d2 {d2}");
    assert!((0.0..=1.0).contains(&xi), "xi {xi}");
    assert!(on_seg.iter().chain(on_other.iter()).all(|x| x.is_finite()));
    let mag = p0.coords.amax().max(p1.coords.amax()).max(scale);
    assert!((p0 + (p1 - p0) * xi - on_seg).norm() <= 1e-14 * mag);
    let pair = (on_seg - on_other).norm_squared();
    assert!(
        (pair - d2).abs() <= 1e-9 * d2 + 1e-24 * scale * scale + 1e-15 * mag * scale,
        "|pa - pb|² = {pair} vs d2 = {d2}"
    );
}

fn seg_seg(a0: Point3, a1: Point3, b0: Point3, b1: Point3, scale: Real) -> SegmentSegment {
    let r = closest_points_segment_segment(&a0, &a1, &b0, &b1);
    check_witness(&a0, &a1, r.xi, &r.point_a, &r.point_b, r.d2, scale);
    assert!((0.0..=1.0).contains(&r.tau), "tau {}", r.tau);
    assert!((b0 + (b1 - b0) * r.tau - r.point_b).norm() <= 1e-14 * scale.max(1.0));
    r
}

fn seg_rect(p0: Point3, p1: Point3, rect: &Rectangle, scale: Real) -> SegmentShape {
    let r = closest_points_segment_rectangle(&p0, &p1, rect);
    check_witness(
        &p0,
        &p1,
        r.xi,
        &r.point_on_segment,
        &r.point_on_shape,
        r.d2,
        scale,
    );
    assert!(point_rectangle_d2(&r.point_on_shape, rect) <= (1e-14 * scale).powi(2) + 1e-300);
    r
}

fn seg_box(p0: Point3, p1: Point3, c: &Cuboid, scale: Real) -> SegmentShape {
    let r = closest_points_segment_cuboid(&p0, &p1, c);
    check_witness(
        &p0,
        &p1,
        r.xi,
        &r.point_on_segment,
        &r.point_on_shape,
        r.d2,
        scale,
    );
    assert!(point_cuboid_d2(&r.point_on_shape, c) <= (1e-14 * scale).powi(2) + 1e-300);
    r
}

fn square(s: Real) -> Rectangle {
    Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [s, s]).unwrap()
}

fn cube(h: Vector3) -> Cuboid {
    Cuboid::new(Point3::origin(), Matrix3::identity(), h).unwrap()
}

// --- point-segment -----------------------------------------------------------------------------

#[test]
fn point_segment_zero_length_and_endpoints() {
    for s in SCALES {
        let a = p(s, 2.0 * s, -s);
        let r = closest_points_point_segment(&p(s, 2.0 * s, 0.0), &a, &a);
        assert_eq!(r.xi, 0.0);
        assert_relative_eq!(r.d2, s * s, max_relative = 1e-15);
        // A point on the segment's line, beyond each end.
        let (a0, a1) = (p(0.0, 0.0, 0.0), p(s, 0.0, 0.0));
        assert_eq!(
            closest_points_point_segment(&p(2.0 * s, 0.0, 0.0), &a0, &a1).xi,
            1.0
        );
        assert_eq!(
            closest_points_point_segment(&p(-s, 0.0, 0.0), &a0, &a1).xi,
            0.0
        );
        // A point on the segment.
        let on = closest_points_point_segment(&p(0.25 * s, 0.0, 0.0), &a0, &a1);
        assert_eq!(on.d2, 0.0);
    }
}

// --- segment-segment ---------------------------------------------------------------------------

#[test]
fn segment_segment_zero_length_either_or_both() {
    for s in SCALES {
        let (a0, a1) = (p(0.0, 0.0, 0.0), p(2.0 * s, 0.0, 0.0));
        let b = p(s, s, 0.0);
        let one = seg_seg(a0, a1, b, b, s);
        assert_relative_eq!(one.d2, s * s, max_relative = 1e-15);
        assert_eq!((one.xi, one.tau), (0.5, 0.0));
        let other = seg_seg(b, b, a0, a1, s);
        assert_relative_eq!(other.d2, s * s, max_relative = 1e-15);
        assert_eq!((other.xi, other.tau), (0.0, 0.5));
        let both = seg_seg(a0, a0, b, b, s);
        assert_relative_eq!(both.d2, 2.0 * s * s, max_relative = 1e-15);
        let same = seg_seg(b, b, b, b, s);
        assert_eq!(same.d2, 0.0);
    }
}

#[test]
fn segment_segment_parallel_overlapping_disjoint_collinear() {
    for s in SCALES {
        let (a0, a1) = (p(0.0, 0.0, 0.0), p(4.0 * s, 0.0, 0.0));
        // Parallel, B beside the middle of A (overlapping projections).
        let r = seg_seg(a0, a1, p(s, s, 0.0), p(2.0 * s, s, 0.0), s);
        assert_relative_eq!(r.d2, s * s, max_relative = 1e-14);
        // Antiparallel, same configuration.
        let r = seg_seg(a0, a1, p(2.0 * s, s, 0.0), p(s, s, 0.0), s);
        assert_relative_eq!(r.d2, s * s, max_relative = 1e-14);
        // Parallel, disjoint along the line: gap 2s along x, offset s: d2 = 5 s².
        let r = seg_seg(a0, a1, p(6.0 * s, s, 0.0), p(8.0 * s, s, 0.0), s);
        assert_relative_eq!(r.d2, 5.0 * s * s, max_relative = 1e-14);
        assert_eq!((r.xi, r.tau), (1.0, 0.0));
        // Collinear and overlapping: distance 0.
        let r = seg_seg(a0, a1, p(3.0 * s, 0.0, 0.0), p(6.0 * s, 0.0, 0.0), s);
        assert_eq!(r.d2, 0.0);
        // Collinear and disjoint: the gap.
        let r = seg_seg(a0, a1, p(7.0 * s, 0.0, 0.0), p(5.0 * s, 0.0, 0.0), s);
        assert_relative_eq!(r.d2, s * s, max_relative = 1e-14);
        assert_eq!((r.xi, r.tau), (1.0, 1.0));
        // Identical segments.
        assert_eq!(seg_seg(a0, a1, a0, a1, s).d2, 0.0);
        assert_eq!(seg_seg(a0, a1, a1, a0, s).d2, 0.0);
    }
}

#[test]
fn segment_segment_small_angles() {
    // A along x in [-1, 1]; B through (0, 0, h) at angle `angle`, also of half length 1:
    // the closest pair is at the middles, d2 = h² for every angle. Below the parallel threshold
    // the endpoint answer may exceed it by PARALLEL_TOLERANCE (2s)² / 4.
    for s in SCALES {
        for angle in ANGLES {
            let tolerance = (PARALLEL_TOLERANCE + 1e-15) * s * s;
            let h = 0.3 * s;
            let d = Vector3::new(angle.cos(), angle.sin(), 0.0) * s;
            let c = p(0.0, 0.0, h);
            let r = seg_seg(p(-s, 0.0, 0.0), p(s, 0.0, 0.0), c - d, c + d, s);
            assert!(
                (r.d2 - h * h).abs() <= tolerance,
                "scale {s} angle {angle}: {} vs {}",
                r.d2,
                h * h
            );
        }
    }
}

#[test]
fn segment_segment_small_angles_beyond_the_end() {
    // B starts beyond A1 and leaves at a small angle: the answer is A1 against B0.
    for s in SCALES {
        for angle in ANGLES {
            let d = Vector3::new(angle.cos(), angle.sin(), 0.0) * s;
            let b0 = p(2.0 * s, 0.0, 0.5 * s);
            let r = seg_seg(p(0.0, 0.0, 0.0), p(s, 0.0, 0.0), b0, b0 + d, s);
            assert_relative_eq!(r.d2, 1.25 * s * s, max_relative = 1e-12);
            assert_eq!((r.xi, r.tau), (1.0, 0.0));
        }
    }
}

#[test]
fn segment_segment_touching_and_crossing() {
    for s in SCALES {
        // Shared endpoint.
        let r = seg_seg(
            p(0.0, 0.0, 0.0),
            p(s, 0.0, 0.0),
            p(s, 0.0, 0.0),
            p(s, s, s),
            s,
        );
        assert_eq!(r.d2, 0.0);
        assert_eq!((r.xi, r.tau), (1.0, 0.0));
        // T junction: B's end touches the middle of A.
        let r = seg_seg(
            p(-s, 0.0, 0.0),
            p(s, 0.0, 0.0),
            p(0.0, s, 0.0),
            p(0.0, 0.0, 0.0),
            s,
        );
        assert!(r.d2 <= 1e-30 * s * s);
        assert_relative_eq!(r.xi, 0.5, max_relative = 1e-15);
        // Crossing in their interiors.
        let r = seg_seg(
            p(-s, 0.0, 0.0),
            p(s, 0.0, 0.0),
            p(0.0, -s, 0.0),
            p(0.0, s, 0.0),
            s,
        );
        assert_eq!(r.d2, 0.0);
        assert_eq!((r.xi, r.tau), (0.5, 0.5));
    }
}

#[test]
fn segment_segment_tiny_segments_far_from_the_origin() {
    // 1e-4 m segments 1e3 m from the origin: relative precision of the coordinates is the limit.
    let o = Vector3::new(1e3, -1e3, 1e3);
    let s = 1e-4;
    let r = seg_seg(
        p(-s, 0.0, 0.0) + o,
        p(s, 0.0, 0.0) + o,
        p(0.0, -s, s) + o,
        p(0.0, s, s) + o,
        s,
    );
    assert!((r.d2 - s * s).abs() <= 1e-9 * s * s, "{}", r.d2);
}

// --- segment-rectangle -------------------------------------------------------------------------

#[test]
fn segment_rectangle_piercing_at_centre_edge_and_corner() {
    for s in SCALES {
        let rect = square(s);
        for (x, y) in [(0.0, 0.0), (s, 0.3 * s), (s, s), (-s, -s), (0.2 * s, -s)] {
            let r = seg_rect(p(x, y, s), p(x, y, -3.0 * s), &rect, s);
            assert_eq!(r.d2, 0.0, "pierce at ({x}, {y})");
            assert_relative_eq!(r.xi, 0.25, max_relative = 1e-15);
            assert!((r.point_on_shape - p(x, y, 0.0)).norm() <= 1e-15 * s);
            // Oblique piercing.
            // (At a corner its projection only grazes the rectangle: rounding may leave 1e-32.)
            let r = seg_rect(
                p(x - 0.5 * s, y + 0.1 * s, s),
                p(x + 0.5 * s, y - 0.1 * s, -s),
                &rect,
                s,
            );
            assert!(r.d2 <= 1e-30 * s * s, "{}", r.d2);
            assert!((r.point_on_segment - r.point_on_shape).norm() <= 1e-14 * s);
        }
    }
}

#[test]
fn segment_rectangle_touching_parallel_perpendicular_in_plane() {
    for s in SCALES {
        let rect = square(s);
        // An endpoint resting on the rectangle.
        let r = seg_rect(p(0.5 * s, 0.5 * s, 0.0), p(0.5 * s, 0.5 * s, s), &rect, s);
        assert_eq!((r.d2, r.xi), (0.0, 0.0));
        // Parallel to the plane above it: d2 = z².
        let r = seg_rect(
            p(-3.0 * s, 0.2 * s, 0.5 * s),
            p(3.0 * s, 0.4 * s, 0.5 * s),
            &rect,
            s,
        );
        assert_relative_eq!(r.d2, 0.25 * s * s, max_relative = 1e-14);
        // Parallel to the plane, beside an edge: (x gap, z) = (s, s).
        let r = seg_rect(p(2.0 * s, -3.0 * s, s), p(2.0 * s, 3.0 * s, s), &rect, s);
        assert_relative_eq!(r.d2, 2.0 * s * s, max_relative = 1e-14);
        // Perpendicular, above the inside and beside a corner.
        let r = seg_rect(
            p(0.1 * s, 0.2 * s, 2.0 * s),
            p(0.1 * s, 0.2 * s, 5.0 * s),
            &rect,
            s,
        );
        assert_relative_eq!(r.d2, 4.0 * s * s, max_relative = 1e-14);
        assert_eq!(r.xi, 0.0);
        let r = seg_rect(p(2.0 * s, 3.0 * s, -s), p(2.0 * s, 3.0 * s, s), &rect, s);
        assert_relative_eq!(r.d2, 5.0 * s * s, max_relative = 1e-14);
        // In the plane: crossing (0) and beside (gap²).
        let r = seg_rect(p(-3.0 * s, 0.0, 0.0), p(3.0 * s, 0.5 * s, 0.0), &rect, s);
        assert_eq!(r.d2, 0.0);
        let r = seg_rect(p(3.0 * s, -s, 0.0), p(3.0 * s, s, 0.0), &rect, s);
        assert_relative_eq!(r.d2, 4.0 * s * s, max_relative = 1e-14);
        // Zero-length: above the inside, beside.
        let q = p(0.3 * s, -0.3 * s, 0.7 * s);
        assert_relative_eq!(
            seg_rect(q, q, &rect, s).d2,
            0.49 * s * s,
            max_relative = 1e-14
        );
        let q = p(2.0 * s, 0.0, s);
        assert_relative_eq!(
            seg_rect(q, q, &rect, s).d2,
            2.0 * s * s,
            max_relative = 1e-14
        );
    }
}

#[test]
fn segment_rectangle_nearly_parallel_to_the_plane() {
    // Descending by `angle` over the rectangle, from height h: the lower end wins.
    for s in SCALES {
        for angle in ANGLES {
            let h = 0.5 * s;
            let (p0, p1) = (p(-0.5 * s, 0.0, h + s * angle.sin()), p(0.5 * s, 0.0, h));
            let r = seg_rect(p0, p1, &square(s), s);
            assert!((r.d2 - h * h).abs() <= 1e-14 * s * s, "{angle}: {}", r.d2);
        }
    }
}

#[test]
fn segment_rectangle_degenerate_rectangles() {
    for s in SCALES {
        // Zero width: the rectangle is the segment x in [-s, s].
        let line =
            Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [s, 0.0]).unwrap();
        let (p0, p1) = (p(0.5 * s, -s, s), p(0.5 * s, s, 2.0 * s));
        let r = seg_rect(p0, p1, &line, s);
        let expected = closest_points_segment_segment(&p0, &p1, &p(-s, 0.0, 0.0), &p(s, 0.0, 0.0));
        assert_relative_eq!(r.d2, expected.d2, max_relative = 1e-13);
        // A point.
        let dot =
            Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [0.0, 0.0]).unwrap();
        let r = seg_rect(p0, p1, &dot, s);
        let expected = closest_points_point_segment(&Point3::origin(), &p0, &p1);
        assert_relative_eq!(r.d2, expected.d2, max_relative = 1e-13);
        // A segment through the point pierces it.
        let r = seg_rect(p(0.0, 0.0, s), p(0.0, 0.0, -s), &dot, s);
        assert_eq!(r.d2, 0.0);
    }
}

// --- segment-cuboid ----------------------------------------------------------------------------

#[test]
fn segment_cuboid_inside_through_touching() {
    for s in SCALES {
        let c = cube(Vector3::new(s, 0.5 * s, 0.25 * s));
        // Wholly inside: d2 = 0 at p0.
        let r = seg_box(
            p(-0.5 * s, 0.1 * s, 0.1 * s),
            p(0.5 * s, -0.1 * s, 0.0),
            &c,
            s,
        );
        assert_eq!((r.d2, r.xi), (0.0, 0.0));
        // Zero-length inside.
        let q = p(0.2 * s, 0.2 * s, -0.2 * s);
        assert_eq!(seg_box(q, q, &c, s).d2, 0.0);
        // Through the box: the entry point.
        let r = seg_box(p(-3.0 * s, 0.0, 0.0), p(3.0 * s, 0.0, 0.0), &c, s);
        assert_eq!(r.d2, 0.0);
        assert_relative_eq!(r.xi, 1.0 / 3.0, max_relative = 1e-15);
        // Touching a face, an edge and a vertex from outside.
        let r = seg_box(p(0.0, 0.0, 0.25 * s), p(0.0, 0.0, s), &c, s);
        assert_eq!(r.d2, 0.0);
        let r = seg_box(p(s, 0.5 * s, 0.0), p(2.0 * s, s, 0.0), &c, s);
        assert_eq!(r.d2, 0.0);
        let r = seg_box(p(s, 0.5 * s, 0.25 * s), p(2.0 * s, s, s), &c, s);
        assert_eq!(r.d2, 0.0);
    }
}

#[test]
fn segment_cuboid_outside_face_edge_vertex() {
    for s in SCALES {
        let c = cube(Vector3::new(s, 0.5 * s, 0.25 * s));
        // Above the top face, parallel to it.
        let r = seg_box(p(-0.5 * s, 0.0, s), p(0.5 * s, 0.1 * s, s), &c, s);
        assert_relative_eq!(r.d2, 0.5625 * s * s, max_relative = 1e-14);
        // Parallel to the edge x = s, y = 0.5 s, offset (s, s) from it.
        let r = seg_box(p(2.0 * s, 1.5 * s, -s), p(2.0 * s, 1.5 * s, s), &c, s);
        assert_relative_eq!(r.d2, 2.0 * s * s, max_relative = 1e-14);
        // Zero-length beyond a vertex by (s, s, s).
        let q = p(2.0 * s, 1.5 * s, 1.25 * s);
        assert_relative_eq!(seg_box(q, q, &c, s).d2, 3.0 * s * s, max_relative = 1e-14);
        // A skew segment passing a vertex edge-on: check against the six faces.
        let (p0, p1) = (p(2.0 * s, -s, 2.0 * s), p(0.0, 2.0 * s, 0.5 * s));
        let faces = c
            .faces()
            .iter()
            .map(|f| closest_points_segment_rectangle(&p0, &p1, f).d2)
            .fold(Real::INFINITY, Real::min);
        assert_relative_eq!(seg_box(p0, p1, &c, s).d2, faces, max_relative = 1e-13);
    }
}

#[test]
fn segment_cuboid_degenerate_boxes() {
    let rot = Rotation3::from_euler_angles(0.3, -0.5, 1.2);
    for s in SCALES {
        let (p0, p1) = (p(0.3 * s, -1.1 * s, 0.8 * s), p(-0.4 * s, 1.3 * s, 0.2 * s));
        // A plate (zero height) equals its rectangle.
        let plate = Cuboid::new(
            Point3::origin(),
            *rot.matrix(),
            Vector3::new(s, 0.5 * s, 0.0),
        )
        .unwrap();
        let rect = plate.faces()[4];
        assert_relative_eq!(
            seg_box(p0, p1, &plate, s).d2,
            closest_points_segment_rectangle(&p0, &p1, &rect).d2,
            max_relative = 1e-12
        );
        // A rod equals its segment.
        let rod = Cuboid::new(Point3::origin(), *rot.matrix(), Vector3::new(s, 0.0, 0.0)).unwrap();
        let axis = rod.axis(0) * s;
        assert_relative_eq!(
            seg_box(p0, p1, &rod, s).d2,
            closest_points_segment_segment(
                &p0,
                &p1,
                &(Point3::origin() - axis),
                &(Point3::origin() + axis)
            )
            .d2,
            max_relative = 1e-12
        );
        // A point equals the point-segment distance.
        let dot = Cuboid::new(Point3::origin(), *rot.matrix(), Vector3::zeros()).unwrap();
        assert_relative_eq!(
            seg_box(p0, p1, &dot, s).d2,
            closest_points_point_segment(&Point3::origin(), &p0, &p1).d2,
            max_relative = 1e-12
        );
        // A segment through the plate and through the point.
        assert_eq!(
            seg_box(
                p(0.1 * s, 0.1 * s, s),
                p(0.1 * s, 0.1 * s, -s),
                &cube(Vector3::new(s, s, 0.0)),
                s
            )
            .d2,
            0.0
        );
        assert_eq!(
            seg_box(p(-s, 0.0, 0.0), p(s, 0.0, 0.0), &cube(Vector3::zeros()), s).d2,
            0.0
        );
    }
}

// --- bounding shape ----------------------------------------------------------------------------

#[test]
fn bounding_degenerate_boxes_and_inside() {
    for s in SCALES {
        // Flat box: r_e = 0, the bounding distance equals the exact one.
        let plate = cube(Vector3::new(s, 0.5 * s, 0.0));
        let bb = cuboid_bounding_box(&plate.half_extents);
        assert_eq!(bb.r_e, 0.0);
        let (p0, p1) = (p(0.3 * s, -1.1 * s, 0.8 * s), p(-0.4 * s, 1.3 * s, 0.2 * s));
        let bounding = closest_points_segment_cuboid_bounding(&p0, &p1, &plate, &bb);
        assert_relative_eq!(
            bounding.d2,
            seg_box(p0, p1, &plate, s).d2,
            max_relative = 1e-12
        );
        // Zero box: a point.
        let dot = cube(Vector3::zeros());
        let bb = cuboid_bounding_box(&dot.half_extents);
        let bounding = closest_points_segment_cuboid_bounding(&p0, &p1, &dot, &bb);
        assert_relative_eq!(
            bounding.d2,
            closest_points_point_segment(&Point3::origin(), &p0, &p1).d2,
            max_relative = 1e-12
        );
        // Inside a solid box: 0, the common point on both sides.
        let c = cube(Vector3::new(s, 0.7 * s, 0.4 * s));
        let bb = cuboid_bounding_box(&c.half_extents);
        let q = p(0.9 * s, 0.6 * s, 0.3 * s);
        let r = closest_points_segment_cuboid_bounding(&q, &q, &c, &bb);
        assert_eq!(r.d2, 0.0);
        assert_eq!(r.point_on_segment, r.point_on_shape);
        assert!(r.xi == 0.0 && r.point_on_shape.iter().all(|x| x.is_finite()));
    }
}
