//! Shared by the `filter_*` tests and the `filter` bench: the two benchmark problems (scenario A
//! and B of the environment's YAML files, rebuilt here as obstacle lists), realistic limits and
//! parameters, and a closed-loop recorder that drives the robot through a scenario with the
//! filter in the loop and logs every step (inputs, the constraints built, the report), so that
//! benchmarks and tests replay realistic states with realistic warm starts.
#![allow(dead_code)]

use std::f64::consts::{FRAC_PI_2, PI};

use rdcbf::filter::{Filter, Limits, Report};
use rdcbf::kinematics::ur5e_on_holonomic_base;
use rdcbf::math::{Matrix3, Point3, Real, UnitQuaternion, Vector3, VectorN, NDOF};
use rdcbf::obstacle::{CuboidModel, Obstacle};
use rdcbf::params::FilterParams;
use rdcbf::qp::{Constraints, QpOutcome};

/// The control period of both scenarios (s).
pub const DT: Real = 0.02;
/// The filter is told this fraction of each obstacle's true velocity (scenario B's YAML).
pub const VELOCITY_SCALE: Real = 0.6;
/// The arm's posture for driving (folded, gripper forward).
pub const HOME: [Real; 6] = [0.0, -2.4, 2.3, -1.5, -FRAC_PI_2, 0.0];
/// The paper's trigonometric disturbance (scenario B): amplitudes and frequencies per dof.
pub const AMPLITUDE: [Real; NDOF] = [0.15, 0.20, 0.5, 0.5, 0.15, 0.35, 0.25, 0.45];
/// Frequencies (Hz) of the disturbance.
pub const FREQUENCY: [Real; NDOF] = [0.5, 0.4, 0.6, 0.5, 0.7, 0.6, 0.8, 0.9];

#[path = "../common/mod.rs"]
mod common;

#[allow(unused_imports)]
pub use common::Rng;

/// The velocity bounds of the closed-loop tests, the UR5e's joint ranges (elbow +-pi, the rest
/// +-2 pi) and a workspace box for the base.
pub fn limits(workspace: [Real; 4]) -> Limits {
    let mut limits = Limits::velocity(
        VectorN::from_column_slice(&[-1.0, -1.0, -2.0, -2.0, -3.0, -3.0, -3.0, -3.0]),
        VectorN::from_column_slice(&[1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0]),
    );
    for k in 2..NDOF {
        let r = if k == 4 { PI } else { 2.0 * PI };
        limits.position[k] = Some((-r, r));
    }
    limits.workspace = Some(workspace);
    limits
}

/// `(omega0, omega1)`: bounds on `|d|` and `|d'|` of [`disturbance`], with 1% headroom.
pub fn disturbance_bounds() -> (Real, Real) {
    let w0: Real = AMPLITUDE.iter().map(|a| a * a).sum::<Real>().sqrt();
    let w1: Real = AMPLITUDE
        .iter()
        .zip(FREQUENCY)
        .map(|(a, f)| (a * 2.0 * PI * f).powi(2))
        .sum::<Real>()
        .sqrt();
    (w0 * 1.01, w1 * 1.01)
}

/// The default parameters with the disturbance bounds of [`disturbance_bounds`].
pub fn params() -> FilterParams {
    let (omega0, omega1) = disturbance_bounds();
    FilterParams {
        omega0,
        omega1,
        ..FilterParams::default()
    }
}

/// The disturbance at time `t` (phases fixed).
pub fn disturbance(t: Real) -> VectorN {
    VectorN::from_fn(|i, _| AMPLITUDE[i] * (2.0 * PI * FREQUENCY[i] * t + i as Real).sin())
}

/// The exact integral of [`disturbance`] over `[t0, t1]`.
pub fn disturbance_integral(t0: Real, t1: Real) -> VectorN {
    VectorN::from_fn(|i, _| {
        let w = 2.0 * PI * FREQUENCY[i];
        let phase = i as Real;
        -AMPLITUDE[i] / w * ((w * t1 + phase).cos() - (w * t0 + phase).cos())
    })
}

/// The shape of a simulated obstacle, at the mover's position.
#[derive(Debug, Clone, Copy)]
pub enum Body {
    Sphere(Real),
    /// Vertical capsule: half height, radius.
    Capsule(Real, Real),
    /// Box through the paper's bounding box: rotation, half extents.
    Box(Matrix3, Vector3),
    /// Thin board as a plate: rotation (plate axes are its first two columns), half sizes, half
    /// thickness (kept as the obstacle's safe distance).
    Plate(Matrix3, [Real; 2], Real),
}

/// One simulated obstacle: it moves at `velocity`, bouncing between `x_range` in x.
#[derive(Debug, Clone, Copy)]
pub struct Mover {
    pub body: Body,
    pub position: Point3,
    pub velocity: Vector3,
    pub x_range: (Real, Real),
}

impl Mover {
    fn fixed(body: Body, p: [Real; 3]) -> Self {
        Self {
            body,
            position: Point3::new(p[0], p[1], p[2]),
            velocity: Vector3::zeros(),
            x_range: (Real::NEG_INFINITY, Real::INFINITY),
        }
    }

    fn moving(body: Body, p: [Real; 3], v: [Real; 3], x_range: (Real, Real)) -> Self {
        Self {
            body,
            position: Point3::new(p[0], p[1], p[2]),
            velocity: Vector3::new(v[0], v[1], v[2]),
            x_range,
        }
    }

    /// The obstacle as measured, with the measured velocity `velocity`. A mover that bounces
    /// (a finite `x_range`) reverses at its ends instantly: it is told its turn share 1, as the
    /// shield tells a waypoint path's.
    pub fn obstacle(&self, velocity: Vector3) -> Obstacle {
        let bounces = self.x_range.0.is_finite() || self.x_range.1.is_finite();
        let o = self.shape(velocity);
        if bounces {
            o.with_turn(1.0).expect("turn")
        } else {
            o
        }
    }

    fn shape(&self, velocity: Vector3) -> Obstacle {
        let p = self.position;
        match self.body {
            Body::Sphere(r) => Obstacle::sphere(p, r, velocity).expect("sphere"),
            Body::Capsule(h, r) => {
                Obstacle::capsule(p - Vector3::z() * h, p + Vector3::z() * h, r, velocity)
                    .expect("capsule")
            }
            Body::Box(rot, half) => {
                Obstacle::cuboid(p, rot, half, CuboidModel::BoundingBox, velocity).expect("box")
            }
            Body::Plate(rot, half, thickness) => Obstacle::plate(
                p,
                [rot.column(0).into_owned(), rot.column(1).into_owned()],
                half,
                velocity,
            )
            .and_then(|o| o.with_safe_distance(thickness))
            .expect("plate"),
        }
    }

    /// Advances by `dt` and bounces off the ends of `x_range`.
    pub fn advance(&mut self, dt: Real) {
        self.position += self.velocity * dt;
        let (lo, hi) = self.x_range;
        if (self.position.x < lo && self.velocity.x < 0.0)
            || (self.position.x > hi && self.velocity.x > 0.0)
        {
            self.velocity.x = -self.velocity.x;
        }
    }
}

/// A scenario: its obstacles, the base's waypoints, the workspace box.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: &'static str,
    pub movers: Vec<Mover>,
    pub waypoints: Vec<[Real; 2]>,
    pub workspace: [Real; 4],
}

/// A rotation from a MuJoCo quaternion `[w, x, y, z]`.
fn rotation(wxyz: [Real; 4]) -> Matrix3 {
    let q = nalgebra::Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    *UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .matrix()
}

/// Scenario A (`scenario_a.yaml` at 0.4 m/s): two spheres and two vertical capsules (the
/// cylinders) approaching the robot on its way from (0, 0) to (0, 2).
pub fn scenario_a() -> Scenario {
    let speed = 0.4;
    let free = (Real::NEG_INFINITY, Real::INFINITY);
    let v = |d: [Real; 3]| [d[0] * speed, d[1] * speed, d[2] * speed];
    Scenario {
        name: "scenario_a",
        movers: vec![
            Mover::moving(
                Body::Sphere(0.18),
                [0.05, 3.0, 0.95],
                v([0.0, -1.0, 0.0]),
                free,
            ),
            Mover::moving(
                Body::Sphere(0.2),
                [1.35, 2.3, 0.55],
                v([-0.8, -0.6, 0.0]),
                free,
            ),
            Mover::moving(
                Body::Capsule(0.7, 0.12),
                [-1.1, 1.3, 0.7],
                v([1.0, 0.0, 0.0]),
                free,
            ),
            Mover::moving(
                Body::Capsule(0.7, 0.12),
                [1.0, 2.7, 0.7],
                v([-0.6, -0.8, 0.0]),
                free,
            ),
        ],
        waypoints: vec![[0.0, 2.0]],
        workspace: [-3.0, 3.0, -3.0, 5.0],
    }
}

/// Scenario B (`scenario_b.yaml`): 22 obstacles. The boxes (shelf, pillars, beam, table top
/// and legs) are cuboids through the paper's bounding box; the thin boards (the two plates and
/// the archway) are plates whose half thickness is their safe distance; the four spheres and
/// four cylinders move sideways (pingpong in x). The base drives to goal A (-1, 0), then
/// toward goal B (0, 6).
pub fn scenario_b() -> Scenario {
    let id = Matrix3::identity();
    let bx = |h: [Real; 3]| Body::Box(id, Vector3::new(h[0], h[1], h[2]));
    let arch_l = rotation([0.8854, 0.0, -0.4648, 0.0]);
    let arch_r = rotation([0.8854, 0.0, 0.4648, 0.0]);
    let movers = vec![
        Mover::fixed(bx([0.18, 0.25, 0.02]), [-1.75, 0.0, 0.56]),
        Mover::fixed(bx([0.04, 0.04, 0.27]), [-1.75, 0.0, 0.27]),
        Mover::fixed(Body::Plate(id, [0.45, 0.2], 0.02), [-1.6, 1.6, 0.85]),
        Mover::fixed(Body::Plate(id, [0.45, 0.15], 0.02), [0.8, 4.05, 0.9]),
        Mover::fixed(bx([0.06, 0.06, 0.7]), [-0.1, 1.2, 0.7]),
        Mover::fixed(bx([0.06, 0.06, 0.7]), [-1.05, 2.4, 0.7]),
        Mover::fixed(
            Body::Box(
                rotation([0.9962, 0.0, 0.0, 0.0872]),
                Vector3::new(0.6, 0.05, 0.05),
            ),
            [0.9, 5.3, 0.85],
        ),
        Mover::fixed(Body::Plate(arch_l, [0.8807, 0.3], 0.02), [-0.5, 3.0, 0.725]),
        Mover::fixed(Body::Plate(arch_r, [0.8807, 0.3], 0.02), [0.5, 3.0, 0.725]),
        Mover::fixed(bx([0.9, 0.4, 0.03]), [0.0, 4.6, 1.15]),
        Mover::fixed(bx([0.04, 0.04, 0.56]), [-0.82, 4.28, 0.56]),
        Mover::fixed(bx([0.04, 0.04, 0.56]), [0.82, 4.28, 0.56]),
        Mover::fixed(bx([0.04, 0.04, 0.56]), [-0.82, 4.92, 0.56]),
        Mover::fixed(bx([0.04, 0.04, 0.56]), [0.82, 4.92, 0.56]),
        Mover::moving(
            Body::Sphere(0.15),
            [-0.8, 0.95, 0.9],
            [0.3, 0.0, 0.0],
            (-1.5, -0.1),
        ),
        Mover::moving(
            Body::Sphere(0.18),
            [0.5, 2.0, 1.0],
            [-0.4, 0.0, 0.0],
            (-1.7, 0.5),
        ),
        Mover::moving(
            Body::Sphere(0.15),
            [-1.1, 3.75, 0.6],
            [0.35, 0.0, 0.0],
            (-1.1, 0.9),
        ),
        Mover::moving(
            Body::Sphere(0.2),
            [0.3, 5.75, 0.75],
            [0.35, 0.0, 0.0],
            (-0.4, 1.0),
        ),
        Mover::moving(
            Body::Capsule(0.6, 0.1),
            [-1.9, 1.35, 0.6],
            [0.35, 0.0, 0.0],
            (-1.9, 0.4),
        ),
        Mover::moving(
            Body::Capsule(0.6, 0.1),
            [-1.2, 2.2, 0.6],
            [0.3, 0.0, 0.0],
            (-1.2, 0.1),
        ),
        Mover::moving(
            Body::Capsule(0.6, 0.1),
            [1.0, 3.45, 0.6],
            [-0.4, 0.0, 0.0],
            (-1.3, 1.0),
        ),
        Mover::moving(
            Body::Capsule(0.6, 0.12),
            [-0.9, 5.35, 0.6],
            [0.45, 0.0, 0.0],
            (-1.4, -0.4),
        ),
    ];
    Scenario {
        name: "scenario_b",
        movers,
        waypoints: vec![[-1.0, 0.0], [0.4, 0.6], [0.4, 6.0]],
        workspace: [-2.5, 2.5, -1.0, 7.0],
    }
}

/// A P-controller: base toward `goal` at up to 0.8 m/s, arm toward [`HOME`].
pub fn nominal(q: &VectorN, goal: [Real; 2]) -> VectorN {
    let mut u = VectorN::zeros();
    let (ex, ey) = (goal[0] - q[0], goal[1] - q[1]);
    let n = (ex * ex + ey * ey).sqrt();
    let s = (1.5 * n).min(0.8) / n.max(1e-9);
    u[0] = ex * s;
    u[1] = ey * s;
    for k in 0..6 {
        u[2 + k] = (2.0 * (HOME[k] - q[2 + k])).clamp(-1.5, 1.5);
    }
    u
}

/// One logged filter step: its inputs, the constraints it built and its report.
#[derive(Debug, Clone)]
pub struct Logged {
    pub q: VectorN,
    pub qdot: VectorN,
    pub u_nom: VectorN,
    pub obstacles: Vec<Obstacle>,
    pub dt: Real,
    pub constraints: Constraints,
    pub u: VectorN,
    pub report: Report,
}

/// A recorded closed-loop run.
pub struct Recording {
    pub scenario: Scenario,
    pub limits: Limits,
    pub params: FilterParams,
    pub steps: Vec<Logged>,
}

/// The starting configuration: base at the origin, arm at [`HOME`].
pub fn start() -> VectorN {
    let mut q = VectorN::zeros();
    q.fixed_rows_mut::<6>(2).copy_from_slice(&HOME);
    q
}

/// A filter for a recording's limits and parameters.
pub fn filter(limits: Limits, params: FilterParams) -> Filter {
    Filter::new(ur5e_on_holonomic_base(), limits, params).expect("valid filter")
}

/// Runs `steps` control periods of `scenario` with the filter in the loop on `xdot = u + d`
/// (the disturbance integrated exactly, obstacles measured at [`VELOCITY_SCALE`] of their
/// velocity) and logs every step. Waypoints are switched when the base is within 0.15 m.
pub fn record(scenario: Scenario, steps: usize) -> Recording {
    record_with(scenario, steps, params())
}

/// [`record`] with other filter parameters.
pub fn record_with(scenario: Scenario, steps: usize, params: FilterParams) -> Recording {
    let limits = limits(scenario.workspace);
    let mut filter = filter(limits, params);
    let mut movers = scenario.movers.clone();
    let mut q = start();
    let mut qdot = VectorN::zeros();
    let mut waypoint = 0;
    let mut log = Vec::with_capacity(steps);
    for k in 0..steps {
        let t = k as Real * DT;
        let obstacles: Vec<Obstacle> = movers
            .iter()
            .map(|m| m.obstacle(m.velocity * VELOCITY_SCALE))
            .collect();
        let goal = scenario.waypoints[waypoint];
        if ((q[0] - goal[0]).powi(2) + (q[1] - goal[1]).powi(2)).sqrt() < 0.15
            && waypoint + 1 < scenario.waypoints.len()
        {
            waypoint += 1;
        }
        let u_nom = nominal(&q, scenario.waypoints[waypoint]);
        let (u, report) = filter
            .step(&q, &qdot, &u_nom, &obstacles, DT)
            .expect("filter step");
        log.push(Logged {
            q,
            qdot,
            u_nom,
            obstacles,
            dt: DT,
            constraints: filter.constraints().clone(),
            u,
            report,
        });
        q += u * DT + disturbance_integral(t, t + DT);
        qdot = u + disturbance(t + DT);
        for m in movers.iter_mut() {
            m.advance(DT);
        }
    }
    Recording {
        scenario,
        limits,
        params,
        steps: log,
    }
}

/// The activation distance (m) of the `scenario_b_wide` problem.
pub const WIDE_ACTIVATION: Real = 2.0;

/// Scenario B with pairs activated up to [`WIDE_ACTIVATION`] away (about 150 rows, the size of
/// the paper's scenario B QP), named `scenario_b_wide`. The robot's motion is that of
/// [`scenario_b`]: the extra rows are inactive.
pub fn record_wide(steps: usize) -> Recording {
    let wide = FilterParams {
        activation_distance: WIDE_ACTIVATION,
        ..params()
    };
    let mut rec = record_with(scenario_b(), steps, wide);
    rec.scenario.name = "scenario_b_wide";
    rec
}

/// Means and extremes of a recording's reports, for the bench's and tests' printouts.
pub fn describe(rec: &Recording) -> String {
    let n = rec.steps.len() as Real;
    let mean = |f: &dyn Fn(&Report) -> usize| {
        rec.steps.iter().map(|s| f(&s.report)).sum::<usize>() as Real / n
    };
    let max = |f: &dyn Fn(&Report) -> usize| rec.steps.iter().map(|s| f(&s.report)).max();
    let count = |o: QpOutcome| rec.steps.iter().filter(|s| s.report.outcome == o).count();
    format!(
        "{}: {} steps, candidates {:.0}, evaluated mean {:.1}, rows mean {:.1} (max {:?}), \
         active mean {:.2} (max {:?}), intervened {}, solved {}, fallback {}, relaxed {}, braking {}",
        rec.scenario.name,
        rec.steps.len(),
        mean(&|r| r.n_candidates),
        mean(&|r| r.n_evaluated),
        mean(&|r| r.n_constraints),
        max(&|r| r.n_constraints),
        mean(&|r| r.n_active),
        max(&|r| r.n_active),
        rec.steps.iter().filter(|s| s.report.intervened).count(),
        count(QpOutcome::Solved),
        count(QpOutcome::SolvedByFallback),
        count(QpOutcome::Relaxed),
        count(QpOutcome::Braking),
    )
}

/// A row of eleven posts across the robot's path at `x`, 0.4 m apart, all driving at
/// `-speed` along x: faster than the escapes can outrun under the velocity error, so no escape
/// verifies.
pub fn closing_row(x: Real, speed: Real) -> Vec<Obstacle> {
    (0..11)
        .map(|i| {
            let y = -2.0 + 0.4 * i as Real;
            Obstacle::capsule(
                Point3::new(x, y, 0.0),
                Point3::new(x, y, 1.6),
                0.15,
                Vector3::new(-speed, 0.0, 0.0),
            )
            .expect("capsule")
        })
        .collect()
}

/// A drawn trap: a row of posts closing in from ahead (`closing_row`) and a sphere crossing
/// from one side at arm or base height.
pub fn drawn_trap(rng: &mut Rng) -> Vec<Obstacle> {
    let mut obs = closing_row(rng.uniform(0.9, 1.6), rng.uniform(0.7, 1.0));
    let side = if rng.unit() < 0.5 { -1.0 } else { 1.0 };
    let centre = Point3::new(
        rng.uniform(-1.0, 0.6),
        side * rng.uniform(0.7, 1.3),
        rng.uniform(0.2, 1.0),
    );
    let velocity = Vector3::new(rng.uniform(-0.3, 0.3), -side * rng.uniform(0.3, 0.9), 0.0);
    obs.push(Obstacle::sphere(centre, rng.uniform(0.1, 0.25), velocity).expect("sphere"));
    obs
}
