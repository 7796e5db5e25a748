//! The clearance map: for every cell of a grid on the base's plane and every travel posture,
//! the distance between the robot (its collision capsules, the base at the cell's centre, the
//! arm in that posture) and the nearest static obstacle, capped at the distance that matters.

use crate::error::{ensure_all_finite, ensure_positive, RdcbfError, Result};
use crate::math::{Point3, Real, Vector3};
use crate::obstacle::{Obstacle, Shape};

/// A regular grid on the floor plane: cell `(ix, iy)` covers
/// `[origin + (ix, iy) res, origin + (ix + 1, iy + 1) res)`, its centre is half a cell in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Corner of cell (0, 0) (m).
    pub origin: [Real; 2],
    /// Cell size (m).
    pub resolution: Real,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

/// Most cells a map may have (a 20 m x 20 m area at 2 cm).
pub const MAX_CELLS: usize = 1_000_000;

impl GridSpec {
    /// The grid covering the rectangle `lo`-`hi` at `resolution`.
    pub fn covering(lo: [Real; 2], hi: [Real; 2], resolution: Real) -> Result<Self> {
        ensure_all_finite("lo", lo.iter())?;
        ensure_all_finite("hi", hi.iter())?;
        ensure_positive("resolution", resolution)?;
        if !(hi[0] > lo[0] && hi[1] > lo[1]) {
            return Err(RdcbfError::InvalidArgument {
                name: "hi",
                reason: format!("must exceed lo in x and y, got lo {lo:?}, hi {hi:?}"),
            });
        }
        let nx = ((hi[0] - lo[0]) / resolution).ceil() as usize;
        let ny = ((hi[1] - lo[1]) / resolution).ceil() as usize;
        if nx.saturating_mul(ny) > MAX_CELLS {
            return Err(RdcbfError::InvalidArgument {
                name: "resolution",
                reason: format!(
                    "{resolution} m gives {nx} x {ny} cells over {lo:?}-{hi:?}, more than {MAX_CELLS}"
                ),
            });
        }
        Ok(Self {
            origin: lo,
            resolution,
            nx: nx.max(1),
            ny: ny.max(1),
        })
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Whether the grid has no cells (never, once built).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The linear index of cell `(ix, iy)`.
    #[inline]
    pub fn index(&self, ix: usize, iy: usize) -> usize {
        iy * self.nx + ix
    }

    /// `(ix, iy)` of a linear index.
    #[inline]
    pub fn coords(&self, index: usize) -> (usize, usize) {
        (index % self.nx, index / self.nx)
    }

    /// The cell containing `(x, y)`, or None outside the grid.
    pub fn cell_of(&self, x: Real, y: Real) -> Option<usize> {
        let fx = (x - self.origin[0]) / self.resolution;
        let fy = (y - self.origin[1]) / self.resolution;
        if !(fx >= 0.0 && fy >= 0.0) {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        (ix < self.nx && iy < self.ny).then(|| self.index(ix, iy))
    }

    /// The centre of cell `index`.
    #[inline]
    pub fn center(&self, index: usize) -> [Real; 2] {
        let (ix, iy) = self.coords(index);
        [
            self.origin[0] + (ix as Real + 0.5) * self.resolution,
            self.origin[1] + (iy as Real + 0.5) * self.resolution,
        ]
    }
}

/// The robot in one posture with its base at the origin: its collision capsules.
#[derive(Debug, Clone, PartialEq)]
pub struct PostureShape {
    /// `(p0, p1, radius)` of each capsule, base at (0, 0).
    pub capsules: Vec<(Point3, Point3, Real)>,
}

impl PostureShape {
    /// The largest horizontal distance of the shape from the base axis (m).
    pub fn horizontal_radius(&self) -> Real {
        self.capsules
            .iter()
            .flat_map(|(a, b, r)| [a.xy().coords.norm() + r, b.xy().coords.norm() + r])
            .fold(0.0, Real::max)
    }

    /// Height range `(bottom, top)` of the shape (m).
    pub fn height_range(&self) -> (Real, Real) {
        self.capsules.iter().fold(
            (Real::INFINITY, Real::NEG_INFINITY),
            |(lo, hi), (a, b, r)| (lo.min(a.z.min(b.z) - r), hi.max(a.z.max(b.z) + r)),
        )
    }
}

/// Axis-aligned box `(lo, hi)` around an obstacle, its radius and safe distance included.
pub fn obstacle_aabb(o: &Obstacle) -> (Vector3, Vector3) {
    let (lo, hi) = match &o.shape {
        Shape::Sphere { center, .. } => (center.coords, center.coords),
        Shape::Capsule { a, b, .. } => (a.coords.inf(&b.coords), a.coords.sup(&b.coords)),
        Shape::Cuboid {
            cuboid,
            model: crate::obstacle::CuboidModel::Exact,
            ..
        } => {
            let m = cuboid.rotation.matrix();
            let ext = m.abs() * cuboid.half_extents;
            (cuboid.center.coords - ext, cuboid.center.coords + ext)
        }
        Shape::Cuboid { core, .. } | Shape::Plate { rect: core } => {
            let ext =
                core.axes[0].abs() * core.half_sizes[0] + core.axes[1].abs() * core.half_sizes[1];
            (core.center.coords - ext, core.center.coords + ext)
        }
    };
    let r = Vector3::from_element(o.radius() + o.safe_distance);
    (lo - r, hi + r)
}

/// Clearance of every cell in every posture: `dist[p * cells + i]` (f32, m). Exact between
/// `stop` and `cap`; capped at `cap` above; below `stop` the cell is only known to be closer
/// than `stop` (the computation stops there).
#[derive(Debug, Clone, PartialEq)]
pub struct ClearanceMap {
    /// The grid.
    pub spec: GridSpec,
    /// Number of postures.
    pub postures: usize,
    /// Distance robot-obstacles per posture and cell (m), at most `cap`.
    pub dist: Vec<f32>,
    /// The cap (m).
    pub cap: Real,
    /// Below this the value is an upper bound (m).
    pub stop: Real,
}

/// A capsule with its box, base at the origin.
#[derive(Debug, Clone, Copy)]
struct Piece {
    a: Point3,
    b: Point3,
    r: Real,
    lo: Vector3,
    hi: Vector3,
}

impl Piece {
    fn new(&(a, b, r): &(Point3, Point3, Real)) -> Self {
        Self {
            a,
            b,
            r,
            lo: a.coords.inf(&b.coords) - Vector3::from_element(r),
            hi: a.coords.sup(&b.coords) + Vector3::from_element(r),
        }
    }
}

/// Lowers `out` to the distance between the capsules `pieces` (base at each cell centre) and
/// the obstacles, for cells whose value is still at least `stop`.
///
/// The distance of a capsule to an obstacle changes by at most the base's displacement, so
/// along a row a measured `d >= cap` proves the next `(d - cap) / res` cells are at least `cap`
/// (skipped), and a measured `d < stop` proves the next `(stop - d) / res` cells are below
/// `stop` (given the upper bound `d + j res` without a query). Only the band around each
/// obstacle's free limit is measured cell by cell.
fn fill(
    spec: &GridSpec,
    pieces: &[Piece],
    obstacles: &[Obstacle],
    cap: Real,
    stop: Real,
    out: &mut [f32],
) {
    let res = spec.resolution;
    for o in obstacles {
        let (olo, ohi) = obstacle_aabb(o);
        let extra = o.radius() + o.safe_distance;
        for p in pieces {
            let gap_z = (olo.z - p.hi.z).max(p.lo.z - ohi.z).max(0.0);
            if gap_z >= cap {
                continue;
            }
            // base positions whose capsule box is within `cap` of the obstacle's box
            let x0 = olo.x - p.hi.x - cap;
            let x1 = ohi.x - p.lo.x + cap;
            let y0 = olo.y - p.hi.y - cap;
            let y1 = ohi.y - p.lo.y + cap;
            let ix0 = (((x0 - spec.origin[0]) / res - 0.5).ceil()).max(0.0) as usize;
            let iy0 = (((y0 - spec.origin[1]) / res - 0.5).ceil()).max(0.0) as usize;
            let ix1 = ((x1 - spec.origin[0]) / res - 0.5).floor();
            let iy1 = ((y1 - spec.origin[1]) / res - 0.5).floor();
            if ix1 < 0.0 || iy1 < 0.0 || ix0 >= spec.nx || iy0 >= spec.ny {
                continue;
            }
            let ix1 = (ix1 as usize).min(spec.nx - 1);
            let iy1 = (iy1 as usize).min(spec.ny - 1);
            for iy in iy0..=iy1 {
                let by = spec.origin[1] + (iy as Real + 0.5) * res;
                let gy = (olo.y - (p.hi.y + by)).max((p.lo.y + by) - ohi.y).max(0.0);
                let mut ix = ix0;
                while ix <= ix1 {
                    let k = spec.index(ix, iy);
                    let current = out[k] as Real;
                    if current < stop {
                        ix += 1;
                        continue;
                    }
                    let bx = spec.origin[0] + (ix as Real + 0.5) * res;
                    let gx = (olo.x - (p.hi.x + bx)).max((p.lo.x + bx) - ohi.x).max(0.0);
                    let lb = (gx * gx + gy * gy + gap_z * gap_z).sqrt();
                    if lb >= current {
                        let skip = ((lb - cap) / res).floor().max(0.0) as usize;
                        ix += 1 + skip;
                        continue;
                    }
                    let q = o.closest_to_segment(&p.a, &p.b, &Vector3::new(-bx, -by, 0.0));
                    let d = q.d2.sqrt() - extra - p.r;
                    if d < current {
                        out[k] = d as f32;
                    }
                    if d >= cap {
                        ix += 1 + ((d - cap) / res).floor() as usize;
                    } else if d < stop {
                        // the next cells are within j res of this one: below stop for j res < stop - d
                        let mut j = 1;
                        while ix + j <= ix1 && d + j as Real * res < stop {
                            let kk = k + j;
                            let bound = (d + j as Real * res) as f32;
                            if bound < out[kk] {
                                out[kk] = bound;
                            }
                            j += 1;
                        }
                        ix += j;
                    } else {
                        ix += 1;
                    }
                }
            }
        }
    }
}

impl ClearanceMap {
    /// Computes the map: exact capsule-obstacle distances (the obstacles' own query, the same
    /// as the filter's, minus the obstacle's radius and safe distance and the capsule's
    /// radius), culled by boxes. The capsules that are the same in every posture (the base's)
    /// are measured once.
    pub fn build(
        spec: GridSpec,
        shapes: &[PostureShape],
        obstacles: &[Obstacle],
        cap: Real,
        stop: Real,
    ) -> Self {
        let cells = spec.len();
        let stop = stop.min(cap);
        let shared: Vec<Piece> = match shapes.first() {
            Some(first) => first
                .capsules
                .iter()
                .filter(|c| shapes.iter().all(|s| s.capsules.contains(c)))
                .map(Piece::new)
                .collect(),
            None => Vec::new(),
        };
        let mut common = vec![cap as f32; cells];
        if !shared.is_empty() {
            fill(&spec, &shared, obstacles, cap, stop, &mut common);
        }
        let mut dist = Vec::with_capacity(cells * shapes.len());
        for shape in shapes {
            let own: Vec<Piece> = shape
                .capsules
                .iter()
                .map(Piece::new)
                .filter(|p| {
                    !shared
                        .iter()
                        .any(|s| s.a == p.a && s.b == p.b && s.r == p.r)
                })
                .collect();
            let start = dist.len();
            dist.extend_from_slice(&common);
            fill(&spec, &own, obstacles, cap, stop, &mut dist[start..]);
        }
        Self {
            spec,
            postures: shapes.len(),
            dist,
            cap,
            stop,
        }
    }

    /// The clearance of cell `index` in posture `posture` (m).
    #[inline]
    pub fn clearance(&self, posture: usize, index: usize) -> Real {
        self.dist[posture * self.spec.len() + index] as Real
    }
}
