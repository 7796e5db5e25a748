//! The primitive shapes the distance queries take: rectangles (plates) and cuboids (boxes).
//! Segments are passed as their two endpoints and spheres as a point.

use crate::error::{ensure_all_finite, ensure_finite, RdcbfError, Result};
use crate::math::{Matrix3, Point3, Real, Rotation3, Vector3};

/// How far from orthonormal a caller's axes or rotation may be (Frobenius norm of `RᵀR - I`).
pub const ORTHONORMAL_TOLERANCE: Real = 1e-6;

/// A rectangle in space: `center + s * axes[0] + t * axes[1]` with `|s| <= half_sizes[0]`,
/// `|t| <= half_sizes[1]`. The axes are orthonormal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rectangle {
    /// The rectangle's centre.
    pub center: Point3,
    /// Two orthonormal in-plane directions.
    pub axes: [Vector3; 2],
    /// Half the side lengths along `axes[0]` and `axes[1]` (non-negative).
    pub half_sizes: [Real; 2],
}

impl Rectangle {
    /// Builds a rectangle, checking that the axes are orthonormal and the half sizes finite and
    /// non-negative. Slightly non-orthonormal axes (within [`ORTHONORMAL_TOLERANCE`]) are
    /// re-orthonormalised by Gram-Schmidt.
    ///
    /// # Example
    /// ```
    /// use rdcbf::geometry::Rectangle;
    /// use rdcbf::math::{Point3, Vector3};
    /// let r = Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [1.0, 0.5]).unwrap();
    /// assert_eq!(r.normal(), Vector3::z());
    /// assert!(Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::x()], [1.0, 0.5]).is_err());
    /// ```
    pub fn new(center: Point3, axes: [Vector3; 2], half_sizes: [Real; 2]) -> Result<Self> {
        ensure_all_finite("center", center.coords.iter())?;
        ensure_all_finite("axes", axes[0].iter().chain(axes[1].iter()))?;
        for h in half_sizes {
            ensure_finite("half_sizes", h)?;
            if h < 0.0 {
                return Err(RdcbfError::InvalidArgument {
                    name: "half_sizes",
                    reason: format!("must be >= 0, got {half_sizes:?}"),
                });
            }
        }
        let (n0, n1, dot) = (axes[0].norm(), axes[1].norm(), axes[0].dot(&axes[1]));
        let err = ((n0 - 1.0).powi(2) + (n1 - 1.0).powi(2) + 2.0 * dot * dot).sqrt();
        if err > ORTHONORMAL_TOLERANCE {
            return Err(RdcbfError::InvalidArgument {
                name: "axes",
                reason: format!(
                    "must be orthonormal (|a0| = {n0}, |a1| = {n1}, a0.a1 = {dot}), got {axes:?}"
                ),
            });
        }
        let u = axes[0] / n0;
        let v = axes[1] - u * u.dot(&axes[1]);
        let v = v / v.norm();
        Ok(Self {
            center,
            axes: [u, v],
            half_sizes,
        })
    }

    /// The unit normal `axes[0] x axes[1]`.
    pub fn normal(&self) -> Vector3 {
        self.axes[0].cross(&self.axes[1])
    }

    /// The four corners, in order around the boundary.
    pub fn corners(&self) -> [Point3; 4] {
        let (u, v) = (
            self.axes[0] * self.half_sizes[0],
            self.axes[1] * self.half_sizes[1],
        );
        [
            self.center - u - v,
            self.center + u - v,
            self.center + u + v,
            self.center - u + v,
        ]
    }

    /// The point at in-plane coordinates `(s, t)`.
    pub fn point_at(&self, s: Real, t: Real) -> Point3 {
        self.center + self.axes[0] * s + self.axes[1] * t
    }

    /// The same rectangle moved by `offset`.
    pub fn translated(&self, offset: &Vector3) -> Self {
        Self {
            center: self.center + offset,
            ..*self
        }
    }
}

/// Newton steps for the polar factor: from `1e-6` off SO(3), the error goes 1e-12, 1e-24, then
/// rounding.
const POLAR_NEWTON_STEPS: usize = 4;

/// The rotation closest to `m` (its orthogonal polar factor), for `m` near SO(3).
fn polar_rotation(m: Matrix3) -> Matrix3 {
    let mut r = m;
    for _ in 0..POLAR_NEWTON_STEPS {
        match r.try_inverse() {
            Some(inverse) => r = (r + inverse.transpose()) * 0.5,
            // Unreachable for a matrix that passed the orthonormality check.
            None => break,
        }
    }
    r
}

/// A solid box: `center + rotation * local` with `|local_k| <= half_extents[k]`.
/// The columns of `rotation` are the box axes in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cuboid {
    /// The box's centre.
    pub center: Point3,
    /// Maps box coordinates to world coordinates.
    pub rotation: Rotation3,
    /// Half the side lengths along the box axes (non-negative).
    pub half_extents: Vector3,
}

impl Cuboid {
    /// Builds a cuboid, checking the rotation (orthonormal, determinant +1) and half extents.
    ///
    /// # Example
    /// ```
    /// use rdcbf::geometry::Cuboid;
    /// use rdcbf::math::{Matrix3, Point3, Vector3};
    /// let c = Cuboid::new(Point3::origin(), Matrix3::identity(), Vector3::new(1.0, 0.5, 0.2)).unwrap();
    /// assert_eq!(c.faces().len(), 6);
    /// assert!(Cuboid::new(Point3::origin(), -Matrix3::identity(), Vector3::new(1.0, 0.5, 0.2)).is_err());
    /// ```
    pub fn new(center: Point3, rotation: Matrix3, half_extents: Vector3) -> Result<Self> {
        ensure_all_finite("center", center.coords.iter())?;
        ensure_all_finite("rotation", rotation.iter())?;
        ensure_all_finite("half_extents", half_extents.iter())?;
        if half_extents.iter().any(|&h| h < 0.0) {
            return Err(RdcbfError::InvalidArgument {
                name: "half_extents",
                reason: format!("must be >= 0, got {:?}", half_extents.as_slice()),
            });
        }
        let err = (rotation.transpose() * rotation - Matrix3::identity()).norm();
        if err > ORTHONORMAL_TOLERANCE || rotation.determinant() <= 0.0 {
            return Err(RdcbfError::InvalidArgument {
                name: "rotation",
                reason: format!(
                    "must be a rotation matrix (|RᵀR - I| = {err:e}, det = {}), got {rotation:?}",
                    rotation.determinant()
                ),
            });
        }
        // Project onto SO(3) so that downstream code can rely on exact orthonormality. Newton's
        // iteration for the polar factor, R <- (R + R⁻ᵀ) / 2, starts from the input (within
        // ORTHONORMAL_TOLERANCE of SO(3)) and squares the error each step, so it keeps the
        // caller's rotation to rounding. (An iterative fit started from the identity stopped
        // 1e-7 away for rotations near pi.)
        let rotation = Rotation3::from_matrix_unchecked(polar_rotation(rotation));
        Ok(Self {
            center,
            rotation,
            half_extents,
        })
    }

    /// The box axis `k` (0, 1, 2) in world coordinates.
    pub fn axis(&self, k: usize) -> Vector3 {
        self.rotation.matrix().column(k).into_owned()
    }

    /// A world point in box coordinates.
    pub fn to_local(&self, p: &Point3) -> Vector3 {
        self.rotation.inverse_transform_vector(&(p - self.center))
    }

    /// A box-coordinate point in the world.
    pub fn to_world(&self, local: &Vector3) -> Point3 {
        self.center + self.rotation * local
    }

    /// The six faces as rectangles (outward normals along `±axis(k)`, k = 0, 0, 1, 1, 2, 2).
    pub fn faces(&self) -> [Rectangle; 6] {
        let face = |k: usize, sign: Real| {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            let (ai, aj) = (self.axis(i), self.axis(j));
            // Order the in-plane axes so that axes[0] x axes[1] is the outward normal.
            let axes = if sign > 0.0 { [ai, aj] } else { [aj, ai] };
            let half_sizes = if sign > 0.0 {
                [self.half_extents[i], self.half_extents[j]]
            } else {
                [self.half_extents[j], self.half_extents[i]]
            };
            Rectangle {
                center: self.center + self.axis(k) * (sign * self.half_extents[k]),
                axes,
                half_sizes,
            }
        };
        [
            face(0, 1.0),
            face(0, -1.0),
            face(1, 1.0),
            face(1, -1.0),
            face(2, 1.0),
            face(2, -1.0),
        ]
    }

    /// The same cuboid moved by `offset`.
    pub fn translated(&self, offset: &Vector3) -> Self {
        Self {
            center: self.center + offset,
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faces_have_outward_normals_and_lie_on_the_box() {
        let rot = Rotation3::from_euler_angles(0.3, -0.7, 1.1);
        let c = Cuboid::new(
            Point3::new(1.0, 2.0, 3.0),
            *rot.matrix(),
            Vector3::new(0.5, 0.3, 0.1),
        )
        .unwrap();
        for (f, face) in c.faces().iter().enumerate() {
            let n = face.normal();
            let k = f / 2;
            let sign = if f % 2 == 0 { 1.0 } else { -1.0 };
            assert!((n - c.axis(k) * sign).norm() < 1e-12, "face {f}");
            for corner in face.corners() {
                let local = c.to_local(&corner);
                for a in 0..3 {
                    assert!(local[a].abs() <= c.half_extents[a] + 1e-12);
                }
                assert!((local[k].abs() - c.half_extents[k]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn cuboid_new_keeps_rotations_near_pi() {
        // Regression: the SO(3) projection used to move a 3.1 rad rotation by 1.5e-7.
        for (r, p, y) in [(3.1, 0.0, 0.0), (2.5, -1.0, 3.0), (0.1, 0.2, 0.3)] {
            let rot = Rotation3::from_euler_angles(r, p, y);
            let c = Cuboid::new(Point3::origin(), *rot.matrix(), Vector3::repeat(1.0)).unwrap();
            assert!((c.rotation.matrix() - rot.matrix()).norm() < 1e-15);
        }
        // A slightly non-orthonormal input comes out orthonormal.
        let m = Rotation3::from_euler_angles(3.0, 0.5, -2.0).matrix() * (1.0 + 2e-7);
        let c = Cuboid::new(Point3::origin(), m, Vector3::repeat(1.0)).unwrap();
        let rt_r = c.rotation.matrix().transpose() * c.rotation.matrix();
        assert!((rt_r - Matrix3::identity()).norm() < 1e-15);
    }

    #[test]
    fn rejects_bad_input_naming_the_argument() {
        let e = Rectangle::new(Point3::origin(), [Vector3::x(), Vector3::y()], [-1.0, 1.0])
            .unwrap_err();
        assert!(e.to_string().contains("half_sizes"), "{e}");
        let e = Cuboid::new(
            Point3::new(f64::NAN, 0.0, 0.0),
            Matrix3::identity(),
            Vector3::repeat(1.0),
        )
        .unwrap_err();
        assert!(e.to_string().contains("center"), "{e}");
    }
}
