//! The filter step by stage, on states logged from closed-loop runs of scenario A (4 obstacles)
//! and scenario B (22 obstacles, cuboids through their bounding box and plates). Each iteration
//! takes the next logged state (cycling through `STEPS`), so warm starts see the step-to-step
//! changes of a real control loop.
//!
//! - `fk`: forward kinematics at the logged `q` (what `build_constraints` does first);
//! - `fk_distances`: FK plus every closest-point query the filter makes (the bounding-sphere
//!   cull, the (capsule, obstacle) queries that pass it, the self-collision segment pairs);
//! - `build_constraints`: `Filter::build_constraints` (FK + distances + barrier terms: the
//!   barrier-term cost is its difference to `fk_distances`);
//! - `qp_warm`: `QpSolver::solve` on the logged constraints, warm-started from the previous one;
//! - `clarabel`: `ClarabelQp::solve` on the same QPs;
//! - `step`: `Filter::step` (observer, constraints, QP, backup check, report) with the default
//!   parameters (the feasibility-preserving shield, `feasibility = backup`);
//! - `step_along`: the same with `eps_v_along` (the velocity error on the measured velocity's
//!   line, what the Python shield sets for the env's measurement model), in the same run;
//! - `step_paper`: the same with the paper's filter (`feasibility = none`), in the same run;
//! - `step_short`: the same with the default of before 2026-12-17 (`backup_horizon = 0.6`,
//!   `backup_stop_share = 0`, `backup_band_share = 1`, no doglegs, the raw disturbance
//!   estimate), in the same run.
//!
//! Groups: `scenario_a`, `scenario_b` (default activation distance 0.5 m) and
//! `scenario_b_wide` (the same run with pairs activated up to 2 m: about 150 rows, the size of
//! the paper's scenario B QP).
//!
//! Group `traps`: one step from rest into each of 64 drawn traps (a row of posts closing in
//! faster than an escape verifiably outruns, a sphere crossing from one side; the filter tests'
//! `drawn_trap`), the filter reset before each: `step` with the default parameters and
//! `step_no_dogleg` without doglegs. Most of these steps verify no straight escape, so this is
//! the cost of the gatekeeper's search when it finds none (the dogleg search, then the graded
//! and the unverified ranking), which the scenario groups never reach.
//!
//! Group `env_log`, when `RDCBF_SHIELD_LOG` names a log of `python -m training.shield_log`: the
//! states the Python shield met in the MuJoCo env, replayed with the filter it built (robot from
//! the MJCF, its limits and parameters), in the order logged. `update_step` is the shield's path
//! (every obstacle moved to its measured position and velocity, as `Filter.update_obstacles`
//! does, then `Filter::step`), the work the shield times from Python; `step` is the core step
//! alone. The filter is reset at each logged episode's start, as the shield does.
//!
//! Times are the benchmark thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), not wall-clock
//! time: on a shared machine the wall clock also counts the time other processes hold the
//! core, while the thread's CPU time is what one core spends on the step. Set
//! `RDCBF_BENCH_WALL_CLOCK=1` to measure wall-clock time instead.
//!
//! Run with `cargo bench -p rdcbf --bench filter`.

#[path = "../tests/filter_support/mod.rs"]
mod filter_support;
#[path = "support/shield_log.rs"]
mod shield_log;
#[path = "support/thread_cpu.rs"]
mod thread_cpu;

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::measurement::Measurement;
use criterion::{criterion_main, Criterion};
use filter_support::{
    drawn_trap, filter, record, record_wide, scenario_a, scenario_b, start, Recording, Rng, DT,
};
use rdcbf::filter::{Filter, Limits};
use rdcbf::geometry::closest_points_segment_segment;
use rdcbf::kinematics::FkState;
use rdcbf::math::{Real, VectorN};
use rdcbf::obstacle::Obstacle;
use rdcbf::params::{Feasibility, FilterParams};
use rdcbf::qp::{ClarabelQp, ClarabelSettings, QpSettings, QpSolver};

const STEPS: usize = 400;

/// Every closest-point query `Filter::build_constraints` makes, with the same bounding-sphere
/// cull (kept in step with `filter.rs`; the bench checks the counts agree). Returns the number
/// of evaluated obstacle pairs and a sum of the squared distances (so nothing is optimised out).
fn distances(f: &Filter, fk: &FkState, obstacles: &[Obstacle]) -> (usize, Real) {
    let p = f.params();
    let horizon = if p.variant.dynamic() { p.horizon } else { 0.0 };
    let capsules = f.model().capsules();
    let segments = fk.capsule_segments();
    let (mut n, mut sum) = (0, 0.0);
    for obs in obstacles {
        // The filter's cull and distances: one sphere around the obstacle at its measured and
        // its predicted position, the barrier at the nearer of the two.
        let offset = obs.velocity * horizon;
        let (centre, radius) = obs.bounding_sphere();
        let (centre, radius) = (centre + offset * 0.5, radius + 0.5 * offset.norm());
        let dh_dp_scale = p.margin + obs.safe_distance;
        for (i, cap) in capsules.iter().enumerate() {
            let [a0, a1] = segments[i];
            let reach = 0.5 * (a1 - a0).norm() + cap.radius + dh_dp_scale;
            let gap = (nalgebra::center(&a0, &a1) - centre).norm() - reach - radius;
            if gap > p.activation_distance {
                continue;
            }
            n += 1;
            let now = obs
                .closest_to_segment(&a0, &a1, &nalgebra::Vector3::zeros())
                .d2;
            let ahead = obs.closest_to_segment(&a0, &a1, &offset).d2;
            sum += now.min(ahead);
        }
    }
    if p.self_collision {
        for &(i, j) in f.self_pairs() {
            let ([a0, a1], [b0, b1]) = (segments[i], segments[j]);
            sum += closest_points_segment_segment(&a0, &a1, &b0, &b1).d2;
        }
    }
    (n, sum)
}

fn bench_scenario<M: Measurement>(c: &mut Criterion<M>, rec: &Recording) {
    eprintln!("{}", filter_support::describe(rec));
    let steps = &rec.steps;
    let mut group = c.benchmark_group(rec.scenario.name);

    // A filter that has run through the log: its observer estimate is a realistic one.
    let mut f = filter(rec.limits, rec.params);
    for s in steps {
        f.step(&s.q, &s.qdot, &s.u_nom, &s.obstacles, s.dt)
            .expect("step");
    }
    let model = f.model().clone();
    let mut fk = FkState::new(&model);
    for s in steps {
        model.forward(&s.q, &mut fk).expect("fk");
        let (n, _) = distances(&f, &fk, &s.obstacles);
        assert_eq!(n, s.report.n_evaluated, "the bench's cull is the filter's");
    }

    let mut k = 0;
    group.bench_function("fk", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            model.forward(black_box(&steps[k].q), &mut fk).expect("fk");
            black_box(fk.capsule_segments()[0]);
        })
    });

    group.bench_function("fk_distances", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let s = &steps[k];
            model.forward(black_box(&s.q), &mut fk).expect("fk");
            black_box(distances(&f, &fk, black_box(&s.obstacles)))
        })
    });

    group.bench_function("build_constraints", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let s = &steps[k];
            black_box(
                f.build_constraints(black_box(&s.q), &s.qdot, &s.obstacles)
                    .expect("build"),
            )
        })
    });

    let (lo, hi) = (rec.limits.velocity_lo, rec.limits.velocity_hi);
    let capacity = steps.iter().map(|s| s.constraints.len()).max().unwrap_or(0);
    let mut solver = QpSolver::with_capacity(capacity, QpSettings::default()).expect("solver");
    group.bench_function("qp_warm", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let s = &steps[k];
            black_box(
                solver
                    .solve(&s.u_nom, black_box(&s.constraints), &lo, &hi)
                    .expect("qp"),
            )
        })
    });

    let mut clarabel = ClarabelQp::new(ClarabelSettings::default());
    group.bench_function("clarabel", |b| {
        b.iter(|| {
            k = (k + 1) % STEPS;
            let s = &steps[k];
            black_box(clarabel.solve(&s.u_nom, black_box(&s.constraints), &lo, &hi))
        })
    });

    let paper = FilterParams {
        feasibility: Feasibility::None,
        ..rec.params
    };
    // The default of before 2026-12-17 (README): a 0.6 s look-ahead, straight escapes only,
    // which may use the margin band of structures, and the raw disturbance estimate.
    let short = FilterParams {
        backup_horizon: 0.6,
        backup_stop_share: 0.0,
        backup_band_share: 1.0,
        backup_dogleg: false,
        clamp_estimate: false,
        ..rec.params
    };
    // The Python shield's default for the env's measurement model (`uncertainty_bounds`):
    // the velocity error on the measured velocity's line.
    let along = FilterParams {
        eps_v_along: true,
        ..rec.params
    };
    for (name, params) in [
        ("step", rec.params),
        ("step_along", along),
        ("step_paper", paper),
        ("step_short", short),
    ] {
        let mut stepper = filter(rec.limits, params);
        group.bench_function(name, |b| {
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
    }
    group.finish();
}

/// The `env_log` group (module docs): the logged env states through the shield's path.
fn bench_log<M: Measurement>(c: &mut Criterion<M>, log: &shield_log::ShieldLog) {
    let order: Vec<(usize, usize)> = log
        .episodes
        .iter()
        .enumerate()
        .flat_map(|(e, ep)| (0..ep.steps.len()).map(move |s| (e, s)))
        .collect();
    assert!(!order.is_empty(), "the shield log has no steps");
    let fresh = || {
        let f = &log.filter;
        Filter::with_self_pairs(
            f.model().clone(),
            *f.limits(),
            *f.params(),
            f.self_pairs().to_vec(),
        )
        .expect("the log's filter")
    };
    // The obstacles of each step, moved once here for `step` alone. Each is moved from where
    // it was the step before, as the binding's `update_obstacles` moves its stored ones: moving
    // every step from the episode's first position instead rounds the shapes' corners
    // differently in the last bits, and a near-degenerate QP turns that into a different answer.
    let mut moved: Vec<Vec<Obstacle>> = Vec::with_capacity(order.len());
    for &(e, s) in &order {
        let (ep, st) = (&log.episodes[e], &log.episodes[e].steps[s]);
        let previous = if s == 0 {
            &ep.obstacles
        } else {
            moved.last().expect("the step before")
        };
        let now = previous
            .iter()
            .zip(st.positions.iter().zip(&st.velocities))
            .map(|(o, (p, v))| o.moved_to(p, v).expect("a finite logged state"))
            .collect();
        moved.push(now);
    }
    let mut rows = Vec::with_capacity(order.len());
    let mut f = fresh();
    for (k, &(e, s)) in order.iter().enumerate() {
        if s == 0 {
            f.reset();
        }
        let st = &log.episodes[e].steps[s];
        let (u, report) = f
            .step(&st.q, &st.qdot, &st.u_nom, &moved[k], st.dt)
            .expect("step");
        // The replay is the logged run: the same filter on the same inputs answers the same.
        let gap = (u - st.u_safe).amax();
        assert!(
            gap < 1e-9,
            "env_log: step {k} answers {gap:e} away from the logged command (reader or filter \
             configuration differs from the shield's)"
        );
        rows.push(report.n_constraints);
    }
    rows.sort_unstable();
    eprintln!(
        "env_log: {} ({} episodes, {} steps, {} obstacles), QP rows p50 {} (max {}); the shield \
         step from Python in the logged run: p50 {:.1} us, mean {:.1} us; replay answers the \
         logged commands",
        log.env_id,
        log.episodes.len(),
        order.len(),
        log.episodes[0].obstacles.len(),
        rows[rows.len() / 2],
        rows[rows.len() - 1],
        log.python_us_p50,
        log.python_us_mean
    );

    let mut group = c.benchmark_group("env_log");
    let mut f = fresh();
    let mut work: Vec<Obstacle> = Vec::new();
    let mut k = order.len() - 1;
    group.bench_function("update_step", |b| {
        b.iter(|| {
            k = (k + 1) % order.len();
            let (e, s) = order[k];
            let (ep, st) = (&log.episodes[e], &log.episodes[e].steps[s]);
            if s == 0 {
                f.reset();
                work.clear();
                work.extend_from_slice(&ep.obstacles);
            }
            for (o, (p, v)) in work.iter_mut().zip(st.positions.iter().zip(&st.velocities)) {
                *o = o.moved_to(p, v).expect("a finite logged state");
            }
            black_box(
                f.step(black_box(&st.q), &st.qdot, &st.u_nom, &work, st.dt)
                    .expect("step"),
            )
        })
    });
    let mut f = fresh();
    let mut k = order.len() - 1;
    group.bench_function("step", |b| {
        b.iter(|| {
            k = (k + 1) % order.len();
            let (e, s) = order[k];
            if s == 0 {
                f.reset();
            }
            let st = &log.episodes[e].steps[s];
            black_box(
                f.step(black_box(&st.q), &st.qdot, &st.u_nom, &moved[k], st.dt)
                    .expect("step"),
            )
        })
    });
    group.finish();
}

/// How many drawn traps the `traps` group cycles through.
const TRAPS: usize = 64;

/// The `traps` group (module docs): one step from rest into each of the drawn traps of the
/// filter tests, the filter reset before each, with and without doglegs.
fn bench_traps<M: Measurement>(c: &mut Criterion<M>) {
    let mut rng = Rng::new(41);
    let traps: Vec<Vec<Obstacle>> = (0..TRAPS).map(|_| drawn_trap(&mut rng)).collect();
    let limits = Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0));
    let (q, qdot) = (start(), VectorN::zeros());
    let mut u_nom = VectorN::zeros();
    u_nom[0] = 0.5;
    let mut group = c.benchmark_group("traps");
    let without = FilterParams {
        backup_dogleg: false,
        ..FilterParams::default()
    };
    for (name, params) in [
        ("step", FilterParams::default()),
        ("step_no_dogleg", without),
    ] {
        let mut f = filter(limits, params);
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % TRAPS;
                f.reset();
                black_box(
                    f.step(black_box(&q), &qdot, &u_nom, &traps[k], DT)
                        .expect("step"),
                )
            })
        });
    }
    group.finish();
}

fn bench<M: Measurement>(c: &mut Criterion<M>) {
    bench_scenario(c, &record(scenario_a(), STEPS));
    bench_scenario(c, &record(scenario_b(), STEPS));
    // Pairs activated up to 2 m away: the paper's "more than 150 constraints".
    bench_scenario(c, &record_wide(STEPS));
    bench_traps(c);
    match std::env::var_os("RDCBF_SHIELD_LOG") {
        Some(path) => bench_log(c, &shield_log::load(Path::new(&path))),
        None => eprintln!(
            "env_log: skipped (set RDCBF_SHIELD_LOG to a log of `python -m training.shield_log`)"
        ),
    }
}

fn configured<M: Measurement>(c: Criterion<M>) -> Criterion<M> {
    c.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(50)
        .configure_from_args()
}

fn benches() {
    if std::env::var_os("RDCBF_BENCH_WALL_CLOCK").is_some() {
        bench(&mut configured(Criterion::default()));
    } else {
        bench(&mut configured(
            Criterion::default().with_measurement(thread_cpu::ThreadCpuTime),
        ));
    }
}

criterion_main!(benches);
