//! The reference robot of the Rust tests and benchmarks: a UR5e arm (standard DH parameters)
//! on a holonomic base with slide x and slide y joints and no yaw. Dof order
//! `q = [x, y, j1, .., j6]`.
//!
//! The DH chain is written the way MuJoCo stores a model: body `k` (moved by joint `k`) sits in
//! the frame of body `k - 1` at the fixed transform `Tz(d_{k-1}) Tx(a_{k-1}) Rx(alpha_{k-1})`
//! of DH row `k - 1`, and joint `k` is a hinge about its own z axis through its origin. So body
//! `k`'s frame is DH frame `k - 1` turned by `theta_k`, and the fixed `flange` body is DH frame 6.
//! The environment's MJCF is the source of truth at run time; this model only has to be a
//! plausible robot of the same kind.

use super::model::{BodySpec, CapsuleSpec, JointKind, JointSpec, RobotModel};
use crate::math::{Point3, Real, UnitQuaternion, Vector3};

/// One row of a standard (distal) Denavit-Hartenberg table:
/// `T = Rz(theta) Tz(d) Tx(a) Rx(alpha)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// Offset along the previous z axis (m).
    pub d: Real,
    /// Length along the new x axis (m).
    pub a: Real,
    /// Twist about the new x axis (rad).
    pub alpha: Real,
}

/// The UR5e's standard DH parameters (theta offsets are all zero).
pub const UR5E_DH: [DhRow; 6] = [
    DhRow {
        d: 0.1625,
        a: 0.0,
        alpha: std::f64::consts::FRAC_PI_2,
    },
    DhRow {
        d: 0.0,
        a: -0.425,
        alpha: 0.0,
    },
    DhRow {
        d: 0.0,
        a: -0.3922,
        alpha: 0.0,
    },
    DhRow {
        d: 0.1333,
        a: 0.0,
        alpha: std::f64::consts::FRAC_PI_2,
    },
    DhRow {
        d: 0.0997,
        a: 0.0,
        alpha: -std::f64::consts::FRAC_PI_2,
    },
    DhRow {
        d: 0.0996,
        a: 0.0,
        alpha: 0.0,
    },
];

/// Where the arm's DH frame 0 sits in the base body frame (on top of the base box, ahead of
/// its centre), in metres.
pub const ARM_MOUNT: [Real; 3] = [0.15, 0.0, 0.4];

/// Centre of the base box in the base body frame (the body origin is on the floor).
pub const BASE_BOX_CENTER: [Real; 3] = [0.0, 0.0, 0.225];

/// Half extents of the base box (0.6 x 0.5 x 0.35 m).
pub const BASE_BOX_HALF_EXTENTS: [Real; 3] = [0.3, 0.25, 0.175];

/// Radius of each of the four capsules along x that together cover the base box.
pub const BASE_CAPSULE_RADIUS: Real = 0.16;

/// Link capsule radii: shoulder, upper arm, forearm, wrist 1, wrist 2, wrist 3.
const LINK_RADII: [Real; 6] = [0.075, 0.06, 0.05, 0.045, 0.045, 0.04];
/// Link capsule names, in the order of [`LINK_RADII`].
const LINK_CAPSULES: [&str; 6] = [
    "shoulder",
    "upper_arm",
    "forearm",
    "wrist_1",
    "wrist_2",
    "wrist_3",
];
/// Arm body names, body `k` carrying joint `k`.
const ARM_BODIES: [&str; 6] = [
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
];
/// The gripper capsule on the flange: from `GRIPPER_START` to `GRIPPER_END` along the flange's
/// z axis, with radius `GRIPPER_RADIUS`.
const GRIPPER_START: Real = 0.02;
const GRIPPER_END: Real = 0.16;
const GRIPPER_RADIUS: Real = 0.045;

/// The holonomic-base UR5e model (see the module docs): bodies `base`, `shoulder_link`,
/// `upper_arm_link`, `forearm_link`, `wrist_1_link`, `wrist_2_link`, `wrist_3_link`, `flange`;
/// capsules `base_0` .. `base_3` (covering the base box), one per arm link along its DH
/// offset (`shoulder`, `upper_arm`, `forearm`, `wrist_1`, `wrist_2`, `wrist_3`) and `gripper`.
///
/// # Example
/// ```
/// use rdcbf::kinematics::ur5e_on_holonomic_base;
/// use rdcbf::math::NDOF;
/// let model = ur5e_on_holonomic_base();
/// assert_eq!(model.n_joints(), NDOF);
/// assert_eq!(model.n_bodies(), 8);
/// assert_eq!(model.n_capsules(), 11);
/// ```
pub fn ur5e_on_holonomic_base() -> RobotModel {
    let slide = |axis: Vector3, dof: usize| JointSpec {
        kind: JointKind::Slide,
        axis,
        anchor: Vector3::zeros(),
        qpos0: 0.0,
        dof,
    };
    let hinge_z = |dof: usize| JointSpec {
        kind: JointKind::Hinge,
        axis: Vector3::z(),
        anchor: Vector3::zeros(),
        qpos0: 0.0,
        dof,
    };
    let mut bodies = vec![BodySpec {
        name: "base".into(),
        parent: None,
        pos: Vector3::zeros(),
        quat: UnitQuaternion::identity(),
        joints: vec![slide(Vector3::x(), 0), slide(Vector3::y(), 1)],
    }];
    // Body k + 1 (arm body k) is placed by DH row k - 1; the first arm body by the mount.
    for (k, name) in ARM_BODIES.iter().enumerate() {
        let (pos, quat) = match k.checked_sub(1).and_then(|r| UR5E_DH.get(r)) {
            Some(row) => dh_fixed_transform(row),
            None => (Vector3::from(ARM_MOUNT), UnitQuaternion::identity()),
        };
        bodies.push(BodySpec {
            name: (*name).into(),
            parent: Some(k),
            pos,
            quat,
            joints: vec![hinge_z(k + 2)],
        });
    }
    let (flange_pos, flange_quat) = dh_fixed_transform(&UR5E_DH[5]);
    bodies.push(BodySpec {
        name: "flange".into(),
        parent: Some(ARM_BODIES.len()),
        pos: flange_pos,
        quat: flange_quat,
        joints: vec![],
    });

    let mut capsules = base_capsules();
    for (k, row) in UR5E_DH.iter().enumerate() {
        capsules.push(CapsuleSpec {
            name: LINK_CAPSULES[k].into(),
            body: k + 1,
            p0: Point3::origin(),
            p1: Point3::new(row.a, 0.0, row.d),
            radius: LINK_RADII[k],
        });
    }
    capsules.push(CapsuleSpec {
        name: "gripper".into(),
        body: bodies.len() - 1,
        p0: Point3::new(0.0, 0.0, GRIPPER_START),
        p1: Point3::new(0.0, 0.0, GRIPPER_END),
        radius: GRIPPER_RADIUS,
    });
    RobotModel::assemble(bodies, capsules)
}

/// The fixed part `Tz(d) Tx(a) Rx(alpha)` of a DH row as a body position and quaternion.
fn dh_fixed_transform(row: &DhRow) -> (Vector3, UnitQuaternion) {
    (
        Vector3::new(row.a, 0.0, row.d),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha),
    )
}

/// Four capsules along x on a 2 x 2 grid in the (y, z) cross-section of the base box. Each
/// cross-section cell is covered by its capsule's disc (radius >= half the cell diagonal) and
/// the segment ends are pulled in so that the caps still reach the box's corners.
fn base_capsules() -> Vec<CapsuleSpec> {
    let [hx, hy, hz] = BASE_BOX_HALF_EXTENTS;
    let [cx, cy, cz] = BASE_BOX_CENTER;
    let (oy, oz) = (hy / 2.0, hz / 2.0);
    // Distance in the cross-section from a capsule axis to the far corner of its cell.
    let reach = (oy * oy + oz * oz).sqrt();
    let inset = (BASE_CAPSULE_RADIUS * BASE_CAPSULE_RADIUS - reach * reach)
        .max(0.0)
        .sqrt();
    let ex = (hx - inset).max(0.0);
    let mut capsules = Vec::with_capacity(4);
    for (i, (sy, sz)) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)]
        .into_iter()
        .enumerate()
    {
        let (y, z) = (cy + sy * oy, cz + sz * oz);
        capsules.push(CapsuleSpec {
            name: format!("base_{i}"),
            body: 0,
            p0: Point3::new(cx - ex, y, z),
            p1: Point3::new(cx + ex, y, z),
            radius: BASE_CAPSULE_RADIUS,
        });
    }
    capsules
}
