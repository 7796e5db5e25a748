//! Closest points between the robot's segments and obstacle primitives (paper section III-A).
//!
//! Every query returns the squared distance, the closest point on each side and the segment
//! parameter(s) in `[0, 1]`. Gradients follow from the closest points (see [`gradient`]), so no
//! query needs derivative code of its own.

mod shapes;

pub use shapes::{Cuboid, Rectangle, ORTHONORMAL_TOLERANCE};
