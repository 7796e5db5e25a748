//! The APF baseline's command against the filter step, on the states logged from closed-loop
//! runs of scenario A (4 obstacles) and scenario B (22 obstacles) of `filter_support` (the
//! scenes of the `filter` bench). Each iteration takes the next logged state, moves the
//! obstacles to their logged positions and computes the command:
//!
//! - `apf_command`: `Apf::update_obstacles` + `Apf::command` (FK, every (capsule, sphere) pair,
//!   the Jacobian-transpose of each active pair, the scaling into the limits);
//! - `filter_step`: `Filter::step` on the same states, for the ratio.
//!
//! Times are wall-clock (criterion's default). Run with `cargo bench -p rdcbf --bench apf`.

#[path = "../tests/filter_support/mod.rs"]
mod filter_support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use filter_support::{filter, record, scenario_a, scenario_b, Recording};
use rdcbf::apf::{Apf, ApfParams};
use rdcbf::kinematics::ur5e_on_holonomic_base;
use rdcbf::math::{Point3, Vector3};

const STEPS: usize = 400;

fn bench_scenario(c: &mut Criterion, rec: &Recording) {
    let steps = &rec.steps;
    let (lo, hi) = (rec.limits.velocity_lo, rec.limits.velocity_hi);
    let mut apf =
        Apf::new(ur5e_on_holonomic_base(), lo, hi, ApfParams::default()).expect("valid APF");
    apf.set_obstacles(&steps[0].obstacles)
        .expect("sphere cover");
    let moves: Vec<(Vec<Point3>, Vec<Vector3>)> = steps
        .iter()
        .map(|s| {
            let p = s.obstacles.iter().map(|o| o.position()).collect();
            let v = s.obstacles.iter().map(|o| o.velocity).collect();
            (p, v)
        })
        .collect();
    let mut active = 0;
    for (s, (p, v)) in steps.iter().zip(&moves) {
        apf.update_obstacles(p, v).expect("update");
        active += apf.command(&s.q, &s.u_nom).expect("apf").1.n_active;
    }
    eprintln!(
        "{}: {} obstacles in {} spheres, {} capsules, active pairs mean {:.1}",
        rec.scenario.name,
        apf.n_obstacles(),
        apf.spheres().len(),
        apf.model().n_capsules(),
        active as f64 / steps.len() as f64
    );

    let mut group = c.benchmark_group(rec.scenario.name);
    let mut k = 0;
    group.bench_function("apf_command", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let (s, (p, v)) = (&steps[k], &moves[k]);
            apf.update_obstacles(black_box(p), v).expect("update");
            black_box(apf.command(black_box(&s.q), &s.u_nom).expect("apf"))
        })
    });

    let mut stepper = filter(rec.limits, rec.params);
    group.bench_function("filter_step", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let s = &steps[k];
            black_box(
                stepper
                    .step(black_box(&s.q), &s.qdot, &s.u_nom, &s.obstacles, s.dt)
                    .expect("step"),
            )
        })
    });
    group.finish();
}

fn bench(c: &mut Criterion) {
    bench_scenario(c, &record(scenario_a(), STEPS));
    bench_scenario(c, &record(scenario_b(), STEPS));
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(50);
    targets = bench
}
criterion_main!(benches);
