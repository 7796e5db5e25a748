//! Forward kinematics of the robot as a joint tree built from data, with MuJoCo's semantics.
//!
//! Python fills a [`RobotModel`] once from a loaded `MjModel` (`body_parentid`, `body_pos`,
//! `body_quat`, `jnt_type`, `jnt_axis`, `jnt_pos`, `qpos0` and the capsule geoms); the filter
//! then calls [`RobotModel::forward`] every control step and reads capsule endpoints and point
//! Jacobians from the [`FkState`]. [`ur5e_on_holonomic_base`] is the model the Rust tests and
//! benchmarks use.
//!
//! # Example
//! ```
//! use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
//! use rdcbf::math::{Jacobian, VectorN};
//! let model = ur5e_on_holonomic_base();
//! let mut state = FkState::new(&model);
//! model.forward(&VectorN::from_element(0.3), &mut state).unwrap();
//! let gripper = model.capsule_index("gripper").unwrap();
//! let (_, tip) = model.capsule_endpoints(&state, gripper).unwrap();
//! let mut jac = Jacobian::zeros();
//! model
//!     .point_jacobian(&state, model.capsules()[gripper].body, &tip, &mut jac)
//!     .unwrap();
//! // Moving the base along x moves the tip along x.
//! assert_eq!(jac.column(0).as_slice(), &[1.0, 0.0, 0.0]);
//! ```

mod forward;
mod model;
mod ur5e;

pub use forward::FkState;
pub use model::{
    BodySpec, CapsuleSpec, JointKind, JointSpec, RobotModel, MIN_AXIS_NORM,
    QUATERNION_NORM_TOLERANCE,
};
pub use ur5e::{
    ur5e_on_holonomic_base, DhRow, ARM_MOUNT, BASE_BOX_CENTER, BASE_BOX_HALF_EXTENTS,
    BASE_CAPSULE_RADIUS, UR5E_DH,
};
