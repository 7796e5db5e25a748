//! Forward kinematics with MuJoCo's semantics (`mj_kinematics` in `engine_core_smooth.c`) and
//! the translational Jacobian of a point attached to a body.
//!
//! For each body in tree order, starting from its parent's world pose:
//!
//! ```text
//! xquat = parent_xquat * body_quat
//! xpos  = parent_xpos + parent_xmat * body_pos
//! for each joint of the body, in order:
//!     xaxis   = xmat * jnt_axis          (before this joint moves the body)
//!     xanchor = xpos + xmat * jnt_pos    (likewise)
//!     slide:  xpos += xaxis * (q - qpos0)
//!     hinge:  xquat = xquat * quat(jnt_axis, q - qpos0);  xpos = xanchor - xmat_new * jnt_pos
//! xquat is normalised once per body.
//! ```
//!
//! A hinge keeps its own axis and anchor fixed; a slide's recorded anchor is where the body
//! was before the slide moved it (as in MuJoCo, it matters to nothing below).

use nalgebra::{Translation3, Unit};

use super::model::{JointKind, RobotModel};
use crate::error::{ensure_all_finite, RdcbfError, Result};
use crate::math::{Isometry3, Jacobian, Matrix3, Point3, UnitQuaternion, Vector3, VectorN};

/// Preallocated results of [`RobotModel::forward`]: world poses of the bodies, world anchors and
/// axes of the joints (by global joint index), world endpoints of the capsules.
#[derive(Debug, Clone, PartialEq)]
pub struct FkState {
    body_poses: Vec<Isometry3>,
    /// The rotation matrices of `body_poses`, for rotating vectors.
    body_rotations: Vec<Matrix3>,
    joint_anchors: Vec<Point3>,
    joint_axes: Vec<Vector3>,
    capsule_segments: Vec<[Point3; 2]>,
}

impl FkState {
    /// Allocates the state for `model` and fills it with the kinematics at `q = 0`.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
    /// let model = ur5e_on_holonomic_base();
    /// let state = FkState::new(&model);
    /// assert_eq!(state.body_poses().len(), model.n_bodies());
    /// ```
    pub fn new(model: &RobotModel) -> Self {
        let mut state = Self {
            body_poses: Vec::new(),
            body_rotations: Vec::new(),
            joint_anchors: Vec::new(),
            joint_axes: Vec::new(),
            capsule_segments: Vec::new(),
        };
        model.forward_finite(&VectorN::zeros(), &mut state);
        state
    }

    /// World pose of each body (maps body coordinates to world coordinates).
    pub fn body_poses(&self) -> &[Isometry3] {
        &self.body_poses
    }

    /// World pose of one body, `None` if out of range.
    pub fn body_pose(&self, body: usize) -> Option<&Isometry3> {
        self.body_poses.get(body)
    }

    /// World anchor of each joint (MuJoCo `xanchor`), by global joint index.
    pub fn joint_anchors(&self) -> &[Point3] {
        &self.joint_anchors
    }

    /// World unit axis of each joint (MuJoCo `xaxis`), by global joint index.
    pub fn joint_axes(&self) -> &[Vector3] {
        &self.joint_axes
    }

    /// World endpoints `[p0, p1]` of each capsule.
    pub fn capsule_segments(&self) -> &[[Point3; 2]] {
        &self.capsule_segments
    }

    /// Whether the buffers have the sizes `model` needs.
    fn fits(&self, model: &RobotModel) -> bool {
        self.body_poses.len() == model.bodies.len()
            && self.body_rotations.len() == model.bodies.len()
            && self.joint_anchors.len() == model.joints.len()
            && self.joint_axes.len() == model.joints.len()
            && self.capsule_segments.len() == model.capsules.len()
    }

    /// Resizes the buffers for `model` (allocates only when the sizes differ).
    fn fit(&mut self, model: &RobotModel) {
        if !self.fits(model) {
            let origin = Point3::origin();
            self.body_poses
                .resize(model.bodies.len(), Isometry3::identity());
            self.body_rotations
                .resize(model.bodies.len(), Matrix3::identity());
            self.joint_anchors.resize(model.joints.len(), origin);
            self.joint_axes.resize(model.joints.len(), Vector3::zeros());
            self.capsule_segments
                .resize(model.capsules.len(), [origin, origin]);
        }
    }
}

impl RobotModel {
    /// Computes the world poses of all bodies, the world anchors and axes of all joints and
    /// the world endpoints of all capsules at configuration `q`.
    ///
    /// Allocation-free when `state` was made by [`FkState::new`] for this model (a state made
    /// for another model is resized first).
    ///
    /// # Arguments
    /// * `q` - joint values, indexed by [`JointSpec::dof`](super::JointSpec::dof).
    /// * `state` - overwritten with the results.
    ///
    /// # Returns
    /// `Err(NonFinite)` naming `q` (and `state` untouched) if `q` has a NaN or infinite entry.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
    /// use rdcbf::math::VectorN;
    /// let model = ur5e_on_holonomic_base();
    /// let mut state = FkState::new(&model);
    /// let mut q = VectorN::zeros();
    /// q[0] = 1.5; // base x
    /// model.forward(&q, &mut state).unwrap();
    /// let base = model.body_index("base").unwrap();
    /// assert!((state.body_poses()[base].translation.x - 1.5).abs() < 1e-15);
    /// ```
    pub fn forward(&self, q: &VectorN, state: &mut FkState) -> Result<()> {
        ensure_all_finite("q", q.iter())?;
        self.forward_finite(q, state);
        Ok(())
    }

    /// [`forward`](Self::forward) without the finiteness check.
    ///
    /// Orientations are composed as quaternions (they are the output), while vectors are
    /// rotated by each body's rotation matrix, formed once per body: the children's offsets
    /// and the capsule endpoints cost a matrix-vector product each instead of a quaternion
    /// sandwich. Joints with a zero anchor (the usual case) skip the anchor's rotations.
    fn forward_finite(&self, q: &VectorN, state: &mut FkState) {
        state.fit(self);
        for (b, body) in self.bodies.iter().enumerate() {
            let parent = body.parent.and_then(|p| {
                let pose = state.body_poses.get(p)?;
                Some((pose, state.body_rotations.get(p)?))
            });
            let (mut pos, mut quat) = match parent {
                Some((pose, rotation)) => (
                    pose.translation.vector + rotation * body.pos,
                    pose.rotation * body.quat,
                ),
                None => (body.pos, body.quat),
            };
            let (start, end) = (self.joint_start[b], self.joint_start[b + 1]);
            for j in start..end {
                let joint = &self.joints[j];
                let axis = quat * joint.axis;
                let at_origin = joint.anchor == Vector3::zeros();
                let anchor = if at_origin {
                    pos
                } else {
                    pos + quat * joint.anchor
                };
                let delta = q[joint.dof] - joint.qpos0;
                match joint.kind {
                    JointKind::Slide => pos += axis * delta,
                    JointKind::Hinge => {
                        // The axis was normalised when the model was built.
                        let local = UnitQuaternion::from_axis_angle(
                            &Unit::new_unchecked(joint.axis),
                            delta,
                        );
                        quat *= local;
                        // A hinge through the body origin leaves the origin in place.
                        if !at_origin {
                            pos = anchor - quat * joint.anchor;
                        }
                    }
                }
                state.joint_anchors[j] = Point3::from(anchor);
                state.joint_axes[j] = axis;
            }
            quat.renormalize();
            state.body_rotations[b] = *quat.to_rotation_matrix().matrix();
            state.body_poses[b] = Isometry3::from_parts(Translation3::from(pos), quat);
        }
        for (c, capsule) in self.capsules.iter().enumerate() {
            let (Some(pose), Some(rotation)) = (
                state.body_poses.get(capsule.body),
                state.body_rotations.get(capsule.body),
            ) else {
                continue;
            };
            let t = &pose.translation.vector;
            state.capsule_segments[c] = [
                Point3::from(rotation * capsule.p0.coords + t),
                Point3::from(rotation * capsule.p1.coords + t),
            ];
        }
    }

    /// The translational Jacobian of a point rigidly attached to `body`: the point's world
    /// velocity is `out * qdot`.
    ///
    /// Column `dof` of each joint on the path world -> `body` is `xaxis x (p - xanchor)` for a
    /// hinge and `xaxis` for a slide; all other columns are zero. This equals MuJoCo's
    /// `mj_jac` (translational part).
    ///
    /// # Arguments
    /// * `state` - the kinematics from [`forward`](Self::forward) at the current `q`.
    /// * `body` - the body the point moves with.
    /// * `point` - the point, in world coordinates.
    /// * `out` - overwritten with the 3 x NDOF Jacobian.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` naming `body` if it is out of range, `Err(Shape)` naming `state`
    /// if `state` was not computed for this model; `out` is untouched then.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
    /// use rdcbf::math::{Jacobian, Point3};
    /// let model = ur5e_on_holonomic_base();
    /// let state = FkState::new(&model);
    /// let mut jac = Jacobian::zeros();
    /// let base = model.body_index("base").unwrap();
    /// model.point_jacobian(&state, base, &Point3::new(0.1, 0.2, 0.3), &mut jac).unwrap();
    /// // The base only moves with the two slides: x and y.
    /// assert_eq!(jac.column(0).as_slice(), &[1.0, 0.0, 0.0]);
    /// assert_eq!(jac.column(1).as_slice(), &[0.0, 1.0, 0.0]);
    /// assert_eq!(jac.columns(2, 6).norm(), 0.0);
    /// ```
    pub fn point_jacobian(
        &self,
        state: &FkState,
        body: usize,
        point: &Point3,
        out: &mut Jacobian,
    ) -> Result<()> {
        self.check_state(state)?;
        if body >= self.bodies.len() {
            return Err(RdcbfError::InvalidArgument {
                name: "body",
                reason: format!(
                    "body {body} out of range, the model has {}",
                    self.n_bodies()
                ),
            });
        }
        out.fill(0.0);
        for &j in self.chain_joints(body) {
            let joint = &self.joints[j];
            let axis = &state.joint_axes[j];
            let column = match joint.kind {
                JointKind::Slide => *axis,
                JointKind::Hinge => axis.cross(&(point - state.joint_anchors[j])),
            };
            out.set_column(joint.dof, &column);
        }
        Ok(())
    }

    /// The world endpoints of a capsule, from `state`.
    ///
    /// # Returns
    /// `(p0, p1)`, or `Err(InvalidArgument)` naming `capsule` if it is out of range,
    /// `Err(Shape)` naming `state` if `state` was not computed for this model.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::{ur5e_on_holonomic_base, FkState};
    /// let model = ur5e_on_holonomic_base();
    /// let state = FkState::new(&model);
    /// let c = model.capsule_index("forearm").unwrap();
    /// let (p0, p1) = model.capsule_endpoints(&state, c).unwrap();
    /// assert!(((p1 - p0).norm() - 0.3922).abs() < 1e-12);
    /// ```
    pub fn capsule_endpoints(&self, state: &FkState, capsule: usize) -> Result<(Point3, Point3)> {
        self.check_state(state)?;
        match state.capsule_segments.get(capsule) {
            Some([p0, p1]) => Ok((*p0, *p1)),
            None => Err(RdcbfError::InvalidArgument {
                name: "capsule",
                reason: format!(
                    "capsule {capsule} out of range, the model has {}",
                    self.n_capsules()
                ),
            }),
        }
    }

    /// `Err(Shape)` if `state` does not have this model's sizes.
    fn check_state(&self, state: &FkState) -> Result<()> {
        if state.fits(self) {
            Ok(())
        } else {
            Err(RdcbfError::Shape {
                name: "state",
                expected: format!(
                    "(bodies, joints, capsules) = ({}, {}, {})",
                    self.n_bodies(),
                    self.n_joints(),
                    self.n_capsules()
                ),
                got: format!(
                    "({}, {}, {})",
                    state.body_poses.len(),
                    state.joint_anchors.len(),
                    state.capsule_segments.len()
                ),
            })
        }
    }
}
