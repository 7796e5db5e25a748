//! The artificial-potential-field (APF) baseline of the paper's comparison (section IV): every
//! obstacle is enclosed in spheres, the goal attracts (the caller's nominal command) and each
//! sphere repels every robot capsule within an influence distance, the repulsive force mapped
//! to joint space through the point Jacobian.
//!
//! For a capsule `i` (segment `a0-a1`, radius `r_i`) and a sphere `j` (centre `c_j`, radius
//! `r_j`), with `p` the closest point of the segment to `c_j`:
//!
//! ```text
//! d      = |p - c_j| - r_i - r_j                       clearance
//! U      = 0.5 eta (1/d - 1/rho0)^2   if d < rho0      (0 beyond)
//! F      = eta (1/d - 1/rho0) / d^2 * (p - c_j)/|p - c_j|   = -dU/dp
//! u      = u_attractive + sum_ij J_i(p)^T F              J_i: 3x8 point Jacobian
//! ```
//!
//! `d` is clamped below at `min_distance` in `F` so that the force stays finite in contact.
//! Because `p` is the closest point, `dd/dq = n^T J_i(p)` (the sliding of `p` along the segment
//! is second order), so `J^T F = -dU/dq` exactly: the tests check it by finite differences.
//!
//! The command is then brought inside the velocity limits by scaling the base part (dofs 0-1)
//! and the arm part (dofs 2-7) each uniformly, which keeps their directions (as
//! `safe_env.planners.GoalPlanner` does for the arm); a final clip only matters for limits that
//! do not contain zero.
//!
//! Obstacle velocities are checked but not used: the classic APF is a static field, which is
//! what the paper means by "APF struggles to incorporate dynamic information".

use crate::error::{ensure_all_finite, RdcbfError, Result};
use crate::geometry::closest_points_point_segment;
use crate::kinematics::{FkState, RobotModel};
use crate::math::{Jacobian, Point3, Real, Vector3, VectorN, NDOF};
use crate::obstacle::{Obstacle, Shape};
use crate::params::positive;

/// The base's degrees of freedom are `0..BASE_DOFS`, the arm's the rest.
pub const BASE_DOFS: usize = 2;

/// The most spheres one obstacle may need; a larger `cell_size` covers it with fewer.
pub const MAX_SPHERES_PER_OBSTACLE: usize = 4096;

/// Below this centre-to-segment distance (m) the repulsion direction is undefined (the
/// sphere's centre lies on the capsule's axis) and a fallback direction is used.
pub const DEGENERATE_DISTANCE: Real = 1e-9;

/// Every tunable of the APF. [`ApfParams::default`] is the one place defaults live.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApfParams {
    /// Influence distance `rho0` (m): pairs with a larger clearance do not repel.
    pub influence: Real,
    /// Repulsive gain `eta` (m^3/s): the force is `eta (1/d - 1/rho0) / d^2`.
    pub gain: Real,
    /// Clearance (m) below which the force stops growing (`d` is clamped to it).
    pub min_distance: Real,
    /// The largest spacing (m) of the spheres that enclose capsules, cuboids and plates.
    pub cell_size: Real,
}

impl Default for ApfParams {
    fn default() -> Self {
        Self {
            influence: 0.4,
            gain: 0.002,
            min_distance: 0.02,
            cell_size: 0.1,
        }
    }
}

impl ApfParams {
    /// Checks that every field is finite and positive and that `min_distance < influence`.
    ///
    /// # Example
    /// ```
    /// use rdcbf::apf::ApfParams;
    /// assert!(ApfParams::default().validate().is_ok());
    /// let bad = ApfParams { gain: -1.0, ..ApfParams::default() };
    /// assert!(bad.validate().unwrap_err().to_string().contains("gain"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        positive("influence", self.influence)?;
        positive("gain", self.gain)?;
        positive("min_distance", self.min_distance)?;
        positive("cell_size", self.cell_size)?;
        if self.min_distance >= self.influence {
            return Err(RdcbfError::InvalidArgument {
                name: "min_distance",
                reason: format!(
                    "must be < influence = {}, got {}",
                    self.influence, self.min_distance
                ),
            });
        }
        Ok(())
    }

    /// The repulsive force magnitude `eta (1/d - 1/rho0) / d^2` at clearance `d` (clamped
    /// below at `min_distance`); 0 at and beyond the influence distance.
    pub fn force(&self, d: Real) -> Real {
        if d >= self.influence {
            return 0.0;
        }
        let d = d.max(self.min_distance);
        self.gain * (1.0 / d - 1.0 / self.influence) / (d * d)
    }

    /// The potential `0.5 eta (1/d - 1/rho0)^2` at clearance `d > 0` (0 beyond `rho0`),
    /// without the clamp: the function whose gradient [`force`](Self::force) is above
    /// `min_distance`.
    pub fn potential(&self, d: Real) -> Real {
        if d >= self.influence {
            return 0.0;
        }
        0.5 * self.gain * (1.0 / d - 1.0 / self.influence).powi(2)
    }
}

/// One sphere of an obstacle's cover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoverSphere {
    /// The index of the obstacle it belongs to (in the list given to `set_obstacles`).
    pub obstacle: usize,
    /// Its centre minus the obstacle's [`position`](Obstacle::position).
    pub offset: Vector3,
    /// Its centre, in world coordinates.
    pub center: Point3,
    /// Its radius, the obstacle's safe distance included.
    pub radius: Real,
}

/// Cells of `2 half / n` along an extent `2 half` with `n = ceil(2 half / cell_size)` (at
/// least 1): `(n, half extent of a cell)`.
fn cells(half: Real, cell_size: Real) -> (usize, Real) {
    let n = ((2.0 * half / cell_size).ceil() as usize).max(1);
    (n, half / n as Real)
}

/// The centre of cell `i` of `n` along `[-half, half]`.
fn cell_center(i: usize, n: usize, half: Real) -> Real {
    -half + half / n as Real * (2 * i + 1) as Real
}

fn too_many(n: usize) -> RdcbfError {
    RdcbfError::InvalidArgument {
        name: "obstacles",
        reason: format!(
            "an obstacle needs {n} enclosing spheres, more than {MAX_SPHERES_PER_OBSTACLE}: use a larger cell_size"
        ),
    }
}

/// Spheres whose union contains `obstacle` grown by its safe distance, as `(centre, radius)`.
///
/// * sphere: itself;
/// * capsule of length `L` and radius `r`: centres every `s <= min(r, cell_size)` along the
///   axis (endpoints included), radius `sqrt(r^2 + (s/2)^2)` (radius `r` alone would leave
///   gaps at the surface between two centres);
/// * cuboid: a grid of cells no longer than `cell_size` along each axis (a thin dimension gets
///   one cell), each enclosed by the sphere through its corners;
/// * plate: the same grid in its plane (zero thickness).
///
/// # Returns
/// `Err(InvalidArgument)` naming `obstacles` if more than [`MAX_SPHERES_PER_OBSTACLE`] spheres
/// would be needed.
///
/// # Example
/// ```
/// use rdcbf::apf::enclosing_spheres;
/// use rdcbf::math::{Point3, Vector3};
/// use rdcbf::obstacle::Obstacle;
/// let rod = Obstacle::capsule(Point3::origin(), Point3::new(0.0, 0.0, 1.0), 0.1, Vector3::zeros()).unwrap();
/// let spheres = enclosing_spheres(&rod, 0.1).unwrap();
/// assert_eq!(spheres.len(), 11);
/// assert!(spheres.iter().all(|(_, r)| *r > 0.1));
/// ```
pub fn enclosing_spheres(obstacle: &Obstacle, cell_size: Real) -> Result<Vec<(Point3, Real)>> {
    positive("cell_size", cell_size)?;
    let grow = obstacle.safe_distance;
    let mut out = Vec::new();
    match &obstacle.shape {
        Shape::Sphere { center, radius } => out.push((*center, radius + grow)),
        Shape::Capsule { a, b, radius } => {
            let length = (b - a).norm();
            let spacing = if *radius > 0.0 {
                radius.min(cell_size)
            } else {
                cell_size
            };
            let n = ((length / spacing).ceil() as usize).max(1);
            if n + 1 > MAX_SPHERES_PER_OBSTACLE {
                return Err(too_many(n + 1));
            }
            let step = length / n as Real;
            let r = (radius * radius + 0.25 * step * step).sqrt() + grow;
            for k in 0..=n {
                out.push((a + (b - a) * (k as Real / n as Real), r));
            }
        }
        Shape::Cuboid { cuboid, .. } => {
            let h = cuboid.half_extents;
            let (nx, ex) = cells(h.x, cell_size);
            let (ny, ey) = cells(h.y, cell_size);
            let (nz, ez) = cells(h.z, cell_size);
            let total = nx.saturating_mul(ny).saturating_mul(nz);
            if total > MAX_SPHERES_PER_OBSTACLE {
                return Err(too_many(total));
            }
            let r = Vector3::new(ex, ey, ez).norm() + grow;
            for i in 0..nx {
                for j in 0..ny {
                    for k in 0..nz {
                        let local = Vector3::new(
                            cell_center(i, nx, h.x),
                            cell_center(j, ny, h.y),
                            cell_center(k, nz, h.z),
                        );
                        out.push((cuboid.to_world(&local), r));
                    }
                }
            }
        }
        Shape::Plate { rect } => {
            let [h0, h1] = rect.half_sizes;
            let (n0, e0) = cells(h0, cell_size);
            let (n1, e1) = cells(h1, cell_size);
            let total = n0.saturating_mul(n1);
            if total > MAX_SPHERES_PER_OBSTACLE {
                return Err(too_many(total));
            }
            let r = (e0 * e0 + e1 * e1).sqrt() + grow;
            for i in 0..n0 {
                for j in 0..n1 {
                    out.push((
                        rect.point_at(cell_center(i, n0, h0), cell_center(j, n1, h1)),
                        r,
                    ));
                }
            }
        }
    }
    Ok(out)
}

/// The spheres of one obstacle (`spheres[start..end]`) and a ball around them all, for the
/// cull: a capsule farther than the influence distance from the ball skips them.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cover {
    start: usize,
    end: usize,
    /// The obstacle's position (the spheres' offsets are measured from it).
    center: Point3,
    /// `max |offset| + radius` over its spheres.
    reach: Real,
}

/// What one APF command did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ApfReport {
    /// The smallest clearance `d` over all (capsule, sphere) pairs (m; `+inf` without spheres),
    /// negative when a capsule overlaps a sphere. Exact when below the influence distance;
    /// otherwise a lower bound (the culled obstacles enter through their enclosing ball) that
    /// is itself at least the influence distance.
    pub min_distance: Real,
    /// Pairs within the influence distance (those that repel).
    pub n_active: usize,
    /// (capsule, sphere) pairs evaluated: those of the (capsule, obstacle) pairs that passed
    /// the cull.
    pub n_pairs: usize,
    /// `|sum J^T F|`, the norm of the repulsive term before scaling.
    pub repulsion: Real,
    /// The factor the command was scaled by to fit the velocity limits (the smaller of the
    /// base's and the arm's; 1 when it fitted).
    pub scale: Real,
}

/// The APF planner: attractive command in, repelled and limited command out.
///
/// # Example
/// ```
/// use rdcbf::apf::{Apf, ApfParams};
/// use rdcbf::kinematics::ur5e_on_holonomic_base;
/// use rdcbf::math::{Point3, Vector3, VectorN};
/// use rdcbf::obstacle::Obstacle;
/// let mut apf = Apf::new(
///     ur5e_on_holonomic_base(),
///     VectorN::repeat(-1.0),
///     VectorN::repeat(1.0),
///     ApfParams::default(),
/// )
/// .unwrap();
/// // A ball just ahead of the base pushes it back.
/// let ball = Obstacle::sphere(Point3::new(0.55, 0.0, 0.2), 0.1, Vector3::zeros()).unwrap();
/// apf.set_obstacles(&[ball]).unwrap();
/// let (u, report) = apf.command(&VectorN::zeros(), &VectorN::zeros()).unwrap();
/// assert!(report.n_active > 0 && u[0] < 0.0);
/// ```
#[derive(Debug, Clone)]
pub struct Apf {
    model: RobotModel,
    fk: FkState,
    velocity_lo: VectorN,
    velocity_hi: VectorN,
    params: ApfParams,
    spheres: Vec<CoverSphere>,
    covers: Vec<Cover>,
}

impl Apf {
    /// An APF for `model` with velocity limits `velocity_lo..velocity_hi` and no obstacles.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` naming the parameter or limit that is out of its domain,
    /// `Err(NonFinite)` for a non-finite limit.
    pub fn new(
        model: RobotModel,
        velocity_lo: VectorN,
        velocity_hi: VectorN,
        params: ApfParams,
    ) -> Result<Self> {
        params.validate()?;
        ensure_all_finite("velocity_lo", velocity_lo.iter())?;
        ensure_all_finite("velocity_hi", velocity_hi.iter())?;
        if let Some(k) = (0..NDOF).find(|&k| velocity_lo[k] > velocity_hi[k]) {
            return Err(RdcbfError::InvalidArgument {
                name: "velocity_lo",
                reason: format!(
                    "must not exceed velocity_hi, got {} > {} at dof {k}",
                    velocity_lo[k], velocity_hi[k]
                ),
            });
        }
        Ok(Self {
            fk: FkState::new(&model),
            model,
            velocity_lo,
            velocity_hi,
            params,
            spheres: Vec::new(),
            covers: Vec::new(),
        })
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The parameters.
    pub fn params(&self) -> &ApfParams {
        &self.params
    }

    /// The velocity limits `(lo, hi)`.
    pub fn velocity_limits(&self) -> (&VectorN, &VectorN) {
        (&self.velocity_lo, &self.velocity_hi)
    }

    /// The spheres enclosing the obstacles, at their last positions.
    pub fn spheres(&self) -> &[CoverSphere] {
        &self.spheres
    }

    /// The number of obstacles given to [`set_obstacles`](Self::set_obstacles).
    pub fn n_obstacles(&self) -> usize {
        self.covers.len()
    }

    /// Replaces the obstacles, enclosing each in spheres (see [`enclosing_spheres`]).
    ///
    /// # Returns
    /// `Err(InvalidArgument)` naming `obstacles` when one needs too many spheres (the stored
    /// obstacles are unchanged then).
    pub fn set_obstacles(&mut self, obstacles: &[Obstacle]) -> Result<()> {
        let (mut spheres, mut covers) = (Vec::new(), Vec::with_capacity(obstacles.len()));
        for (k, o) in obstacles.iter().enumerate() {
            let position = o.position();
            let start = spheres.len();
            let mut reach: Real = 0.0;
            for (center, radius) in enclosing_spheres(o, self.params.cell_size)? {
                let offset = center - position;
                reach = reach.max(offset.norm() + radius);
                spheres.push(CoverSphere {
                    obstacle: k,
                    offset,
                    center,
                    radius,
                });
            }
            covers.push(Cover {
                start,
                end: spheres.len(),
                center: position,
                reach,
            });
        }
        self.spheres = spheres;
        self.covers = covers;
        Ok(())
    }

    /// Moves the obstacles to new positions (each obstacle's [`position`](Obstacle::position):
    /// the centre of its sphere, capsule axis, cuboid or plate; orientations are kept).
    ///
    /// # Arguments
    /// * `positions` - one per obstacle, in the order of `set_obstacles`.
    /// * `velocities` - one per obstacle; checked, not used (the field is static).
    ///
    /// # Returns
    /// `Err(Shape)` naming `positions` or `velocities` when the length is not the number of
    /// obstacles, `Err(NonFinite)` for a NaN or infinite entry; nothing moves then.
    pub fn update_obstacles(&mut self, positions: &[Point3], velocities: &[Vector3]) -> Result<()> {
        let n = self.covers.len();
        for (name, len) in [
            ("positions", positions.len()),
            ("velocities", velocities.len()),
        ] {
            if len != n {
                return Err(RdcbfError::Shape {
                    name,
                    expected: format!("({n}, 3)"),
                    got: format!("({len}, 3)"),
                });
            }
        }
        ensure_all_finite("positions", positions.iter().flat_map(|p| p.coords.iter()))?;
        ensure_all_finite("velocities", velocities.iter().flat_map(|v| v.iter()))?;
        for s in &mut self.spheres {
            s.center = positions[s.obstacle] + s.offset;
        }
        for (cover, p) in self.covers.iter_mut().zip(positions) {
            cover.center = *p;
        }
        Ok(())
    }

    /// The repulsive joint-space term `sum J^T F` at `q` (forward kinematics included), with the
    /// report's distance fields.
    ///
    /// # Returns
    /// `(repulsion, min_distance, n_active, n_pairs)`; `Err(NonFinite)` naming `q`.
    pub fn repulsion(&mut self, q: &VectorN) -> Result<(VectorN, Real, usize, usize)> {
        self.model.forward(q, &mut self.fk)?;
        let p = self.params;
        let mut u = VectorN::zeros();
        let mut jac = Jacobian::zeros();
        let (mut min_d, mut n_active, mut n_pairs) = (Real::INFINITY, 0, 0);
        let segments = self.fk.capsule_segments();
        for (capsule, [a0, a1]) in self.model.capsules().iter().zip(segments) {
            for cover in &self.covers {
                // Every sphere of the cover is at least this far from the capsule.
                let bound = closest_points_point_segment(&cover.center, a0, a1)
                    .d2
                    .sqrt()
                    - capsule.radius
                    - cover.reach;
                if bound >= p.influence {
                    min_d = min_d.min(bound);
                    continue;
                }
                for s in &self.spheres[cover.start..cover.end] {
                    n_pairs += 1;
                    let closest = closest_points_point_segment(&s.center, a0, a1);
                    let dist = closest.d2.sqrt();
                    let d = dist - capsule.radius - s.radius;
                    min_d = min_d.min(d);
                    if d >= p.influence {
                        continue;
                    }
                    n_active += 1;
                    let point = closest.point_on_segment;
                    let direction = if dist > DEGENERATE_DISTANCE {
                        (point - s.center) / dist
                    } else {
                        // The centre is on the axis: push the capsule's middle away from it,
                        // or up if the middle is the centre too.
                        let away = nalgebra::center(a0, a1) - s.center;
                        let norm = away.norm();
                        if norm > DEGENERATE_DISTANCE {
                            away / norm
                        } else {
                            Vector3::z()
                        }
                    };
                    self.model
                        .point_jacobian(&self.fk, capsule.body, &point, &mut jac)?;
                    u += jac.tr_mul(&(direction * p.force(d)));
                }
            }
        }
        Ok((u, min_d, n_active, n_pairs))
    }

    /// The APF command at configuration `q`: `u_attractive` plus the repulsion of every sphere
    /// within the influence distance of a capsule, scaled into the velocity limits.
    ///
    /// Allocation-free.
    ///
    /// # Arguments
    /// * `q` - the measured joint positions.
    /// * `u_attractive` - the goal-seeking command (e.g. P-control toward the goal).
    ///
    /// # Returns
    /// The command (finite, inside the limits) and an [`ApfReport`]; `Err(NonFinite)` naming
    /// `q` or `u_attractive`.
    pub fn command(&mut self, q: &VectorN, u_attractive: &VectorN) -> Result<(VectorN, ApfReport)> {
        ensure_all_finite("u_attractive", u_attractive.iter())?;
        let (repulsion, min_distance, n_active, n_pairs) = self.repulsion(q)?;
        let mut u = u_attractive + repulsion;
        let base = scale_into(&mut u, &self.velocity_lo, &self.velocity_hi, 0..BASE_DOFS);
        let arm = scale_into(
            &mut u,
            &self.velocity_lo,
            &self.velocity_hi,
            BASE_DOFS..NDOF,
        );
        Ok((
            u,
            ApfReport {
                min_distance,
                n_active,
                n_pairs,
                repulsion: repulsion.norm(),
                scale: base.min(arm),
            },
        ))
    }
}

/// Scales `u[range]` uniformly so that it fits `lo..hi` (where zero is inside the box), then
/// clips it; returns the factor applied (1 if it fitted).
fn scale_into(u: &mut VectorN, lo: &VectorN, hi: &VectorN, range: std::ops::Range<usize>) -> Real {
    let mut ratio: Real = 1.0;
    for k in range.clone() {
        let r = if u[k] > 0.0 && hi[k] > 0.0 {
            u[k] / hi[k]
        } else if u[k] < 0.0 && lo[k] < 0.0 {
            u[k] / lo[k]
        } else {
            // Zero, or a limit on the wrong side of zero: left to the clip.
            0.0
        };
        ratio = ratio.max(r);
    }
    let factor = 1.0 / ratio;
    for k in range {
        u[k] = (u[k] * factor).clamp(lo[k], hi[k]);
    }
    factor
}
