//! Shared by the geometry integration tests: the proptest configuration, input generators that
//! mix generic and degenerate configurations, and brute-force references that do not share code
//! (or method) with the closed forms under test.
#![allow(dead_code)]

use proptest::prelude::*;
use proptest::test_runner::Config;
use rdcbf::geometry::{Cuboid, Rectangle};
use rdcbf::math::{Point3, Real, Rotation3, Vector3};

/// Cases per property: `RDCBF_PROPTEST_CASES`, default 2000.
pub fn cases() -> u32 {
    std::env::var("RDCBF_PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000)
}

/// A proptest configuration with [`cases`] cases and no regression files (found bugs become
/// named regression tests instead).
pub fn config() -> Config {
    Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    }
}

// ---------------------------------------------------------------------------------------------
// References.
// ---------------------------------------------------------------------------------------------

/// Minimum of a function that is unimodal on `[0, 1]` (here always convex or a monotone
/// transform of a convex function): 64 samples, then golden-section search between the best
/// sample's neighbours. Returns `(argmin, min)`.
pub fn golden_min(f: impl Fn(Real) -> Real) -> (Real, Real) {
    const SAMPLES: usize = 64;
    let at = |i: usize| i as Real / SAMPLES as Real;
    let (mut best_x, mut best_f) = (0.0, f(0.0));
    let mut best_i = 0;
    for i in 1..=SAMPLES {
        let v = f(at(i));
        if v < best_f {
            (best_x, best_f, best_i) = (at(i), v, i);
        }
    }
    let (mut lo, mut hi) = (at(best_i.saturating_sub(1)), at((best_i + 1).min(SAMPLES)));
    let g = (5.0_f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..100 {
        if f1 < f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        }
        if hi - lo <= 1e-17 {
            break;
        }
    }
    for (x, v) in [(x1, f1), (x2, f2)] {
        if v < best_f {
            (best_x, best_f) = (x, v);
        }
    }
    (best_x, best_f)
}

/// `a + t (b - a)`.
pub fn lerp(a: &Point3, b: &Point3, t: Real) -> Point3 {
    a + (b - a) * t
}

/// Reference point-segment distance²: golden-section search on the parameter.
pub fn ref_point_segment(p: &Point3, a0: &Point3, a1: &Point3) -> Real {
    golden_min(|t| (p - lerp(a0, a1, t)).norm_squared()).1
}

/// Reference segment-segment distance², nested golden-section search (the inner minimum over
/// `tau` is a convex function of `xi`).
pub fn ref_segment_segment_golden(a0: &Point3, a1: &Point3, b0: &Point3, b1: &Point3) -> Real {
    golden_min(|xi| ref_point_segment(&lerp(a0, a1, xi), b0, b1)).1
}

/// Reference segment-segment distance² by enumerating the active sets of the box-constrained
/// QP in `(xi, tau)`: the interior stationary point (2x2 solve), then each side with the other
/// parameter minimised and clamped (corners included). Exact up to rounding.
pub fn ref_segment_segment_active_set(a0: &Point3, a1: &Point3, b0: &Point3, b1: &Point3) -> Real {
    let (da, db, w) = (a1 - a0, b1 - b0, a0 - b0);
    let (z1, z2, z3, z4, z5) = (
        da.dot(&da),
        da.dot(&db),
        db.dot(&db),
        da.dot(&w),
        db.dot(&w),
    );
    let d = |xi: Real, tau: Real| (lerp(a0, a1, xi) - lerp(b0, b1, tau)).norm_squared();
    let mut best = Real::INFINITY;
    let h = nalgebra::Matrix2::new(z1, -z2, -z2, z3);
    if let Some(x) = h.lu().solve(&nalgebra::Vector2::new(-z4, z5)) {
        if x.iter().all(|v| (0.0..=1.0).contains(v)) {
            best = best.min(d(x[0], x[1]));
        }
    }
    for fixed in [0.0, 1.0] {
        let tau = if z3 > 0.0 {
            ((z2 * fixed + z5) / z3).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min(d(fixed, tau));
        let xi = if z1 > 0.0 {
            ((z2 * fixed - z4) / z1).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min(d(xi, fixed));
    }
    best
}

/// Squared distance from a point to a rectangle, by clamping its in-plane coordinates.
pub fn point_rectangle_d2(p: &Point3, r: &Rectangle) -> Real {
    let rel = p - r.center;
    let s = rel.dot(&r.axes[0]).clamp(-r.half_sizes[0], r.half_sizes[0]);
    let t = rel.dot(&r.axes[1]).clamp(-r.half_sizes[1], r.half_sizes[1]);
    (p - (r.center + r.axes[0] * s + r.axes[1] * t)).norm_squared()
}

/// Squared distance from a point to a solid cuboid, by clamping its box coordinates.
pub fn point_cuboid_d2(p: &Point3, c: &Cuboid) -> Real {
    let m = c.rotation.matrix();
    let rel = p - c.center;
    (0..3)
        .map(|k| {
            let x = m.column(k).dot(&rel);
            let clamped = x.clamp(-c.half_extents[k], c.half_extents[k]);
            (x - clamped).powi(2)
        })
        .sum()
}

/// Reference segment-rectangle distance²: golden search on the segment parameter of the
/// point-rectangle distance (convex along the segment).
pub fn ref_segment_rectangle(p0: &Point3, p1: &Point3, r: &Rectangle) -> Real {
    golden_min(|t| point_rectangle_d2(&lerp(p0, p1, t), r)).1
}

/// Reference segment-cuboid distance² (solid box).
pub fn ref_segment_cuboid(p0: &Point3, p1: &Point3, c: &Cuboid) -> Real {
    golden_min(|t| point_cuboid_d2(&lerp(p0, p1, t), c)).1
}

/// Reference distance² to `rect` swept by a sphere of radius `radius`.
pub fn ref_segment_swept(p0: &Point3, p1: &Point3, rect: &Rectangle, radius: Real) -> Real {
    golden_min(|t| {
        let gap = (point_rectangle_d2(&lerp(p0, p1, t), rect).sqrt() - radius).max(0.0);
        gap * gap
    })
    .1
}

// ---------------------------------------------------------------------------------------------
// Generators. Every case is built from a mode, 32 uniform numbers in [-1, 1], an offset and a
// scale exponent, so proptest shrinks toward small, simple numbers.
// ---------------------------------------------------------------------------------------------

/// Raw material of a case.
#[derive(Debug, Clone)]
pub struct Raw {
    /// Which family of configurations.
    pub mode: usize,
    /// Uniform numbers in `[-1, 1]`.
    pub v: [Real; 32],
    /// A translation of the whole case, in units of the scale.
    pub offset: [Real; 3],
    /// `log10` of the scale, in `[-4, 3]`.
    pub exponent: Real,
}

/// Raw material with `modes` families.
pub fn raw(modes: usize) -> impl Strategy<Value = Raw> {
    (
        0..modes,
        prop::array::uniform32(-1.0..=1.0f64),
        prop::array::uniform3(-10.0..=10.0f64),
        -4.0..=3.0f64,
    )
        .prop_map(|(mode, v, offset, exponent)| Raw {
            mode,
            v,
            offset,
            exponent,
        })
}

impl Raw {
    /// The vector of entries `i..i + 3`.
    pub fn vec(&self, i: usize) -> Vector3 {
        Vector3::new(self.v[i], self.v[i + 1], self.v[i + 2])
    }

    /// The scale `10^exponent`.
    pub fn scale(&self) -> Real {
        10.0_f64.powf(self.exponent)
    }

    /// A rotation from entries `i..i + 3` (Euler angles up to ±pi).
    pub fn rotation(&self, i: usize) -> Rotation3 {
        let pi = std::f64::consts::PI;
        Rotation3::from_euler_angles(pi * self.v[i], pi * self.v[i + 1], pi * self.v[i + 2])
    }

    /// A number `10^(-12 |v[i]|)` in `[1e-12, 1]`: angles and heights down to 1e-12.
    pub fn tiny(&self, i: usize) -> Real {
        10.0_f64.powf(-12.0 * self.v[i].abs())
    }

    /// The world placement of local coordinates: `offset * scale + rotation * (scale * local)`.
    pub fn place(&self, rotation: &Rotation3, local: &Vector3) -> Point3 {
        let s = self.scale();
        Point3::from(Vector3::from(self.offset) * s + rotation * (local * s))
    }
}

/// A unit vector perpendicular to `d` (which must be non-zero).
pub fn perpendicular(d: &Vector3) -> Vector3 {
    let helper = if d.x.abs() < 0.6 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    d.cross(&helper).normalize()
}

/// The largest distance between any two of `points` (the scale a tolerance is relative to).
pub fn diameter(points: &[Point3]) -> Real {
    let mut d: Real = 0.0;
    for (i, p) in points.iter().enumerate() {
        for q in &points[i + 1..] {
            d = d.max((p - q).norm());
        }
    }
    d
}

/// A pair of segments.
#[derive(Debug, Clone, Copy)]
pub struct SegmentPair {
    /// Segment A.
    pub a: [Point3; 2],
    /// Segment B.
    pub b: [Point3; 2],
}

/// Families: 0 generic, 1 nearly parallel (angle 1e-12..1 rad, either orientation),
/// 2 exactly parallel or collinear (overlapping or disjoint), 3 zero-length (either or both),
/// 4 intersecting or touching (possibly at an endpoint), 5 perpendicular, 6 nearly collinear
/// (angle and sideways offset down to 1e-12, overlapping or one beyond the other).
pub const SEGMENT_PAIR_MODES: usize = 7;

/// Builds a segment pair from raw material.
pub fn segment_pair(r: &Raw) -> SegmentPair {
    let rot = r.rotation(29);
    let a0 = r.vec(0);
    let mut a1 = r.vec(3);
    if a1 == a0 {
        a1.x += 1.0;
    }
    let da = a1 - a0;
    let (b0, b1) = match r.mode {
        1 => {
            let angle = r.tiny(12) * if r.v[13] < 0.0 { -1.0 } else { 1.0 };
            let axis = nalgebra::Unit::new_normalize(perpendicular(&da));
            let db = Rotation3::from_axis_angle(&axis, angle) * da * (0.2 + r.v[14].abs());
            let db = if r.v[15] < 0.0 { -db } else { db };
            let b0 = a0 + da * r.v[16] * 1.5 + perpendicular(&da) * r.v[17];
            (b0, b0 + db)
        }
        2 => {
            // Collinear when v[12] > 0, else shifted sideways.
            let side = if r.v[12] > 0.0 {
                Vector3::zeros()
            } else {
                perpendicular(&da) * r.v[13]
            };
            let b0 = a0 + da * (r.v[14] * 2.0) + side;
            (b0, b0 + da * (r.v[15] * 2.0))
        }
        3 => {
            let (b0, b1) = (r.vec(6), r.vec(9));
            match (r.v[12] > 0.0, r.v[13] > 0.0) {
                (true, true) => {
                    a1 = a0;
                    (b0, b0)
                }
                (true, false) => {
                    a1 = a0;
                    (b0, b1)
                }
                _ => (b0, b0),
            }
        }
        4 => {
            // Both pass through a common point (ends may touch it: parameter exactly 0 or 1).
            let xi = if r.v[12] > 0.8 { 1.0 } else { r.v[12].abs() };
            let x = a0 + (a1 - a0) * xi;
            let db = r.vec(6);
            let tau = if r.v[13] > 0.8 { 0.0 } else { r.v[13].abs() };
            (x - db * tau, x + db * (1.0 - tau))
        }
        6 => {
            let angle = r.tiny(12) * r.v[13].signum();
            let axis = nalgebra::Unit::new_normalize(perpendicular(&da));
            let db = Rotation3::from_axis_angle(&axis, angle) * da * (r.v[14] * 2.0);
            let side = axis.cross(&da).normalize() * r.tiny(15) * r.v[16].signum();
            let b0 = a0 + da * (r.v[17] * 2.0) + side;
            (b0, b0 + db)
        }
        5 => {
            let db = perpendicular(&da) * r.v[12];
            let b0 = r.vec(6);
            (b0, b0 + db)
        }
        _ => (r.vec(6), r.vec(9)),
    };
    SegmentPair {
        a: [r.place(&rot, &a0), r.place(&rot, &a1)],
        b: [r.place(&rot, &b0), r.place(&rot, &b1)],
    }
}

/// A segment and a rectangle.
#[derive(Debug, Clone, Copy)]
pub struct SegmentRectangle {
    /// The segment.
    pub p: [Point3; 2],
    /// The rectangle.
    pub rect: Rectangle,
}

/// Families (in the rectangle's frame): 0 generic, 1 near the plane (height down to 1e-12),
/// 2 parallel to the plane, 3 perpendicular to it, 4 zero-length, 5 piercing, 6 in the plane,
/// 7 leaving the region above the rectangle across an edge (the paper's n = 1). Any family may get
/// a degenerate rectangle (a zero half size) from `v[28]`.
pub const SEGMENT_RECTANGLE_MODES: usize = 8;

/// Builds a segment-rectangle case from raw material.
pub fn segment_rectangle(r: &Raw) -> SegmentRectangle {
    let rot = r.rotation(29);
    let mut half = [0.1 + r.v[24].abs(), 0.1 + r.v[25].abs()];
    if r.v[28] > 0.8 {
        half[0] = 0.0;
    }
    if r.v[28] < -0.8 {
        half[1] = 0.0;
    }
    if r.v[28].abs() > 0.95 {
        half = [0.0, 0.0];
    }
    let range = |x: Real, h: Real| x * (h + 1.0);
    let generic = |i: usize| {
        Vector3::new(
            range(r.v[i], half[0]),
            range(r.v[i + 1], half[1]),
            r.v[i + 2],
        )
    };
    let (mut q0, mut q1) = (generic(0), generic(3));
    match r.mode {
        1 => {
            q0.z = r.tiny(6) * r.v[7].signum();
            q1.z = r.tiny(8) * r.v[9].signum();
        }
        2 => q1.z = q0.z,
        3 => {
            q1.x = q0.x;
            q1.y = q0.y;
        }
        4 => q1 = q0,
        5 => {
            let x = Vector3::new(r.v[6] * half[0], r.v[7] * half[1], 0.0);
            q0 = x + Vector3::new(r.v[8], r.v[9], 0.1 + r.v[10].abs());
            let t = 0.1 + r.v[11].abs();
            q1 = x - (q0 - x) * t;
        }
        6 => {
            q0.z = 0.0;
            q1.z = 0.0;
        }
        7 => {
            q0 = Vector3::new(r.v[6] * half[0], r.v[7] * half[1], r.v[8]);
            q1 = Vector3::new(
                r.v[9].signum() * (half[0] + 0.1 + r.v[10].abs() * 2.0),
                r.v[11] * half[1],
                r.v[12] * r.v[8].abs(),
            );
        }
        _ => {}
    }
    let rect = Rectangle {
        center: r.place(&rot, &Vector3::zeros()),
        axes: [rot * Vector3::x(), rot * Vector3::y()],
        half_sizes: [half[0] * r.scale(), half[1] * r.scale()],
    };
    SegmentRectangle {
        p: [r.place(&rot, &q0), r.place(&rot, &q1)],
        rect,
    }
}

/// A segment and a cuboid.
#[derive(Debug, Clone, Copy)]
pub struct SegmentCuboid {
    /// The segment.
    pub p: [Point3; 2],
    /// The cuboid.
    pub cuboid: Cuboid,
}

/// Families (in the box frame): 0 generic, 1 inside, 2 near a face (gap down to 1e-12),
/// 3 parallel to an edge and near it, 4 zero-length, 5 through the box, 6 near a vertex,
/// 7 long segment sweeping past the box. Any family may get a degenerate box (zero half extents)
/// from `v[28]`.
pub const SEGMENT_CUBOID_MODES: usize = 8;

/// Builds a segment-cuboid case from raw material.
pub fn segment_cuboid(r: &Raw) -> SegmentCuboid {
    let rot = r.rotation(29);
    let mut h = Vector3::new(
        0.05 + r.v[24].abs(),
        0.05 + r.v[25].abs(),
        0.05 + r.v[26].abs(),
    );
    if r.v[28] > 0.85 {
        h.z = 0.0;
    }
    if r.v[28] < -0.85 {
        h.y = 0.0;
        h.z = 0.0;
    }
    if r.v[28].abs() > 0.97 {
        h = Vector3::zeros();
    }
    let generic = |i: usize| {
        Vector3::new(
            r.v[i] * (h.x + 1.0),
            r.v[i + 1] * (h.y + 1.0),
            r.v[i + 2] * (h.z + 1.0),
        )
    };
    let (mut q0, mut q1) = (generic(0), generic(3));
    let k = ((r.v[27].abs() * 3.0) as usize).min(2);
    match r.mode {
        1 => {
            q0 = h.component_mul(&r.vec(6));
            q1 = h.component_mul(&r.vec(9));
        }
        2 => {
            let gap = r.tiny(12);
            q0 = h.component_mul(&r.vec(6));
            q1 = h.component_mul(&r.vec(9));
            q0[k] = h[k] + gap;
            q1[k] = h[k] + gap * (1.0 + r.v[13].abs());
        }
        3 => {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            q0[i] = h[i] + r.tiny(12);
            q1[i] = q0[i];
            q0[j] = h[j] * r.v[13].signum() + r.tiny(14) * r.v[13].signum();
            q1[j] = q0[j];
        }
        4 => q1 = q0,
        5 => {
            let x = h.component_mul(&r.vec(6));
            let d = r.vec(9) * 3.0;
            q0 = x - d;
            q1 = x + d;
        }
        6 => {
            let corner = Vector3::new(
                r.v[6].signum() * h.x,
                r.v[7].signum() * h.y,
                r.v[8].signum() * h.z,
            );
            q0 = corner + r.vec(9) * r.tiny(12);
            q1 = corner + r.vec(12) * (r.tiny(15) + 0.3);
        }
        7 => {
            q0 = r.vec(6) * 5.0;
            q1 = -q0 + r.vec(9);
        }
        _ => {}
    }
    let rotation = *rot.matrix();
    let cuboid = Cuboid::new(r.place(&rot, &Vector3::zeros()), rotation, h * r.scale())
        .expect("a valid cuboid");
    SegmentCuboid {
        p: [r.place(&rot, &q0), r.place(&rot, &q1)],
        cuboid,
    }
}

/// The corners of a cuboid.
pub fn cuboid_corners(c: &Cuboid) -> [Point3; 8] {
    let mut out = [Point3::origin(); 8];
    for (n, corner) in out.iter_mut().enumerate() {
        let signs = Vector3::new(
            if n & 1 == 0 { -1.0 } else { 1.0 },
            if n & 2 == 0 { -1.0 } else { 1.0 },
            if n & 4 == 0 { -1.0 } else { 1.0 },
        );
        *corner = c.to_world(&c.half_extents.component_mul(&signs));
    }
    out
}
