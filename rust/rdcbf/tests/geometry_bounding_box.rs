//! The paper's cuboid bounding shape: it contains the cuboid, its `d_re` minimises `V_b` over
//! `[0, b]` (against a dense grid and a golden-section search written here), and its volume
//! formula matches a Monte Carlo estimate. (That the bounding distance never exceeds the exact
//! one is a property in geometry_properties.) Case count from `RDCBF_PROPTEST_CASES`.

mod geometry_support;

use geometry_support::*;
use proptest::prelude::*;
use proptest::test_runner::TestRunner;
use rdcbf::geometry::*;
use rdcbf::math::{Matrix3, Point3, Real, Vector3};
use std::f64::consts::PI;

/// The swept volume for half extents `a >= b >= h` and inset `d`, written from the paper's eq.
/// BoundingV with `a_r = 2a`, `b_r = 2b`, `h_r = 2h` (`x_r = a_r - 2d`, `r_e² = 2d² + h_r²/4`).
fn paper_volume(a: Real, b: Real, h: Real, d: Real) -> Real {
    let (a_r, b_r, h_r) = (2.0 * a, 2.0 * b, 2.0 * h);
    let (x_r, y_r) = (a_r - 2.0 * d, b_r - 2.0 * d);
    let r_e = (2.0 * d * d + h_r * h_r / 4.0).sqrt();
    2.0 * x_r * y_r * r_e + PI * r_e.powi(2) * (x_r + y_r) + 4.0 / 3.0 * PI * r_e.powi(3)
}

/// Half extents in random order and scale, with ties and zeros.
fn half_extents() -> impl Strategy<Value = Vector3> {
    (
        prop::array::uniform3(0.0..=1.0f64),
        -3.0..=2.0f64,
        0usize..6,
    )
        .prop_map(|(v, exponent, special)| {
            let mut e = Vector3::from(v) * 10.0_f64.powf(exponent);
            match special {
                1 => e.y = e.x,
                2 => e = Vector3::repeat(e.x),
                3 => e.z = 0.0,
                4 => e.z = e.x * 1e-6,
                _ => {}
            }
            e
        })
}

fn run<S: Strategy>(strategy: S, body: impl Fn(&S::Value) -> Result<(), TestCaseError>) {
    let mut runner = TestRunner::new(config());
    if let Err(e) = runner.run(&strategy, |v| body(&v)) {
        panic!("{e}");
    }
}

#[test]
fn d_re_minimises_the_volume() {
    run(half_extents(), |e| {
        let bb = cuboid_bounding_box(e);
        // The order is a permutation sorting the half extents in descending order.
        let mut seen = [false; 3];
        for &k in &bb.axes_order {
            seen[k] = true;
        }
        prop_assert!(seen.iter().all(|&s| s), "{:?}", bb.axes_order);
        let [a, b, h] = bb.axes_order.map(|k| e[k]);
        prop_assert!(a >= b && b >= h);
        prop_assert!(
            (0.0..=b).contains(&bb.d_re),
            "d_re {} outside [0, {b}]",
            bb.d_re
        );
        prop_assert_eq!(bb.rect_half_sizes, [a - bb.d_re, b - bb.d_re]);
        prop_assert!((bb.r_e - (2.0 * bb.d_re * bb.d_re + h * h).sqrt()).abs() <= 1e-15 * a);
        let v = paper_volume(a, b, h, bb.d_re);
        prop_assert!((bb.volume - v).abs() <= 1e-14 * v.max(Real::MIN_POSITIVE));

        // Dense grid, then golden-section search between the best grid point's neighbours.
        const GRID: usize = 4096;
        let at = |i: usize| b * i as Real / GRID as Real;
        let (mut best_i, mut grid_min) = (0, paper_volume(a, b, h, 0.0));
        for i in 1..=GRID {
            let vi = paper_volume(a, b, h, at(i));
            if vi < grid_min {
                (best_i, grid_min) = (i, vi);
            }
        }
        let (lo, hi) = (at(best_i.saturating_sub(1)), at((best_i + 1).min(GRID)));
        let (t, refined) = golden_min(|t| paper_volume(a, b, h, lo + t * (hi - lo)));
        let d_ref = lo + t * (hi - lo);
        let v_ref = refined.min(grid_min);
        prop_assert!(
            v <= v_ref * (1.0 + 1e-12),
            "V(d_re) = {v} above the reference {v_ref}"
        );
        prop_assert!(
            v >= v_ref * (1.0 - 1e-12),
            "V(d_re) = {v} below the reference {v_ref}?"
        );
        prop_assert!(
            (bb.d_re - d_ref).abs() <= 1e-5 * b.max(Real::MIN_POSITIVE),
            "d_re {} vs {d_ref}",
            bb.d_re
        );

        // An interior minimum is a root of dV/dd. With l = the distance to the nearer end (the
        // length over which V changes shape), Richardson-extrapolated central differences at
        // steps l/1000 and l/2000 must vanish to 1e-9 V / l, i.e. the root is exact to ~1e-9 l.
        let l = bb.d_re.min(b - bb.d_re);
        if h > 0.0 && l > 1e-6 * b {
            let central = |step: Real| {
                (paper_volume(a, b, h, bb.d_re + step) - paper_volume(a, b, h, bb.d_re - step))
                    / (2.0 * step)
            };
            let slope = (4.0 * central(5e-4 * l) - central(1e-3 * l)) / 3.0;
            prop_assert!(
                slope.abs() <= 1e-9 * v / l,
                "slope {slope} at d_re {} (V {v}, l {l})",
                bb.d_re
            );
        }
        Ok(())
    });
}

#[test]
fn the_swept_shape_contains_the_cuboid() {
    run((half_extents(), raw(1)), |(e, r)| {
        let rot = r.rotation(0);
        let cuboid = Cuboid::new(r.place(&rot, &Vector3::zeros()), *rot.matrix(), *e)
            .map_err(|err| TestCaseError::fail(err.to_string()))?;
        let bb = cuboid_bounding_box(e);
        let rect = bb.rectangle(&cuboid);
        let size = e.amax();
        let tol = 1e-12 * (size + cuboid.center.coords.amax());
        let dist = |p: &Point3| point_rectangle_d2(p, &rect).sqrt();
        // Every vertex lies exactly on the swept surface...
        for v in cuboid_corners(&cuboid) {
            prop_assert!(
                (dist(&v) - bb.r_e).abs() <= tol,
                "vertex at {} vs r_e {}",
                dist(&v),
                bb.r_e
            );
        }
        // ... and points sampled on the faces and edges lie inside it.
        for i in 0..9 {
            let mut local = e.component_mul(&r.vec(3 * i + 3));
            let k = i % 3;
            local[k] = e[k] * if r.v[3 * i + 4] < 0.0 { -1.0 } else { 1.0 };
            if i >= 6 {
                let j = (k + 1) % 3;
                local[j] = e[j] * if r.v[3 * i + 5] < 0.0 { -1.0 } else { 1.0 };
            }
            let p = cuboid.to_world(&local);
            prop_assert!(
                dist(&p) <= bb.r_e + tol,
                "surface point at {} > r_e {}",
                dist(&p),
                bb.r_e
            );
        }
        Ok(())
    });
}

#[test]
fn the_volume_formula_matches_monte_carlo() {
    // The swept shape of R2 (half sizes rx, ry) by r_e, sampled in its bounding box.
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as Real / (1u64 << 53) as Real * 2.0 - 1.0
    };
    for e in [
        Vector3::new(1.0, 0.6, 0.3),
        Vector3::new(0.5, 0.5, 0.5),
        Vector3::new(2.0, 0.2, 0.1),
    ] {
        let cuboid = Cuboid::new(Point3::origin(), Matrix3::identity(), e).unwrap();
        let bb = cuboid_bounding_box(&e);
        let rect = bb.rectangle(&cuboid);
        let extent = [
            bb.rect_half_sizes[0] + bb.r_e,
            bb.rect_half_sizes[1] + bb.r_e,
            bb.r_e,
        ];
        let axes = [rect.axes[0], rect.axes[1], rect.normal()];
        const SAMPLES: usize = 1_000_000;
        let mut inside = 0usize;
        for _ in 0..SAMPLES {
            let p = Point3::origin()
                + axes[0] * (extent[0] * uniform())
                + axes[1] * (extent[1] * uniform())
                + axes[2] * (extent[2] * uniform());
            if point_rectangle_d2(&p, &rect) <= bb.r_e * bb.r_e {
                inside += 1;
            }
        }
        let box_volume = 8.0 * extent[0] * extent[1] * extent[2];
        let estimate = box_volume * inside as Real / SAMPLES as Real;
        // One standard deviation is below 0.1% here; allow 0.5%.
        assert!(
            (estimate - bb.volume).abs() <= 5e-3 * bb.volume,
            "{e:?}: Monte Carlo {estimate} vs V_b {}",
            bb.volume
        );
        eprintln!(
            "half extents {:?}: d_re {:.6}, r_e {:.6}, V_b {:.6} (Monte Carlo {estimate:.6}), box {:.6}",
            e.as_slice(),
            bb.d_re,
            bb.r_e,
            bb.volume,
            8.0 * e.x * e.y * e.z
        );
    }
}
