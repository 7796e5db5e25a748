//! Every distance query against an independent brute-force reference, on generic and degenerate
//! inputs at scales from 1e-4 to 1e3. Each property tracks its largest errors and prints them
//! (`cargo test --release --test geometry_properties -- --nocapture`); the case count comes from
//! `RDCBF_PROPTEST_CASES` (default 2000).
//!
//! Errors are in units of `scale²`, `scale` being the diameter of the case's points (plus a floor
//! for cases tiny compared with their distance from the origin, see [`error_unit`]):
//! - `over`: how far the closed form exceeds the reference minimum (must stay below 1e-9);
//! - `under`: how far it lies below the reference (the reference is an upper bound of the true
//!   minimum and the closed form reports the distance of a real pair of points, so this measures
//!   the reference's own error and rounding; must stay below 1e-9);
//! - `witness`: `| |point_on_segment - point_on_shape|² - d2 |` relative to `d2` (with a floor of
//!   `1e-4 magnitude scale` for rounding near contact), and how far the reported points are off
//!   the segment and off the shape relative to the case's largest coordinate (must stay below
//!   1e-9).

mod geometry_support;

use geometry_support::*;
use proptest::prelude::*;
use proptest::test_runner::{TestCaseError, TestRunner};
use rdcbf::geometry::*;
use rdcbf::math::{Point3, Real};
use std::cell::RefCell;

/// Largest allowed `over`, `under` and `witness` errors (see the module documentation).
const OVER_TOLERANCE: Real = 1e-9;
const UNDER_TOLERANCE: Real = 1e-9;
const WITNESS_TOLERANCE: Real = 1e-9;
/// The `d2` consistency is relative to `d2 + PAIR_FLOOR * magnitude * scale`.
const PAIR_FLOOR: Real = 1e-4;

/// The largest errors seen by one property.
#[derive(Debug, Default)]
struct Worst {
    cases: usize,
    over: Real,
    under: Real,
    witness: Real,
    /// The case with the largest `over` (for the report).
    over_case: String,
}

impl Worst {
    /// Records one case; `unit` is the case's error unit, from [`error_unit`].
    fn record(
        &mut self,
        closed: Real,
        reference: Real,
        unit: Real,
        witness: Real,
        case: impl FnOnce() -> String,
    ) {
        let s2 = unit.max(Real::MIN_POSITIVE);
        let over = (closed - reference) / s2;
        if over > self.over {
            self.over = over;
            self.over_case = case();
        }
        self.under = self.under.max((reference - closed) / s2);
        self.witness = self.witness.max(witness);
        self.cases += 1;
    }
}

/// Runs a property over `strategy`, prints the largest errors and asserts their bounds.
fn run<S: Strategy>(
    name: &str,
    strategy: S,
    body: impl Fn(&S::Value, &mut Worst) -> Result<(), TestCaseError>,
) {
    let worst = RefCell::new(Worst::default());
    let mut runner = TestRunner::new(config());
    let result = runner.run(&strategy, |value| body(&value, &mut worst.borrow_mut()));
    let w = worst.borrow();
    eprintln!(
        "max errors {name:<36} cases {:>7}  over {:.2e}  under {:.2e}  witness {:.2e}",
        w.cases, w.over, w.under, w.witness
    );
    if std::env::var("GEOMETRY_SHOW_WORST").is_ok() {
        eprintln!("worst {name}: {}", w.over_case);
    }
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    assert!(
        w.over <= OVER_TOLERANCE,
        "{name}: over {:e} at {}",
        w.over,
        w.over_case
    );
    assert!(w.under <= UNDER_TOLERANCE, "{name}: under {:e}", w.under);
    assert!(
        w.witness <= WITNESS_TOLERANCE,
        "{name}: witness {:e}",
        w.witness
    );
}

/// The unit distance² errors are measured in: `scale (scale + PAIR_FLOOR magnitude)`. It is
/// `scale²` unless the case is tiny compared with its distance from the origin, where rounding
/// of the coordinates themselves (about `1e-16 magnitude`) dominates: a pair 1e-11 apart at 100 m
/// from the origin cannot be resolved to 1e-9 of its own size in f64.
fn error_unit(scale: Real, mag: Real) -> Real {
    scale * (scale + PAIR_FLOOR * mag)
}

/// The largest coordinate magnitude of `points` (absolute rounding is relative to it).
fn magnitude(points: &[Point3]) -> Real {
    points
        .iter()
        .map(|p| p.coords.amax())
        .fold(Real::MIN_POSITIVE, Real::max)
}

/// Witness error of a segment-side result: the reported point must be `p0 + xi (p1 - p0)`,
/// `d2` must equal the squared distance of the reported points, everything finite, `xi` in
/// `[0, 1]`. Returned relative to the magnitude (positions) and to `magnitude * scale` (`d2`).
fn segment_witness(
    [p0, p1]: [&Point3; 2],
    xi: Real,
    [on_segment, on_other]: [&Point3; 2],
    d2: Real,
    mag: Real,
    scale: Real,
) -> Result<Real, TestCaseError> {
    prop_assert!(d2.is_finite() && d2 >= 0.0, "d2 {d2}");
    prop_assert!((0.0..=1.0).contains(&xi), "xi {xi}");
    prop_assert!(on_segment
        .iter()
        .chain(on_other.iter())
        .all(|x| x.is_finite()));
    let off_segment = (p0 + (p1 - p0) * xi - on_segment).norm() / mag;
    // Relative to d2, with a floor for rounding near contact: 2 d |rounding| <= 1e-13 mag scale.
    let pair = ((on_segment - on_other).norm_squared() - d2).abs();
    let pair = pair / (d2 + PAIR_FLOOR * mag * scale).max(Real::MIN_POSITIVE);
    Ok(off_segment.max(pair))
}

#[test]
fn point_segment_matches_reference() {
    run("point_segment", raw(SEGMENT_PAIR_MODES), |r, worst| {
        let c = segment_pair(r);
        let (p, [a0, a1]) = (c.b[0], c.a);
        let got = closest_points_point_segment(&p, &a0, &a1);
        let reference = ref_point_segment(&p, &a0, &a1);
        let (scale, mag) = (diameter(&[p, a0, a1]), magnitude(&[p, a0, a1]));
        let w = segment_witness(
            [&a0, &a1],
            got.xi,
            [&got.point_on_segment, &p],
            got.d2,
            mag,
            scale,
        )?;
        worst.record(got.d2, reference, error_unit(scale, mag), w, || {
            format!("{c:?}")
        });
        Ok(())
    });
}

#[test]
fn segment_segment_matches_both_references() {
    run("segment_segment", raw(SEGMENT_PAIR_MODES), |r, worst| {
        let c = segment_pair(r);
        let ([a0, a1], [b0, b1]) = (c.a, c.b);
        let got = closest_points_segment_segment(&a0, &a1, &b0, &b1);
        prop_assert!((0.0..=1.0).contains(&got.tau), "tau {}", got.tau);
        let active = ref_segment_segment_active_set(&a0, &a1, &b0, &b1);
        let golden = ref_segment_segment_golden(&a0, &a1, &b0, &b1);
        let pts = [a0, a1, b0, b1];
        let (scale, mag) = (diameter(&pts), magnitude(&pts));
        let on_b = b0 + (b1 - b0) * got.tau;
        let w = segment_witness(
            [&a0, &a1],
            got.xi,
            [&got.point_a, &got.point_b],
            got.d2,
            mag,
            scale,
        )?
        .max((on_b - got.point_b).norm() / mag);
        worst.record(
            got.d2,
            active.min(golden),
            error_unit(scale, mag),
            w,
            || format!("{c:?}"),
        );
        // Each reference on its own must agree too.
        let s2 = error_unit(scale, mag);
        prop_assert!(
            (got.d2 - active).abs() <= UNDER_TOLERANCE * s2,
            "active {active} vs {got:?}"
        );
        prop_assert!(
            (got.d2 - golden).abs() <= UNDER_TOLERANCE * s2,
            "golden {golden} vs {got:?}"
        );
        Ok(())
    });
}

#[test]
fn segment_rectangle_matches_reference() {
    run(
        "segment_rectangle",
        raw(SEGMENT_RECTANGLE_MODES),
        |r, worst| {
            let c = segment_rectangle(r);
            let [p0, p1] = c.p;
            let got = closest_points_segment_rectangle(&p0, &p1, &c.rect);
            let reference = ref_segment_rectangle(&p0, &p1, &c.rect);
            let pts = [
                p0,
                p1,
                c.rect.corners()[0],
                c.rect.corners()[2],
                c.rect.corners()[1],
            ];
            let (scale, mag) = (diameter(&pts), magnitude(&pts));
            let off_shape = point_rectangle_d2(&got.point_on_shape, &c.rect).sqrt() / mag;
            let w = segment_witness(
                [&p0, &p1],
                got.xi,
                [&got.point_on_segment, &got.point_on_shape],
                got.d2,
                mag,
                scale,
            )?
            .max(off_shape);
            worst.record(got.d2, reference, error_unit(scale, mag), w, || {
                format!("{c:?}")
            });
            Ok(())
        },
    );
}

#[test]
fn segment_cuboid_matches_reference() {
    run("segment_cuboid", raw(SEGMENT_CUBOID_MODES), |r, worst| {
        let c = segment_cuboid(r);
        let [p0, p1] = c.p;
        let got = closest_points_segment_cuboid(&p0, &p1, &c.cuboid);
        let reference = ref_segment_cuboid(&p0, &p1, &c.cuboid);
        let mut pts = vec![p0, p1];
        pts.extend(cuboid_corners(&c.cuboid));
        let (scale, mag) = (diameter(&pts), magnitude(&pts));
        let off_shape = point_cuboid_d2(&got.point_on_shape, &c.cuboid).sqrt() / mag;
        let w = segment_witness(
            [&p0, &p1],
            got.xi,
            [&got.point_on_segment, &got.point_on_shape],
            got.d2,
            mag,
            scale,
        )?
        .max(off_shape);
        worst.record(got.d2, reference, error_unit(scale, mag), w, || {
            format!("{c:?}")
        });
        Ok(())
    });
}

#[test]
fn segment_cuboid_bounding_matches_reference_and_never_exceeds_exact() {
    run(
        "segment_cuboid_bounding",
        raw(SEGMENT_CUBOID_MODES),
        |r, worst| {
            let c = segment_cuboid(r);
            let [p0, p1] = c.p;
            let bb = cuboid_bounding_box(&c.cuboid.half_extents);
            let got = closest_points_segment_cuboid_bounding(&p0, &p1, &c.cuboid, &bb);
            let rect = bb.rectangle(&c.cuboid);
            let reference = ref_segment_swept(&p0, &p1, &rect, bb.r_e);
            let mut pts = vec![p0, p1];
            pts.extend(cuboid_corners(&c.cuboid));
            let (scale, mag) = (diameter(&pts), magnitude(&pts));
            // The shape's point is on the swept surface, or the common point inside it.
            let from_r2 = point_rectangle_d2(&got.point_on_shape, &rect).sqrt();
            let off_shape = if got.d2 > 0.0 {
                (from_r2 - bb.r_e).abs() / mag
            } else {
                (from_r2 - bb.r_e).max(0.0) / mag
            };
            let w = segment_witness(
                [&p0, &p1],
                got.xi,
                [&got.point_on_segment, &got.point_on_shape],
                got.d2,
                mag,
                scale,
            )?
            .max(off_shape);
            worst.record(got.d2, reference, error_unit(scale, mag), w, || {
                format!("{c:?}")
            });
            let exact = closest_points_segment_cuboid(&p0, &p1, &c.cuboid);
            prop_assert!(
                got.d2 <= exact.d2 + 1e-12 * error_unit(scale, mag),
                "bounding {} > exact {}",
                got.d2,
                exact.d2
            );
            Ok(())
        },
    );
}
