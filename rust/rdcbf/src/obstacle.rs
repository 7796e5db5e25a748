//! Obstacles as the filter sees them: a primitive shape, its measured velocity and its own safe
//! distance. Composite obstacles (a table, an archway) are several of these.

use crate::error::{ensure_all_finite, ensure_finite, RdcbfError, Result};
use crate::geometry::{
    closest_points_point_segment, closest_points_segment_cuboid, closest_points_segment_rectangle,
    closest_points_segment_segment, cuboid_bounding_box, Cuboid, CuboidBoundingBox, Rectangle,
    SegmentShape,
};
use crate::math::{Matrix3, Point3, Real, Vector3};

/// How a cuboid's distance is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CuboidModel {
    /// The solid box itself (six faces): tight, slower.
    Exact,
    /// The paper's bounding shape (rectangle R2 swept by r_e): one rectangle query.
    BoundingBox,
}

/// The primitive an obstacle is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A ball.
    Sphere {
        /// Centre.
        center: Point3,
        /// Radius (>= 0).
        radius: Real,
    },
    /// A capsule (segment + radius); cylinders are handed over as the capsule containing them.
    Capsule {
        /// First endpoint of the axis.
        a: Point3,
        /// Second endpoint of the axis.
        b: Point3,
        /// Radius (>= 0).
        radius: Real,
    },
    /// A solid box, measured exactly or through the paper's bounding box.
    Cuboid {
        /// The box.
        cuboid: Cuboid,
        /// How its distance is measured.
        model: CuboidModel,
        /// Its bounding box (used when `model` is `BoundingBox`).
        bbox: CuboidBoundingBox,
        /// The bounding box's rectangle R2 in world coordinates (swept by `bbox.r_e`).
        core: Rectangle,
    },
    /// A flat plate of zero thickness (a rectangle).
    Plate {
        /// The rectangle.
        rect: Rectangle,
    },
}

/// One obstacle: shape, measured velocity, extra safe distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// The primitive, at its measured pose.
    pub shape: Shape,
    /// The measured velocity (m/s) the filter is told; the truth may differ.
    pub velocity: Vector3,
    /// A distance (m) this obstacle wants kept on top of the filter's global margin.
    pub safe_distance: Real,
    /// A bound (m/s²) on how fast the obstacle's true velocity may change, as the shield is
    /// told it (an oscillating plate's `|A| omega²`, say); 0 (the default) for an obstacle
    /// known to keep its velocity. Only the backup check uses it: it widens the obstacle's
    /// predicted position by `accel_bound t² / 2` on top of the velocity error (module
    /// [`crate::backup`]). The QP's rows are the paper's and do not.
    pub accel_bound: Real,
    /// How much of its speed the obstacle may turn with at any time, in `[0, 1]`, as the
    /// shield is told it: 1 for an obstacle that follows a path of straight legs (it turns, or
    /// reverses, at a corner instantly, which no acceleration bound describes), 0 (the
    /// default) for one told nothing. The backup check predicts it with the larger of this
    /// and the filter's `backup_turn` (`CheckSetup::turn`); the QP's rows do not use it.
    pub turn: Real,
}

fn check_radius(name: &'static str, r: Real) -> Result<()> {
    ensure_finite(name, r)?;
    if r < 0.0 {
        return Err(RdcbfError::InvalidArgument {
            name,
            reason: format!("must be >= 0, got {r}"),
        });
    }
    Ok(())
}

impl Obstacle {
    fn new(shape: Shape, velocity: Vector3) -> Result<Self> {
        ensure_all_finite("velocity", velocity.iter())?;
        Ok(Self {
            shape,
            velocity,
            safe_distance: 0.0,
            accel_bound: 0.0,
            turn: 0.0,
        })
    }

    /// A sphere moving with measured velocity `velocity`.
    ///
    /// # Example
    /// ```
    /// use rdcbf::obstacle::Obstacle;
    /// use rdcbf::math::{Point3, Vector3};
    /// let o = Obstacle::sphere(Point3::new(1.0, 0.0, 0.5), 0.2, Vector3::new(-0.4, 0.0, 0.0)).unwrap();
    /// assert_eq!(o.radius(), 0.2);
    /// assert!(Obstacle::sphere(Point3::origin(), -1.0, Vector3::zeros()).is_err());
    /// ```
    pub fn sphere(center: Point3, radius: Real, velocity: Vector3) -> Result<Self> {
        ensure_all_finite("center", center.coords.iter())?;
        check_radius("radius", radius)?;
        Self::new(Shape::Sphere { center, radius }, velocity)
    }

    /// A capsule (or the capsule containing a cylinder) with axis `a`-`b`.
    pub fn capsule(a: Point3, b: Point3, radius: Real, velocity: Vector3) -> Result<Self> {
        ensure_all_finite("a", a.coords.iter())?;
        ensure_all_finite("b", b.coords.iter())?;
        check_radius("radius", radius)?;
        Self::new(Shape::Capsule { a, b, radius }, velocity)
    }

    /// A solid box (`world = center + rotation * local`, `|local| <= half_extents`).
    pub fn cuboid(
        center: Point3,
        rotation: Matrix3,
        half_extents: Vector3,
        model: CuboidModel,
        velocity: Vector3,
    ) -> Result<Self> {
        let cuboid = Cuboid::new(center, rotation, half_extents)?;
        let bbox = cuboid_bounding_box(&cuboid.half_extents);
        let core = bbox.rectangle(&cuboid);
        Self::new(
            Shape::Cuboid {
                cuboid,
                model,
                bbox,
                core,
            },
            velocity,
        )
    }

    /// A flat plate (rectangle) with orthonormal in-plane `axes`.
    pub fn plate(
        center: Point3,
        axes: [Vector3; 2],
        half_sizes: [Real; 2],
        velocity: Vector3,
    ) -> Result<Self> {
        let rect = Rectangle::new(center, axes, half_sizes)?;
        Self::new(Shape::Plate { rect }, velocity)
    }

    /// The same obstacle with an extra safe distance (m, >= 0).
    pub fn with_safe_distance(mut self, safe_distance: Real) -> Result<Self> {
        check_radius("safe_distance", safe_distance)?;
        self.safe_distance = safe_distance;
        Ok(self)
    }

    /// The same obstacle with an acceleration bound (m/s², >= 0; see
    /// [`accel_bound`](Self::accel_bound)).
    pub fn with_accel_bound(mut self, accel_bound: Real) -> Result<Self> {
        check_radius("accel_bound", accel_bound)?;
        self.accel_bound = accel_bound;
        Ok(self)
    }

    /// The same obstacle with a turn share (in `[0, 1]`; see [`turn`](Self::turn)).
    pub fn with_turn(mut self, turn: Real) -> Result<Self> {
        ensure_finite("turn", turn)?;
        if !(0.0..=1.0).contains(&turn) {
            return Err(RdcbfError::InvalidArgument {
                name: "turn",
                reason: format!("must be in [0, 1], got {turn}"),
            });
        }
        self.turn = turn;
        Ok(self)
    }

    /// The radius added to the core distance: the sphere or capsule radius, `r_e` for a cuboid
    /// through its bounding box, 0 for an exact cuboid or a plate.
    pub fn radius(&self) -> Real {
        match &self.shape {
            Shape::Sphere { radius, .. } | Shape::Capsule { radius, .. } => *radius,
            Shape::Cuboid {
                model: CuboidModel::BoundingBox,
                bbox,
                ..
            } => bbox.r_e,
            Shape::Cuboid { .. } | Shape::Plate { .. } => 0.0,
        }
    }

    /// A sphere containing the obstacle: `(centre, radius)`.
    pub fn bounding_sphere(&self) -> (Point3, Real) {
        match &self.shape {
            Shape::Sphere { center, radius } => (*center, *radius),
            Shape::Capsule { a, b, radius } => {
                (nalgebra::center(a, b), 0.5 * (b - a).norm() + radius)
            }
            Shape::Cuboid { cuboid, .. } => (cuboid.center, cuboid.half_extents.norm()),
            Shape::Plate { rect } => (
                rect.center,
                (rect.half_sizes[0].powi(2) + rect.half_sizes[1].powi(2)).sqrt(),
            ),
        }
    }

    /// The obstacle's reference position: the centre of the sphere, of the capsule's axis, of
    /// the cuboid or of the plate.
    pub fn position(&self) -> Point3 {
        match &self.shape {
            Shape::Sphere { center, .. } => *center,
            Shape::Capsule { a, b, .. } => nalgebra::center(a, b),
            Shape::Cuboid { cuboid, .. } => cuboid.center,
            Shape::Plate { rect } => rect.center,
        }
    }

    /// The same obstacle moved so that its [`position`](Self::position) is `position`, with a
    /// new measured velocity (shape, orientation and safe distance unchanged).
    ///
    /// # Example
    /// ```
    /// use rdcbf::obstacle::Obstacle;
    /// use rdcbf::math::{Point3, Vector3};
    /// let o = Obstacle::capsule(Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 1.0), 0.1, Vector3::zeros()).unwrap();
    /// let m = o.moved_to(&Point3::new(1.0, 0.0, 0.5), &Vector3::x()).unwrap();
    /// assert_eq!(m.position(), Point3::new(1.0, 0.0, 0.5));
    /// assert!(o.moved_to(&Point3::new(f64::NAN, 0.0, 0.0), &Vector3::x()).is_err());
    /// ```
    pub fn moved_to(&self, position: &Point3, velocity: &Vector3) -> Result<Self> {
        ensure_all_finite("position", position.coords.iter())?;
        ensure_all_finite("velocity", velocity.iter())?;
        let offset = position - self.position();
        let shape = match self.shape {
            Shape::Sphere { center, radius } => Shape::Sphere {
                center: center + offset,
                radius,
            },
            Shape::Capsule { a, b, radius } => Shape::Capsule {
                a: a + offset,
                b: b + offset,
                radius,
            },
            Shape::Cuboid {
                cuboid,
                model,
                bbox,
                core,
            } => Shape::Cuboid {
                cuboid: cuboid.translated(&offset),
                model,
                bbox,
                core: core.translated(&offset),
            },
            Shape::Plate { rect } => Shape::Plate {
                rect: rect.translated(&offset),
            },
        };
        Ok(Self {
            shape,
            velocity: *velocity,
            ..*self
        })
    }

    /// Closest points between the segment `p0`-`p1` and the obstacle's core shape (the centre
    /// point, the axis segment, the box or its rectangle R2, the plate) moved by `offset`.
    /// The obstacle's [`radius`](Self::radius) is not subtracted.
    pub fn closest_to_segment(&self, p0: &Point3, p1: &Point3, offset: &Vector3) -> SegmentShape {
        match &self.shape {
            Shape::Sphere { center, .. } => {
                let c = center + offset;
                let r = closest_points_point_segment(&c, p0, p1);
                SegmentShape {
                    d2: r.d2,
                    xi: r.xi,
                    point_on_segment: r.point_on_segment,
                    point_on_shape: c,
                }
            }
            Shape::Capsule { a, b, .. } => {
                let r = closest_points_segment_segment(p0, p1, &(a + offset), &(b + offset));
                SegmentShape {
                    d2: r.d2,
                    xi: r.xi,
                    point_on_segment: r.point_a,
                    point_on_shape: r.point_b,
                }
            }
            Shape::Cuboid {
                cuboid,
                model: CuboidModel::Exact,
                ..
            } => closest_points_segment_cuboid(p0, p1, &cuboid.translated(offset)),
            Shape::Cuboid {
                model: CuboidModel::BoundingBox,
                core,
                ..
            } => closest_points_segment_rectangle(p0, p1, &core.translated(offset)),
            Shape::Plate { rect } => {
                closest_points_segment_rectangle(p0, p1, &rect.translated(offset))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::closest_points_segment_cuboid_bounding;

    #[test]
    fn bounding_box_query_equals_the_geometry_module_after_subtracting_r_e() {
        let rot = crate::math::Rotation3::from_euler_angles(0.2, 0.4, -0.3);
        let o = Obstacle::cuboid(
            Point3::new(0.5, 0.2, 0.4),
            *rot.matrix(),
            Vector3::new(0.4, 0.2, 0.05),
            CuboidModel::BoundingBox,
            Vector3::zeros(),
        )
        .unwrap();
        let Shape::Cuboid { cuboid, bbox, .. } = o.shape else {
            panic!("not a cuboid")
        };
        let (p0, p1) = (Point3::new(-1.0, 0.0, 1.0), Point3::new(1.0, 0.5, 1.2));
        let core = o.closest_to_segment(&p0, &p1, &Vector3::zeros());
        let swept = closest_points_segment_cuboid_bounding(&p0, &p1, &cuboid, &bbox);
        let expected = (core.d2.sqrt() - o.radius()).max(0.0).powi(2);
        assert!((swept.d2 - expected).abs() < 1e-12);
    }

    #[test]
    fn offset_moves_the_obstacle() {
        let o = Obstacle::sphere(Point3::new(1.0, 0.0, 0.0), 0.1, Vector3::zeros()).unwrap();
        let (p0, p1) = (Point3::new(0.0, -1.0, 0.0), Point3::new(0.0, 1.0, 0.0));
        let near = o.closest_to_segment(&p0, &p1, &Vector3::new(-0.5, 0.0, 0.0));
        assert!((near.d2 - 0.25).abs() < 1e-15);
        assert!(o.with_safe_distance(-0.1).is_err());
    }

    #[test]
    fn bounding_spheres_contain_the_shapes() {
        let c = Obstacle::capsule(
            Point3::origin(),
            Point3::new(0.0, 0.0, 1.0),
            0.2,
            Vector3::zeros(),
        )
        .unwrap();
        let (centre, r) = c.bounding_sphere();
        assert!((centre.z - 0.5).abs() < 1e-15 && (r - 0.7).abs() < 1e-15);
    }
}
