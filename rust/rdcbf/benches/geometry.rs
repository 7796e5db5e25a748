//! Nanoseconds per distance query, over a pre-generated batch of random inputs in a robot-sized
//! workspace (links 0.1-0.6 m long within 1.5 m of obstacles of 0.05-0.5 m half size). Each
//! iteration runs one query on the next input of the batch, so criterion's time is per call.
//!
//! `cargo bench -p rdcbf --bench geometry`

use criterion::{criterion_group, criterion_main, Criterion};
use rdcbf::geometry::*;
use rdcbf::math::{Point3, Real, Rotation3, Vector3};
use std::hint::black_box;

/// Inputs per batch (a power of two, so the index wraps with a mask).
const BATCH: usize = 1024;

/// xorshift64: reproducible inputs without another dependency.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: Real, hi: Real) -> Real {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * ((self.0 >> 11) as Real / (1u64 << 53) as Real)
    }

    fn point(&mut self, r: Real) -> Point3 {
        Point3::new(
            self.uniform(-r, r),
            self.uniform(-r, r),
            self.uniform(-r, r),
        )
    }

    fn segment(&mut self) -> (Point3, Point3) {
        let a = self.point(1.5);
        let d = Vector3::new(
            self.uniform(-1.0, 1.0),
            self.uniform(-1.0, 1.0),
            self.uniform(-1.0, 1.0),
        );
        (a, a + d.normalize() * self.uniform(0.1, 0.6))
    }

    fn rotation(&mut self) -> Rotation3 {
        let pi = std::f64::consts::PI;
        Rotation3::from_euler_angles(
            self.uniform(-pi, pi),
            self.uniform(-pi, pi),
            self.uniform(-pi, pi),
        )
    }

    fn cuboid(&mut self) -> Cuboid {
        let h = Vector3::new(
            self.uniform(0.05, 0.5),
            self.uniform(0.05, 0.5),
            self.uniform(0.05, 0.5),
        );
        let c = self.point(0.5);
        let rot = self.rotation();
        Cuboid::new(c, *rot.matrix(), h).expect("valid cuboid")
    }

    fn rectangle(&mut self) -> Rectangle {
        let rot = self.rotation();
        Rectangle::new(
            self.point(0.5),
            [rot * Vector3::x(), rot * Vector3::y()],
            [self.uniform(0.05, 0.5), self.uniform(0.05, 0.5)],
        )
        .expect("valid rectangle")
    }
}

/// Runs `query` on the batch, one input per iteration.
fn per_call<T>(c: &mut Criterion, name: &str, batch: &[T], query: impl Fn(&T) -> Real) {
    let mut i = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            i = (i + 1) & (BATCH - 1);
            query(black_box(&batch[i]))
        })
    });
}

fn geometry(c: &mut Criterion) {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let segments: Vec<_> = (0..BATCH).map(|_| (rng.segment(), rng.segment())).collect();
    let points: Vec<_> = (0..BATCH)
        .map(|_| (rng.point(1.5), rng.segment()))
        .collect();
    let rects: Vec<_> = (0..BATCH)
        .map(|_| (rng.segment(), rng.rectangle()))
        .collect();
    let cuboids: Vec<_> = (0..BATCH)
        .map(|_| {
            let cuboid = rng.cuboid();
            (
                rng.segment(),
                cuboid,
                cuboid_bounding_box(&cuboid.half_extents),
            )
        })
        .collect();

    per_call(c, "point_segment", &points, |(p, (a0, a1))| {
        closest_points_point_segment(p, a0, a1).d2
    });
    per_call(c, "segment_segment", &segments, |((a0, a1), (b0, b1))| {
        closest_points_segment_segment(a0, a1, b0, b1).d2
    });
    per_call(c, "segment_rectangle", &rects, |((p0, p1), r)| {
        closest_points_segment_rectangle(p0, p1, r).d2
    });
    per_call(
        c,
        "segment_cuboid_exact",
        &cuboids,
        |((p0, p1), cuboid, _)| closest_points_segment_cuboid(p0, p1, cuboid).d2,
    );
    // For comparison: the naive exact answer, six independent segment-rectangle queries.
    per_call(
        c,
        "segment_cuboid_six_faces",
        &cuboids,
        |((p0, p1), cuboid, _)| {
            cuboid
                .faces()
                .iter()
                .map(|f| closest_points_segment_rectangle(p0, p1, f).d2)
                .fold(Real::INFINITY, Real::min)
        },
    );
    per_call(
        c,
        "segment_cuboid_bounding",
        &cuboids,
        |((p0, p1), cuboid, bb)| closest_points_segment_cuboid_bounding(p0, p1, cuboid, bb).d2,
    );
    per_call(c, "cuboid_bounding_box", &cuboids, |(_, cuboid, _)| {
        cuboid_bounding_box(&cuboid.half_extents).d_re
    });
    per_call(
        c,
        "segment_segment+gradient",
        &segments,
        |((a0, a1), (b0, b1))| {
            let r = closest_points_segment_segment(a0, a1, b0, b1);
            distance_gradient(&r.point_a, &r.point_b, r.xi).d_a0.x
        },
    );
}

criterion_group!(benches, geometry);
criterion_main!(benches);
