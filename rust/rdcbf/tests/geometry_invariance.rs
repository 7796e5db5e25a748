//! Symmetries, rigid-motion invariance and the envelope-theorem gradients of every query.
//! Case count from `RDCBF_PROPTEST_CASES` (default 2000).

mod geometry_support;

use geometry_support::*;
use proptest::prelude::*;
use proptest::test_runner::{TestCaseError, TestRunner};
use rdcbf::geometry::*;
use rdcbf::math::{Isometry3, Point3, Real, UnitQuaternion, Vector3};
use std::cell::Cell;

/// Runs `body` on `cases()` cases of `strategy` and panics on the first failure.
fn check<S: Strategy>(strategy: S, body: impl Fn(&S::Value) -> Result<(), TestCaseError>) {
    let mut runner = TestRunner::new(config());
    if let Err(e) = runner.run(&strategy, |v| body(&v)) {
        panic!("{e}");
    }
}

/// The unit distance² differences are measured in (as in geometry_properties).
fn unit(points: &[Point3]) -> Real {
    let scale = diameter(points);
    let mag = points.iter().map(|p| p.coords.amax()).fold(0.0, Real::max);
    (scale * (scale + 1e-4 * mag)).max(Real::MIN_POSITIVE)
}

// --- segment-segment symmetry ------------------------------------------------------------------

#[test]
fn segment_segment_is_symmetric_under_swapping_and_reversing() {
    check(raw(SEGMENT_PAIR_MODES), |r| {
        let c = segment_pair(r);
        let ([a0, a1], [b0, b1]) = (c.a, c.b);
        let base = closest_points_segment_segment(&a0, &a1, &b0, &b1);
        let swapped = closest_points_segment_segment(&b0, &b1, &a0, &a1);
        let rev_a = closest_points_segment_segment(&a1, &a0, &b0, &b1);
        let rev_b = closest_points_segment_segment(&a0, &a1, &b1, &b0);
        let u = unit(&[a0, a1, b0, b1]);
        for other in [swapped, rev_a, rev_b] {
            prop_assert!(
                (base.d2 - other.d2).abs() <= 1e-12 * u,
                "{base:?} vs {other:?}"
            );
        }
        // Closest points are unique away from parallel and zero-length segments.
        let (da, db) = (a1 - a0, b1 - b0);
        let sin2 = da.cross(&db).norm_squared() / (da.norm_squared() * db.norm_squared());
        if sin2 > 1e-4 {
            let tol = 1e-7 * u.sqrt();
            prop_assert!((base.point_a - swapped.point_b).norm() <= tol);
            prop_assert!((base.point_b - swapped.point_a).norm() <= tol);
            prop_assert!((base.point_a - rev_a.point_a).norm() <= tol);
            prop_assert!((base.point_b - rev_b.point_b).norm() <= tol);
            prop_assert!(
                (base.xi - swapped.tau).abs() <= 1e-6 && (base.xi - (1.0 - rev_a.xi)).abs() <= 1e-6
            );
            prop_assert!((base.tau - (1.0 - rev_b.tau)).abs() <= 1e-6);
        }
        Ok(())
    });
}

// --- rigid motions -----------------------------------------------------------------------------

/// A rigid motion from raw entries (rotation from `v[26..29]`, translation from `offset`).
fn motion(r: &Raw) -> Isometry3 {
    let rot = r.rotation(26);
    let t = Vector3::from(r.offset) * r.scale() * 3.0;
    Isometry3::from_parts(
        nalgebra::Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

#[test]
fn every_query_is_invariant_under_rigid_motions() {
    check(
        raw(SEGMENT_CUBOID_MODES.max(SEGMENT_RECTANGLE_MODES)),
        |r| {
            let m = motion(r);
            let rot = m.rotation.to_rotation_matrix();

            // Segments.
            let c = segment_pair(&Raw {
                mode: r.mode % SEGMENT_PAIR_MODES,
                ..r.clone()
            });
            let ([a0, a1], [b0, b1]) = (c.a, c.b);
            let moved = [m * a0, m * a1, m * b0, m * b1];
            let u = unit(&[a0, a1, b0, b1]).max(unit(&moved));
            let d = closest_points_segment_segment(&a0, &a1, &b0, &b1);
            let dm = closest_points_segment_segment(&moved[0], &moved[1], &moved[2], &moved[3]);
            prop_assert!(
                (d.d2 - dm.d2).abs() <= 1e-10 * u,
                "segment {} vs {}",
                d.d2,
                dm.d2
            );
            let ps = closest_points_point_segment(&b0, &a0, &a1);
            let psm = closest_points_point_segment(&moved[2], &moved[0], &moved[1]);
            prop_assert!(
                (ps.d2 - psm.d2).abs() <= 1e-10 * u,
                "point {} vs {}",
                ps.d2,
                psm.d2
            );

            // Rectangle.
            let c = segment_rectangle(r);
            let rect_m = Rectangle {
                center: m * c.rect.center,
                axes: [rot * c.rect.axes[0], rot * c.rect.axes[1]],
                half_sizes: c.rect.half_sizes,
            };
            let (p0, p1) = (c.p[0], c.p[1]);
            let u = unit(&[p0, p1, c.rect.corners()[0], c.rect.corners()[2]]).max(unit(&[
                m * p0,
                m * p1,
                rect_m.corners()[0],
                rect_m.corners()[2],
            ]));
            let d = closest_points_segment_rectangle(&p0, &p1, &c.rect);
            let dm = closest_points_segment_rectangle(&(m * p0), &(m * p1), &rect_m);
            prop_assert!(
                (d.d2 - dm.d2).abs() <= 1e-10 * u,
                "rectangle {} vs {}",
                d.d2,
                dm.d2
            );

            // Cuboid, exact and bounding.
            let c = segment_cuboid(r);
            let cub_m = Cuboid::new(
                m * c.cuboid.center,
                rot.matrix() * c.cuboid.rotation.matrix(),
                c.cuboid.half_extents,
            )
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
            let (p0, p1) = (c.p[0], c.p[1]);
            let mut pts = vec![p0, p1, m * p0, m * p1];
            pts.extend(cuboid_corners(&c.cuboid));
            pts.extend(cuboid_corners(&cub_m));
            let u = unit(&pts);
            let d = closest_points_segment_cuboid(&p0, &p1, &c.cuboid);
            let dm = closest_points_segment_cuboid(&(m * p0), &(m * p1), &cub_m);
            prop_assert!(
                (d.d2 - dm.d2).abs() <= 1e-10 * u,
                "cuboid {} vs {}",
                d.d2,
                dm.d2
            );
            let bb = cuboid_bounding_box(&c.cuboid.half_extents);
            let d = closest_points_segment_cuboid_bounding(&p0, &p1, &c.cuboid, &bb);
            let dm = closest_points_segment_cuboid_bounding(&(m * p0), &(m * p1), &cub_m, &bb);
            prop_assert!(
                (d.d2 - dm.d2).abs() <= 1e-10 * u,
                "bounding {} vs {}",
                d.d2,
                dm.d2
            );
            Ok(())
        },
    );
}

// --- gradients ---------------------------------------------------------------------------------

/// The nine inputs a gradient is taken with respect to: A0, A1 and the obstacle translation.
#[derive(Clone, Copy)]
struct Inputs {
    a0: Point3,
    a1: Point3,
    shift: Vector3,
}

impl Inputs {
    fn nudged(&self, k: usize, h: Real) -> Inputs {
        let mut out = *self;
        match k / 3 {
            0 => out.a0[k % 3] += h,
            1 => out.a1[k % 3] += h,
            _ => out.shift[k % 3] += h,
        }
        out
    }
}

/// What a gradient check found.
enum Checked {
    /// Analytic and central differences agree.
    Smooth,
    /// In contact (or nearly): the gradient must vanish at `d2 = 0`.
    Contact,
    /// Forward and backward differences disagree: a kink, left out.
    Kink,
}

/// Compares the envelope gradient with central differences of `d2` (step `1e-6 scale`): they
/// must agree to `1e-6 scale` plus the curvature term `|forward - backward|`. A configuration
/// whose forward and backward differences disagree by more than `1e-4 scale` is a kink (parallel
/// segments with a non-unique `xi`, a zero-length link) and is left out. At `d2 = 0` the gradient
/// must be zero.
fn gradient_matches(
    x: Inputs,
    scale: Real,
    query: impl Fn(&Inputs) -> (Real, Point3, Point3, Real),
) -> Result<Checked, TestCaseError> {
    let (d2, on_seg, on_obs, xi) = query(&x);
    let g = distance_gradient(&on_seg, &on_obs, xi);
    let analytic = [g.d_a0, g.d_a1, g.d_p];
    if d2 <= 1e-6 * scale * scale {
        if d2 == 0.0 {
            for v in analytic {
                prop_assert!(v.norm() <= 1e-12 * scale, "gradient {v} at contact");
            }
        }
        return Ok(Checked::Contact);
    }
    let h = 1e-6 * scale;
    for k in 0..9 {
        let (fp, fm) = (query(&x.nudged(k, h)).0, query(&x.nudged(k, -h)).0);
        let (forward, backward) = ((fp - d2) / h, (d2 - fm) / h);
        // Smooth: forward - backward = h D'' (about 2e-6 scale). A larger jump is a kink.
        let jump = (forward - backward).abs();
        if jump > 1e-4 * scale {
            return Ok(Checked::Kink);
        }
        let central = (fp - fm) / (2.0 * h);
        let an = analytic[k / 3][k % 3];
        prop_assert!(
            (central - an).abs() <= 1e-6 * scale + jump,
            "input {k}: analytic {an}, central difference {central} (forward {forward}, backward {backward}), d2 {d2}, xi {xi}, points {on_seg} {on_obs}"
        );
    }
    Ok(Checked::Smooth)
}

/// A query as the gradient check sees it: inputs to `(d2, point on segment, point on obstacle,
/// xi)`.
type Query = Box<dyn Fn(&Inputs) -> (Real, Point3, Point3, Real)>;

/// Runs the gradient check for one query; at most 5% of the cases out of contact may be kinks.
fn gradient_property(
    name: &str,
    modes: &'static [usize],
    build: impl Fn(&Raw) -> (Inputs, Real, Query),
) {
    let counts = Cell::new([0usize; 3]);
    check(raw(modes.len()), |r| {
        // Scale 1 around the origin (finite differences need room, not range), and only the
        // families that are smooth in general (degenerate ones are kinks by construction).
        let r = Raw {
            mode: modes[r.mode],
            exponent: 0.0,
            offset: [0.0; 3],
            ..r.clone()
        };
        let (x, scale, query) = build(&r);
        let mut c = counts.get();
        c[gradient_matches(x, scale, query)? as usize] += 1;
        counts.set(c);
        Ok(())
    });
    let [smooth, contact, kink] = counts.get();
    eprintln!("gradient {name:<24} smooth {smooth}, contact {contact}, kinks left out {kink}");
    assert!(
        smooth > 0 && kink * 20 <= smooth + kink,
        "{name}: too many kinks ({kink} of {})",
        smooth + kink
    );
}

#[test]
fn gradient_point_segment() {
    gradient_property("point_segment", &[0, 5], |r| {
        let c = segment_pair(r);
        let x = Inputs {
            a0: c.a[0],
            a1: c.a[1],
            shift: Vector3::zeros(),
        };
        let p = c.b[0];
        let scale = diameter(&[c.a[0], c.a[1], p]);
        (
            x,
            scale,
            Box::new(move |x: &Inputs| {
                let q = p + x.shift;
                let r = closest_points_point_segment(&q, &x.a0, &x.a1);
                (r.d2, r.point_on_segment, q, r.xi)
            }),
        )
    });
}

#[test]
fn gradient_segment_segment() {
    gradient_property("segment_segment", &[0, 5], |r| {
        let c = segment_pair(r);
        let x = Inputs {
            a0: c.a[0],
            a1: c.a[1],
            shift: Vector3::zeros(),
        };
        let [b0, b1] = c.b;
        let scale = diameter(&[c.a[0], c.a[1], b0, b1]);
        (
            x,
            scale,
            Box::new(move |x: &Inputs| {
                let r =
                    closest_points_segment_segment(&x.a0, &x.a1, &(b0 + x.shift), &(b1 + x.shift));
                (r.d2, r.point_a, r.point_b, r.xi)
            }),
        )
    });
}

#[test]
fn gradient_segment_rectangle() {
    gradient_property("segment_rectangle", &[0, 1, 7], |r| {
        let c = segment_rectangle(r);
        let x = Inputs {
            a0: c.p[0],
            a1: c.p[1],
            shift: Vector3::zeros(),
        };
        let rect = c.rect;
        let scale = diameter(&[c.p[0], c.p[1], rect.corners()[0], rect.corners()[2]]);
        (
            x,
            scale,
            Box::new(move |x: &Inputs| {
                let r = closest_points_segment_rectangle(&x.a0, &x.a1, &rect.translated(&x.shift));
                (r.d2, r.point_on_segment, r.point_on_shape, r.xi)
            }),
        )
    });
}

#[test]
fn gradient_segment_cuboid() {
    gradient_property("segment_cuboid", &[0, 7], |r| {
        let c = segment_cuboid(r);
        let x = Inputs {
            a0: c.p[0],
            a1: c.p[1],
            shift: Vector3::zeros(),
        };
        let cuboid = c.cuboid;
        let mut pts = vec![c.p[0], c.p[1]];
        pts.extend(cuboid_corners(&cuboid));
        (
            x,
            diameter(&pts),
            Box::new(move |x: &Inputs| {
                let r = closest_points_segment_cuboid(&x.a0, &x.a1, &cuboid.translated(&x.shift));
                (r.d2, r.point_on_segment, r.point_on_shape, r.xi)
            }),
        )
    });
}

#[test]
fn gradient_segment_cuboid_bounding() {
    gradient_property("segment_cuboid_bounding", &[0, 7], |r| {
        let c = segment_cuboid(r);
        let x = Inputs {
            a0: c.p[0],
            a1: c.p[1],
            shift: Vector3::zeros(),
        };
        let cuboid = c.cuboid;
        let bb = cuboid_bounding_box(&cuboid.half_extents);
        let mut pts = vec![c.p[0], c.p[1]];
        pts.extend(cuboid_corners(&cuboid));
        (
            x,
            diameter(&pts),
            Box::new(move |x: &Inputs| {
                let r = closest_points_segment_cuboid_bounding(
                    &x.a0,
                    &x.a1,
                    &cuboid.translated(&x.shift),
                    &bb,
                );
                (r.d2, r.point_on_segment, r.point_on_shape, r.xi)
            }),
        )
    });
}
