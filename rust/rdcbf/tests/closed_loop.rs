//! Closed-loop safety of the filter on `xdot = u + d` with moving obstacles, in pure Rust.
//!
//! The robot is the bundled UR5e on a holonomic base. A nominal P-controller drives the base to
//! a goal and the arm to a posture; the filter corrects it. The truth (obstacle motion, the
//! disturbance) is simulated exactly; the filter sees only 60% of each obstacle's velocity and
//! nothing of the disturbance but its bounds. Safety is measured here, independently of the
//! filter, as `h = D(link, obstacle) - (r_link + r_obstacle + margin)^2` at the true state after
//! every control period.
//!
//! The numbers are printed with `--nocapture`; the run count is `RDCBF_CLOSED_LOOP_RUNS`
//! (default 100 per layout and variant).

use std::f64::consts::FRAC_1_SQRT_2;

use rdcbf::filter::{BackupUse, Filter, Limits};
use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState, RobotModel};
use rdcbf::math::{Point3, Real, Vector3, VectorN};
use rdcbf::obstacle::Obstacle;
use rdcbf::params::{Feasibility, FilterParams, Variant};
use rdcbf::qp::QpOutcome;

mod filter_support;
// The control period, the paper's disturbance, the 60 % velocity information, the arm's home
// posture and the nominal P-controller are those of the shared scenarios; this test draws its
// own layouts and disturbance phases.
use filter_support::{nominal, AMPLITUDE, DT, FREQUENCY, HOME, VELOCITY_SCALE};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> Real {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as Real / (1u64 << 53) as Real
    }
    fn range(&mut self, lo: Real, hi: Real) -> Real {
        lo + (hi - lo) * self.next()
    }
}

fn runs() -> usize {
    std::env::var("RDCBF_CLOSED_LOOP_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100)
}

/// The paper's trigonometric disturbance with random phases.
struct Disturbance {
    phase: [Real; 8],
}

impl Disturbance {
    fn at(&self, t: Real) -> VectorN {
        VectorN::from_fn(|i, _| {
            AMPLITUDE[i] * (2.0 * std::f64::consts::PI * FREQUENCY[i] * t + self.phase[i]).sin()
        })
    }
    /// The exact integral over [t0, t1].
    fn integral(&self, t0: Real, t1: Real) -> VectorN {
        VectorN::from_fn(|i, _| {
            let w = 2.0 * std::f64::consts::PI * FREQUENCY[i];
            -AMPLITUDE[i] / w * ((w * t1 + self.phase[i]).cos() - (w * t0 + self.phase[i]).cos())
        })
    }
    /// `(omega0, omega1)`: bounds on |d| and |d'|.
    fn bounds() -> (Real, Real) {
        let w0: Real = AMPLITUDE.iter().map(|a| a * a).sum::<Real>().sqrt();
        let w1: Real = AMPLITUDE
            .iter()
            .zip(FREQUENCY)
            .map(|(a, f)| (a * 2.0 * std::f64::consts::PI * f).powi(2))
            .sum::<Real>()
            .sqrt();
        (w0 * 1.01, w1 * 1.01)
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Sphere(Real),
    /// Vertical capsule: half height, radius.
    Capsule(Real, Real),
}

#[derive(Clone, Copy)]
struct Mover {
    kind: Kind,
    position: Point3,
    velocity: Vector3,
    /// An oscillation instead of a straight line: `centre + amplitude sin(omega t + phase)`.
    swing: Option<Swing>,
}

#[derive(Clone, Copy)]
struct Swing {
    centre: Point3,
    amplitude: Vector3,
    omega: Real,
    phase: Real,
}

impl Swing {
    fn at(&self, t: Real) -> (Point3, Vector3) {
        let arg = self.omega * t + self.phase;
        (
            self.centre + self.amplitude * arg.sin(),
            self.amplitude * (self.omega * arg.cos()),
        )
    }

    /// The largest acceleration of the motion, `|A| omega²`: what the shield is told.
    fn accel_bound(&self) -> Real {
        self.amplitude.norm() * self.omega * self.omega
    }
}

impl Mover {
    fn obstacle(&self, velocity: Vector3) -> Obstacle {
        let accel = self.swing.map_or(0.0, |s| s.accel_bound());
        let o = match self.kind {
            Kind::Sphere(r) => Obstacle::sphere(self.position, r, velocity).unwrap(),
            Kind::Capsule(h, r) => Obstacle::capsule(
                self.position - Vector3::z() * h,
                self.position + Vector3::z() * h,
                r,
                velocity,
            )
            .unwrap(),
        };
        o.with_accel_bound(accel).unwrap()
    }
}

/// One control period of the movers: straight on, bouncing off the arena's walls.
fn advance(movers: &mut [Mover], arena: [Real; 4], t: Real) {
    for m in movers.iter_mut() {
        if let Some(swing) = m.swing {
            (m.position, m.velocity) = swing.at(t);
            continue;
        }
        m.position += m.velocity * DT;
        if m.position.x < arena[0] || m.position.x > arena[1] {
            m.velocity.x = -m.velocity.x;
        }
        if m.position.y < arena[2] || m.position.y > arena[3] {
            m.velocity.y = -m.velocity.y;
        }
    }
}

struct Layout {
    movers: Vec<Mover>,
    goal: [Real; 2],
    /// Obstacles bounce inside this box (x_min, x_max, y_min, y_max).
    arena: [Real; 4],
}

/// Two spheres and two capsules approaching the robot on its way from (0, 0) to (0, 2): a
/// sphere head-on at arm height, one coming in diagonally, and two capsules crossing the path
/// from either side at different times (every start jittered by the seed).
fn scenario_a(rng: &mut Rng, speed: Real) -> Layout {
    let mut jitter = |p: [Real; 3]| {
        Point3::new(
            p[0] + rng.range(-0.1, 0.1),
            p[1] + rng.range(-0.1, 0.1),
            p[2],
        )
    };
    let specs = [
        (Kind::Sphere(0.15), [0.0, 3.2, 0.9], [0.0, -1.0]),
        (
            Kind::Sphere(0.12),
            [1.8, 2.6, 0.5],
            [-FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
        ),
        (Kind::Capsule(0.5, 0.1), [-2.2, 1.0, 0.5], [1.0, 0.0]),
        (Kind::Capsule(0.5, 0.12), [2.6, 1.7, 0.5], [-1.0, 0.0]),
    ];
    let movers = specs
        .iter()
        .map(|&(kind, p, dir)| Mover {
            kind,
            position: jitter(p),
            velocity: Vector3::new(dir[0], dir[1], 0.0) * speed,
            swing: None,
        })
        .collect();
    Layout {
        movers,
        goal: [0.0, 2.0],
        arena: [-3.0, 3.0, -3.0, 5.0],
    }
}

/// 22 obstacles between the start and a goal 8 m ahead, in five lanes 1.4 m apart: 12 static
/// spheres and capsules at random places in the lanes and 10 (two per lane) that cross the path
/// sideways at random speeds, bouncing off the arena's side walls. Between the lanes there is
/// room for the robot to wait, so a safe strategy always exists.
fn clutter(rng: &mut Rng) -> Layout {
    let random_kind = |rng: &mut Rng| {
        if rng.next() < 0.5 {
            let r = rng.range(0.06, 0.14);
            (Kind::Sphere(r), rng.range(0.3, 1.3))
        } else {
            let h = rng.range(0.2, 0.4);
            (
                Kind::Capsule(h, rng.range(0.05, 0.1)),
                h + rng.range(0.0, 0.6),
            )
        }
    };
    let lane_y = |lane: usize| 1.5 + 1.4 * lane as Real;
    let mut movers = Vec::new();
    for k in 0..12 {
        let (kind, z) = random_kind(rng);
        let (x, y) = (rng.range(-2.5, 2.5), lane_y(k % 5) + rng.range(-0.1, 0.1));
        movers.push(Mover {
            kind,
            position: Point3::new(x, y, z),
            velocity: Vector3::zeros(),
            swing: None,
        });
    }
    for k in 0..10 {
        let (kind, z) = random_kind(rng);
        let x = rng.range(-2.5, 2.5);
        let speed = rng.range(0.1, 0.3) * if k % 2 == 0 { -1.0 } else { 1.0 };
        movers.push(Mover {
            kind,
            position: Point3::new(x, lane_y(k / 2), z),
            velocity: Vector3::new(speed, 0.0, 0.0),
            swing: None,
        });
    }
    Layout {
        movers,
        goal: [0.0, 8.0],
        arena: [-2.5, 2.5, -10.0, 20.0],
    }
}

/// The robot's reach from the base at the home posture plus a clearance (m): no obstacle starts
/// closer to the start than this (plus one second of its own motion), as in the Python
/// generator's rules (`safe_env.generator`).
const START_CLEAR: Real = 0.45 + 0.3;

/// Layouts drawn like `safe_env.generator`'s families, at its "hard" speeds (up to 0.8 m/s,
/// below the base's 1 m/s): crossing traffic, head-on, converging pairs (pincer), overtaking
/// (slow obstacles ahead, faster ones from behind) and traffic through static pillars. Each
/// mover is timed to meet the straight start-goal line when a robot at 0.5-1 m/s would be
/// there; obstacles move in straight lines (the arena is wide, nothing bounces).
fn generated(rng: &mut Rng) -> Layout {
    let goal_dist = rng.range(3.0, 6.0);
    let heading = rng.range(0.0, std::f64::consts::TAU);
    let along = Vector3::new(heading.cos(), heading.sin(), 0.0);
    let side = Vector3::new(-along.y, along.x, 0.0);
    let family = (rng.next() * 5.0) as usize;
    let count = 3 + (rng.next() * 4.0) as usize;
    let mut movers = Vec::new();
    let random_kind = |rng: &mut Rng| {
        if rng.next() < 0.5 {
            (Kind::Sphere(rng.range(0.1, 0.2)), rng.range(0.4, 1.2))
        } else {
            let h = rng.range(0.3, 0.6);
            (Kind::Capsule(h, rng.range(0.08, 0.14)), h)
        }
    };
    if family == 4 {
        // Static pillars beside the path.
        for _ in 0..4 {
            let s = rng.range(1.0, goal_dist - 0.5);
            let off = rng.range(0.7, 1.5) * if rng.next() < 0.5 { -1.0 } else { 1.0 };
            let p = Point3::origin() + along * s + side * off;
            movers.push(Mover {
                kind: Kind::Capsule(0.7, 0.1),
                position: Point3::new(p.x, p.y, 0.7),
                velocity: Vector3::zeros(),
                swing: None,
            });
        }
    }
    for k in 0..count {
        let (kind, z) = random_kind(rng);
        let speed = rng.range(0.3, 0.8);
        let s_meet = rng.range(1.0, goal_dist);
        let robot_speed = rng.range(0.5, 1.0);
        let t_meet = s_meet / robot_speed + rng.range(-0.6, 0.6);
        let meet = Point3::origin() + along * s_meet + side * rng.range(-0.2, 0.2);
        let dir = match family {
            // Crossing: from either side, at an angle.
            0 | 4 => {
                let a = rng.range(-0.4, 0.4);
                let sgn = if k % 2 == 0 { 1.0 } else { -1.0 };
                (side * sgn * a.cos() + along * a.sin()).normalize()
            }
            // Head-on: toward the start along the path.
            1 => (-along + side * rng.range(-0.3, 0.3)).normalize(),
            // Pincer: pairs converging from both sides.
            2 => {
                let sgn = if k % 2 == 0 { 1.0 } else { -1.0 };
                (side * sgn + along * rng.range(-0.3, 0.3)).normalize()
            }
            // Overtaking: along the path, slow ones ahead and fast ones from behind.
            _ => along,
        };
        let speed = if family == 3 && k % 2 == 0 {
            speed * 0.5
        } else {
            speed
        };
        let mut start = meet - dir * (speed * t_meet);
        // Nothing within reach at the start, nor within one second of its own motion.
        let clear = START_CLEAR + speed;
        let mut flat = Vector3::new(start.x, start.y, 0.0);
        if flat.norm() < clear {
            flat = flat.try_normalize(1e-9).unwrap_or(side) * clear;
            start = Point3::new(flat.x, flat.y, start.z);
        }
        movers.push(Mover {
            kind,
            position: Point3::new(start.x, start.y, z),
            velocity: dir * speed,
            swing: None,
        });
    }
    open_layout(movers, along * goal_dist)
}

/// Three to five plates at arm height oscillating across the straight start-goal line
/// (spheres of radius 0.15-0.3 m at 0.7-1.1 m, amplitude 0.5-1.2 m, peak speed 0.5-0.9 m/s,
/// like the generator's hard oscillating-plate family), plus three crossers. Each
/// oscillation's velocity changes within the horizon, which the constant-velocity prediction
/// does not cover: the shield is told each one's acceleration bound `|A| omega²`.
fn oscillating(rng: &mut Rng) -> Layout {
    let goal_dist = rng.range(4.0, 6.0);
    let heading = rng.range(0.0, std::f64::consts::TAU);
    let along = Vector3::new(heading.cos(), heading.sin(), 0.0);
    let side = Vector3::new(-along.y, along.x, 0.0);
    let mut movers = Vec::new();
    let plates = 3 + (rng.next() * 3.0) as usize;
    for _ in 0..plates {
        let s = rng.range(1.5, goal_dist - 0.5);
        let amplitude = rng.range(0.5, 1.2);
        let omega = rng.range(0.5, 0.9) / amplitude;
        let centre = Point3::origin() + along * s + side * rng.range(-0.3, 0.3);
        let swing = Swing {
            centre: Point3::new(centre.x, centre.y, rng.range(0.7, 1.1)),
            amplitude: side * amplitude,
            omega,
            phase: rng.range(0.0, std::f64::consts::TAU),
        };
        let (position, velocity) = swing.at(0.0);
        movers.push(Mover {
            kind: Kind::Sphere(rng.range(0.15, 0.3)),
            position,
            velocity,
            swing: Some(swing),
        });
    }
    for k in 0..3 {
        let speed = rng.range(0.4, 0.8);
        let s_meet = rng.range(1.5, goal_dist);
        let t_meet = s_meet / rng.range(0.5, 1.0);
        let sgn = if k % 2 == 0 { 1.0 } else { -1.0 };
        let dir = side * sgn;
        let start = Point3::origin() + along * s_meet - dir * (speed * t_meet);
        let h = rng.range(0.3, 0.6);
        movers.push(Mover {
            kind: Kind::Capsule(h, rng.range(0.08, 0.14)),
            position: Point3::new(start.x, start.y, h),
            velocity: dir * speed,
            swing: None,
        });
    }
    open_layout(movers, along * goal_dist)
}

/// A layout in open space (an arena far wider than the run) with the goal at `goal`.
fn open_layout(movers: Vec<Mover>, goal: Vector3) -> Layout {
    Layout {
        movers,
        goal: [goal.x, goal.y],
        arena: [-50.0, 50.0, -50.0, 50.0],
    }
}

/// Independent safety measure: the smallest `h` over all (capsule, obstacle) pairs.
fn true_h_min(
    model: &RobotModel,
    fk: &mut FkState,
    q: &VectorN,
    movers: &[Mover],
    margin: Real,
) -> Real {
    model.forward(q, fk).unwrap();
    let mut h_min = Real::INFINITY;
    for (i, cap) in model.capsules().iter().enumerate() {
        let [a0, a1] = fk.capsule_segments()[i];
        for m in movers {
            let obs = m.obstacle(Vector3::zeros());
            let res = obs.closest_to_segment(&a0, &a1, &Vector3::zeros());
            let r = cap.radius + obs.radius() + margin;
            h_min = h_min.min(res.d2 - r * r);
        }
    }
    h_min
}

struct Outcome {
    h_min: Real,
    reached: bool,
    relaxed: usize,
    braking: usize,
}

fn run_with(base: FilterParams, layout: Layout, seed: u64, disturbed: bool) -> Outcome {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let model = ur5e_on_holonomic_base();
    let (w0, w1) = Disturbance::bounds();
    let params = FilterParams {
        omega0: if disturbed { w0 } else { 0.0 },
        omega1: if disturbed { w1 } else { 0.0 },
        ..base
    };
    let limits = Limits::velocity(
        VectorN::from_column_slice(&[-1.0, -1.0, -2.0, -2.0, -3.0, -3.0, -3.0, -3.0]),
        VectorN::from_column_slice(&[1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0]),
    );
    let mut filter = Filter::new(model.clone(), limits, params).unwrap();
    let mut fk = FkState::new(&model);
    let dist = Disturbance {
        phase: std::array::from_fn(|_| rng.range(0.0, 2.0 * std::f64::consts::PI)),
    };
    let mut q = VectorN::zeros();
    q.fixed_rows_mut::<6>(2).copy_from_slice(&HOME);
    let mut qdot = VectorN::zeros();
    let Layout {
        mut movers,
        goal,
        arena,
    } = layout;
    let mut out = Outcome {
        h_min: true_h_min(&model, &mut fk, &q, &movers, params.margin),
        reached: false,
        relaxed: 0,
        braking: 0,
    };
    let mut obstacles: Vec<Obstacle> = Vec::with_capacity(movers.len());
    let steps = (20.0 / DT) as usize;
    for k in 0..steps {
        let t = k as Real * DT;
        obstacles.clear();
        obstacles.extend(
            movers
                .iter()
                .map(|m| m.obstacle(m.velocity * VELOCITY_SCALE)),
        );
        let (u, report) = filter
            .step(&q, &qdot, &nominal(&q, goal), &obstacles, DT)
            .unwrap();
        assert!(u.iter().all(|v| v.is_finite()));
        match report.outcome {
            QpOutcome::Relaxed => out.relaxed += 1,
            QpOutcome::Braking => out.braking += 1,
            _ => {}
        }
        let d = if disturbed {
            dist.integral(t, t + DT)
        } else {
            VectorN::zeros()
        };
        q += u * DT + d;
        qdot = u + if disturbed {
            dist.at(t + DT)
        } else {
            VectorN::zeros()
        };
        advance(&mut movers, arena, t + DT);
        out.h_min = out
            .h_min
            .min(true_h_min(&model, &mut fk, &q, &movers, params.margin));
        if ((q[0] - goal[0]).powi(2) + (q[1] - goal[1]).powi(2)).sqrt() < 0.05 {
            out.reached = true;
            break;
        }
    }
    out
}

struct Summary {
    violations: usize,
    worst: Real,
    reached: usize,
    relaxed_steps: usize,
}

fn sweep(variant: Variant, layout: impl Fn(&mut Rng) -> Layout, disturbed: bool) -> Summary {
    sweep_with(variant, Feasibility::Backup, layout, disturbed)
}

fn sweep_with(
    variant: Variant,
    feasibility: Feasibility,
    layout: impl Fn(&mut Rng) -> Layout,
    disturbed: bool,
) -> Summary {
    let base = FilterParams {
        variant,
        feasibility,
        ..FilterParams::default()
    };
    sweep_params(base, layout, disturbed)
}

/// [`sweep_with`] for any parameters (their `omega0`, `omega1` set by `disturbed`).
fn sweep_params(
    base: FilterParams,
    layout: impl Fn(&mut Rng) -> Layout,
    disturbed: bool,
) -> Summary {
    let mut s = Summary {
        violations: 0,
        worst: Real::INFINITY,
        reached: 0,
        relaxed_steps: 0,
    };
    for seed in 0..runs() as u64 {
        let mut rng = Rng(seed * 7919 + 17);
        let o = run_with(base, layout(&mut rng), seed, disturbed);
        s.violations += usize::from(o.h_min < 0.0);
        s.worst = s.worst.min(o.h_min);
        s.reached += usize::from(o.reached);
        s.relaxed_steps += o.relaxed + o.braking;
    }
    s
}

fn report(name: &str, variant: Variant, s: &Summary) {
    println!(
        "{name:10} {:6}: runs with h < 0: {:3}/{}  worst h_min: {:+.4}  reached goal: {:3}  relaxed/braking steps: {}",
        variant.name(),
        s.violations,
        runs(),
        s.worst,
        s.reached,
        s.relaxed_steps
    );
}

#[test]
fn rdcbf_keeps_every_barrier_in_scenario_a_under_disturbance_and_wrong_velocities() {
    for variant in [
        Variant::Dcbf,
        Variant::R1cbf,
        Variant::R2cbf,
        Variant::Rdcbf,
    ] {
        let s = sweep(variant, |rng| scenario_a(rng, 0.4), true);
        report("scenario A", variant, &s);
        if variant == Variant::Rdcbf {
            assert_eq!(
                s.violations, 0,
                "rdcbf went below h = 0 (worst {})",
                s.worst
            );
            assert!(
                s.reached * 10 >= runs() * 9,
                "rdcbf reached the goal in {} runs",
                s.reached
            );
        }
    }
}

#[test]
fn rdcbf_keeps_every_barrier_in_a_22_obstacle_clutter() {
    for variant in [
        Variant::Dcbf,
        Variant::R1cbf,
        Variant::R2cbf,
        Variant::Rdcbf,
    ] {
        let s = sweep(variant, clutter, true);
        report("clutter", variant, &s);
        if variant == Variant::Rdcbf {
            assert_eq!(
                s.violations, 0,
                "rdcbf went below h = 0 (worst {})",
                s.worst
            );
        }
    }
}

#[test]
fn the_default_shield_keeps_every_barrier_in_generated_layouts() {
    // The feasibility-preserving default (FilterParams::default(), feasibility = backup) must
    // keep h >= 0 in every run; the paper's rdcbf is reported beside it.
    let s = sweep_with(Variant::Rdcbf, Feasibility::Backup, generated, true);
    report("generated", Variant::Rdcbf, &s);
    let paper = sweep_with(Variant::Rdcbf, Feasibility::None, generated, true);
    report("gen/paper", Variant::Rdcbf, &paper);
    assert_eq!(
        s.violations, 0,
        "the default shield went below h = 0 (worst {})",
        s.worst
    );
}

#[test]
fn the_default_shield_keeps_every_barrier_among_oscillating_plates() {
    // With each plate's acceleration bound (the default, `backup_accel_scale` 1) the default
    // must keep h >= 0 in every run; the check without the bounds is reported beside it.
    let s = sweep_with(Variant::Rdcbf, Feasibility::Backup, oscillating, true);
    report("oscillate", Variant::Rdcbf, &s);
    let blind = sweep_params(
        FilterParams {
            backup_accel_scale: 0.0,
            ..FilterParams::default()
        },
        oscillating,
        true,
    );
    report("osc/no a", Variant::Rdcbf, &blind);
    assert_eq!(
        s.violations, 0,
        "the default shield went below h = 0 among oscillating plates (worst {})",
        s.worst
    );
}

#[test]
fn without_a_filter_scenario_a_collides() {
    // The layout is not trivial: driving straight to the goal hits an obstacle in most runs.
    let model = ur5e_on_holonomic_base();
    let mut fk = FkState::new(&model);
    let mut hits = 0;
    for seed in 0..20u64 {
        let mut rng = Rng(seed * 7919 + 17);
        let Layout {
            mut movers, goal, ..
        } = scenario_a(&mut rng, 0.4);
        let mut q = VectorN::zeros();
        q.fixed_rows_mut::<6>(2).copy_from_slice(&HOME);
        let mut worst = Real::INFINITY;
        for _ in 0..500 {
            q += nominal(&q, goal) * DT;
            for m in movers.iter_mut() {
                m.position += m.velocity * DT;
            }
            worst = worst.min(true_h_min(&model, &mut fk, &q, &movers, 0.0));
        }
        hits += usize::from(worst < 0.0);
    }
    println!("scenario A without a filter: {hits}/20 runs collide");
    assert!(hits >= 15, "only {hits}/20 unfiltered runs collide");
}

/// A trap no escape gets out of: ten capsules on a ring of radius 1.6 m around the robot, all
/// closing in on it at 0.4-0.6 m/s (so that unverified steps happen).
fn ring(rng: &mut Rng) -> Layout {
    let movers = (0..10)
        .map(|k| {
            let angle = std::f64::consts::TAU * (k as Real + rng.range(-0.2, 0.2)) / 10.0;
            let (c, s) = (angle.cos(), angle.sin());
            Mover {
                kind: Kind::Capsule(0.6, 0.12),
                position: Point3::new(1.6 * c, 1.6 * s, 0.6),
                velocity: Vector3::new(-c, -s, 0.0) * rng.range(0.4, 0.6),
                swing: None,
            }
        })
        .collect();
    Layout {
        movers,
        goal: [0.0, 3.0],
        arena: [-5.0, 5.0, -5.0, 5.0],
    }
}

/// `Filter::explain_escapes`, called before every step of closed loops in the clutter, agrees
/// with what the gatekeeper then did: when its search from now found nothing (an unverified
/// step) no escape but the committed slot verifies in the explanation, and when the
/// explanation has one the step is not unverified. Explaining changes nothing: a twin filter
/// that is never asked gives the same commands to the bit.
#[test]
fn explain_escapes_agrees_with_the_gatekeeper_and_changes_nothing() {
    let model = ur5e_on_holonomic_base();
    let params = FilterParams::default();
    let limits = Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0));
    let (mut unverified, mut explained_verified) = (0, 0);
    for seed in 0..12u64 {
        let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        let Layout {
            mut movers,
            goal,
            arena,
        } = match seed % 3 {
            0 => clutter(&mut rng),
            1 => generated(&mut rng),
            _ => ring(&mut rng),
        };
        let mut asked = Filter::new(model.clone(), limits, params).unwrap();
        let mut twin = Filter::new(model.clone(), limits, params).unwrap();
        let mut q = VectorN::zeros();
        q.fixed_rows_mut::<6>(2).copy_from_slice(&HOME);
        let mut qdot = VectorN::zeros();
        for k in 0..400 {
            let t = k as Real * DT;
            let obstacles: Vec<Obstacle> = movers
                .iter()
                .map(|m| m.obstacle(m.velocity * VELOCITY_SCALE))
                .collect();
            let u_nom = nominal(&q, goal);
            let escapes = asked.explain_escapes(&q, &u_nom, &obstacles, DT).unwrap();
            assert!(!escapes.is_empty());
            for e in &escapes {
                let alone_fails = e.blocker.is_some();
                assert!(!(e.verdict.verified && alone_fails), "{e:?}");
            }
            let (u, report) = asked.step(&q, &qdot, &u_nom, &obstacles, DT).unwrap();
            let (u_twin, report_twin) = twin.step(&q, &qdot, &u_nom, &obstacles, DT).unwrap();
            assert_eq!(u, u_twin);
            assert_eq!(report.backup, report_twin.backup);
            let skip = usize::from(escapes[0].committed);
            let any_from_now = escapes[skip..].iter().any(|e| e.verdict.verified);
            if matches!(
                report.backup,
                BackupUse::EscapeUnverified | BackupUse::QpUnverified
            ) {
                unverified += 1;
                assert!(!any_from_now, "the search from now found none: {escapes:?}");
            }
            explained_verified += usize::from(any_from_now);
            q += u * DT;
            qdot = u;
            advance(&mut movers, arena, t + DT);
        }
    }
    // Both branches were exercised.
    assert!(
        unverified > 0 && explained_verified > 0,
        "{unverified} {explained_verified}"
    );
}
