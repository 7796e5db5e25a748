//! Closest points between the robot's segments and obstacle primitives (paper section III-A).
//!
//! Every query returns the squared distance, the closest point on each side and the segment
//! parameter(s) in `[0, 1]`. Gradients follow from the closest points (see [`distance_gradient`]),
//! so no query needs derivative code of its own.
//!
//! | query | file | paper |
//! |---|---|---|
//! | [`closest_points_point_segment`] | `point_segment.rs` | assumed known |
//! | [`closest_points_segment_segment`] | `segment_segment.rs` | Algorithm 1 |
//! | [`closest_points_segment_rectangle`] | `segment_rectangle.rs` | Algorithm 2 (made exact) |
//! | [`closest_points_segment_cuboid`] | `segment_cuboid.rs` | six rectangles |
//! | [`closest_points_segment_cuboid_bounding`] | `bounding_box.rs` | bounding box, eq. BoundingV |

mod bounding_box;
mod gradient;
mod point_segment;
mod segment_cuboid;
mod segment_rectangle;
mod segment_segment;
mod shapes;

pub use bounding_box::{
    closest_points_segment_cuboid_bounding, cuboid_bounding_box, CuboidBoundingBox,
};
pub use gradient::{distance_gradient, DistanceGradient};
pub use point_segment::{closest_points_point_segment, PointSegment};
pub use segment_cuboid::closest_points_segment_cuboid;
pub use segment_rectangle::{closest_points_segment_rectangle, SegmentShape};
pub use segment_segment::{closest_points_segment_segment, SegmentSegment, PARALLEL_TOLERANCE};
pub use shapes::{Cuboid, Rectangle, ORTHONORMAL_TOLERANCE};
