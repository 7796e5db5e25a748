//! Type aliases so that algorithm code reads like the paper.
//!
//! Everything is `f64` and 3D. Points and vectors are different types: an isometry moves a
//! [`Point3`] (translation and rotation) but only rotates a [`Vector3`].

/// The scalar type of the whole crate.
pub type Real = f64;
/// A position in space.
pub type Point3 = nalgebra::Point3<Real>;
/// A displacement, direction, velocity or gradient in space.
pub type Vector3 = nalgebra::Vector3<Real>;
/// A 3x3 matrix (rotation matrices are `Rotation3`).
pub type Matrix3 = nalgebra::Matrix3<Real>;
/// A rotation in space.
pub type Rotation3 = nalgebra::Rotation3<Real>;
/// A unit quaternion (MuJoCo's orientation convention is `w, x, y, z`).
pub type UnitQuaternion = nalgebra::UnitQuaternion<Real>;
/// A rigid motion (rotation then translation).
pub type Isometry3 = nalgebra::Isometry3<Real>;

/// Degrees of freedom of the robot (2 base slides + 6 arm hinges); also the size of `u`.
pub const NDOF: usize = 8;
/// A joint-space vector (`q`, `qdot`, `u`, `d_hat`).
pub type VectorN = nalgebra::SVector<Real, NDOF>;
/// The Jacobian of a point: world velocity = `J * qdot`.
pub type Jacobian = nalgebra::SMatrix<Real, 3, NDOF>;
