//! The kinematic tree as data: bodies, their joints and the collision capsules they carry,
//! validated once when the model is built.
//!
//! The fields mirror MuJoCo's `mjModel` (`body_parentid`, `body_pos`, `body_quat`, `jnt_type`,
//! `jnt_axis`, `jnt_pos`, `qpos0`, capsule geoms), so that Python can fill a [`RobotModel`]
//! straight from a loaded MJCF.

use crate::error::{ensure_all_finite, ensure_finite, RdcbfError, Result};
use crate::math::{Point3, Real, UnitQuaternion, Vector3, NDOF};

/// Below this norm a joint axis is treated as zero and rejected (MuJoCo's compiler rejects
/// such axes too before normalising the others).
pub const MIN_AXIS_NORM: Real = 1e-10;

/// How far from 1 the norm of a body quaternion may be before it is rejected; within this
/// tolerance it is renormalised.
pub const QUATERNION_NORM_TOLERANCE: Real = 1e-6;

/// The two one-degree-of-freedom joint types of MuJoCo that the robot uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Translation along the axis (`mjJNT_SLIDE`); `q` in metres.
    Slide,
    /// Rotation about the axis through the anchor (`mjJNT_HINGE`); `q` in radians.
    Hinge,
}

/// One joint of a body, in the body's own frame (MuJoCo `jnt_*` fields).
#[derive(Debug, Clone, PartialEq)]
pub struct JointSpec {
    /// Slide or hinge.
    pub kind: JointKind,
    /// The joint axis in the body frame (`jnt_axis`); normalised by [`RobotModel::new`].
    pub axis: Vector3,
    /// The joint anchor in the body frame (`jnt_pos`); only hinges use it for motion.
    pub anchor: Vector3,
    /// The joint value at which the body sits at its reference pose (`qpos0`, MJCF `ref`).
    pub qpos0: Real,
    /// The index of this joint's coordinate in `q` (and column in the Jacobian), `0..NDOF`.
    pub dof: usize,
}

/// One body of the tree: its fixed pose relative to its parent and its joints, applied in order.
#[derive(Debug, Clone, PartialEq)]
pub struct BodySpec {
    /// The body's name (may be empty; non-empty names must be unique).
    pub name: String,
    /// The parent body's index, smaller than this body's own; `None` for a child of the world.
    pub parent: Option<usize>,
    /// The body's position in the parent frame (`body_pos`).
    pub pos: Vector3,
    /// The body's orientation in the parent frame (`body_quat`).
    pub quat: UnitQuaternion,
    /// The body's joints (`body_jntadr .. body_jntadr + body_jntnum`), applied in this order.
    pub joints: Vec<JointSpec>,
}

/// A collision capsule: the segment `p0 -> p1` in the frame of `body`, swept by `radius`.
#[derive(Debug, Clone, PartialEq)]
pub struct CapsuleSpec {
    /// The capsule's name (may be empty).
    pub name: String,
    /// The index of the body that carries it.
    pub body: usize,
    /// The first endpoint, in the body frame.
    pub p0: Point3,
    /// The second endpoint, in the body frame (may equal `p0`: a sphere).
    pub p1: Point3,
    /// The capsule radius (> 0).
    pub radius: Real,
}

/// A validated kinematic tree with `NDOF` one-dimensional joints and its collision capsules.
///
/// Joints have a global index: bodies in order, then each body's joints in order (the order of
/// MuJoCo's joint ids when the model is filled from an `MjModel`). [`FkState`](super::FkState)
/// stores joint anchors and axes by this index.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// The bodies, with normalised quaternions and axes.
    pub(super) bodies: Vec<BodySpec>,
    /// The capsules.
    pub(super) capsules: Vec<CapsuleSpec>,
    /// All joints in global order.
    pub(super) joints: Vec<JointSpec>,
    /// `joint_start[b] .. joint_start[b + 1]` are the global indices of body `b`'s joints.
    pub(super) joint_start: Vec<usize>,
    /// The global indices of the joints on the path world -> body, for each body, concatenated.
    pub(super) chain: Vec<usize>,
    /// `chain_start[b] .. chain_start[b + 1]` indexes `chain` for body `b`.
    pub(super) chain_start: Vec<usize>,
}

impl RobotModel {
    /// Builds and validates a model.
    ///
    /// # Arguments
    /// * `bodies` - the bodies in tree order: every parent precedes its children.
    /// * `capsules` - the collision capsules, each attached to one body.
    ///
    /// # Returns
    /// The model, with joint axes and body quaternions normalised, or a typed error naming the
    /// offending field (`bodies.parent`, `bodies.name`, `bodies.pos`, `bodies.quat`,
    /// `bodies.joints.axis`, `bodies.joints.anchor`, `bodies.joints.qpos0`,
    /// `bodies.joints.dof`, `capsules.body`, `capsules.p0`, `capsules.p1`, `capsules.radius`):
    /// `NonFinite` for NaN or infinite numbers, `InvalidArgument` otherwise. Every dof
    /// `0..NDOF` must be used by exactly one joint.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::{BodySpec, JointKind, JointSpec, RobotModel};
    /// use rdcbf::math::{UnitQuaternion, Vector3, NDOF};
    /// // A chain of NDOF bodies, each with one hinge about z.
    /// let bodies: Vec<BodySpec> = (0..NDOF)
    ///     .map(|i| BodySpec {
    ///         name: format!("link{i}"),
    ///         parent: i.checked_sub(1),
    ///         pos: Vector3::new(0.0, 0.0, 0.1),
    ///         quat: UnitQuaternion::identity(),
    ///         joints: vec![JointSpec {
    ///             kind: JointKind::Hinge,
    ///             axis: Vector3::z(),
    ///             anchor: Vector3::zeros(),
    ///             qpos0: 0.0,
    ///             dof: i,
    ///         }],
    ///     })
    ///     .collect();
    /// let model = RobotModel::new(bodies.clone(), vec![]).unwrap();
    /// assert_eq!(model.n_bodies(), NDOF);
    /// assert_eq!(model.body_index("link3"), Some(3));
    ///
    /// let mut bad = bodies;
    /// bad[2].joints[0].dof = 1; // dof 1 used twice, dof 2 unused
    /// assert!(RobotModel::new(bad, vec![]).is_err());
    /// ```
    pub fn new(bodies: Vec<BodySpec>, capsules: Vec<CapsuleSpec>) -> Result<Self> {
        let bodies = validate_bodies(bodies)?;
        let capsules = validate_capsules(capsules, bodies.len())?;
        Ok(Self::assemble(bodies, capsules))
    }

    /// Builds the derived index tables from data that is already validated (or valid by
    /// construction, as in [`ur5e_on_holonomic_base`](super::ur5e_on_holonomic_base)).
    /// Never panics: an out-of-range parent contributes an empty chain.
    pub(super) fn assemble(bodies: Vec<BodySpec>, capsules: Vec<CapsuleSpec>) -> Self {
        let mut joints = Vec::new();
        let mut joint_start = Vec::with_capacity(bodies.len() + 1);
        let mut chains: Vec<Vec<usize>> = Vec::with_capacity(bodies.len());
        for body in &bodies {
            joint_start.push(joints.len());
            let mut chain = body
                .parent
                .and_then(|p| chains.get(p))
                .cloned()
                .unwrap_or_default();
            chain.extend(joints.len()..joints.len() + body.joints.len());
            joints.extend(body.joints.iter().cloned());
            chains.push(chain);
        }
        joint_start.push(joints.len());
        let mut chain_start = Vec::with_capacity(bodies.len() + 1);
        let mut chain = Vec::new();
        for c in &chains {
            chain_start.push(chain.len());
            chain.extend_from_slice(c);
        }
        chain_start.push(chain.len());
        Self {
            bodies,
            capsules,
            joints,
            joint_start,
            chain,
            chain_start,
        }
    }

    /// The bodies, in tree order, with normalised quaternions and joint axes.
    pub fn bodies(&self) -> &[BodySpec] {
        &self.bodies
    }

    /// The collision capsules.
    pub fn capsules(&self) -> &[CapsuleSpec] {
        &self.capsules
    }

    /// All joints in global order (bodies in order, then each body's joints in order).
    pub fn joints(&self) -> &[JointSpec] {
        &self.joints
    }

    /// The number of bodies.
    pub fn n_bodies(&self) -> usize {
        self.bodies.len()
    }

    /// The number of capsules.
    pub fn n_capsules(&self) -> usize {
        self.capsules.len()
    }

    /// The number of joints (equal to `NDOF` for a validated model).
    pub fn n_joints(&self) -> usize {
        self.joints.len()
    }

    /// The index of the first body called `name`, if any.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// The index of the first capsule called `name`, if any.
    pub fn capsule_index(&self, name: &str) -> Option<usize> {
        self.capsules.iter().position(|c| c.name == name)
    }

    /// The global indices of the joints that move `body`: those of its ancestors and its own,
    /// from the root down. Empty for an unknown body.
    pub fn chain_joints(&self, body: usize) -> &[usize] {
        match (self.chain_start.get(body), self.chain_start.get(body + 1)) {
            (Some(&s), Some(&e)) => self.chain.get(s..e).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// The number of tree links between two bodies (0 for the same body, 1 for parent and
    /// child, 2 for siblings or grandparent and grandchild). Bodies whose parent is the world
    /// are connected through the world, which counts as a node.
    ///
    /// # Returns
    /// `None` if either index is out of range.
    pub fn tree_distance(&self, a: usize, b: usize) -> Option<usize> {
        let depth = |mut i: usize| -> Option<usize> {
            let mut d = 1;
            while let Some(p) = self.bodies.get(i)?.parent {
                i = p;
                d += 1;
            }
            Some(d)
        };
        // Walk up with `Option<usize>` nodes where `None` is the world.
        let (mut x, mut y) = (Some(a), Some(b));
        let (mut dx, mut dy) = (depth(a)?, depth(b)?);
        let mut links = 0;
        let up = |n: Option<usize>| n.and_then(|i| self.bodies.get(i).and_then(|s| s.parent));
        while dx > dy {
            x = up(x);
            dx -= 1;
            links += 1;
        }
        while dy > dx {
            y = up(y);
            dy -= 1;
            links += 1;
        }
        while x != y {
            x = up(x);
            y = up(y);
            links += 2;
        }
        Some(links)
    }

    /// The capsule pairs to check for self-collision.
    ///
    /// # Arguments
    /// * `exclude_within` - pairs whose bodies are this many tree links apart or fewer are
    ///   left out (0: only capsules on the same body; 1: also parent and child; ...). Capsules
    ///   on the same body are always left out.
    ///
    /// # Returns
    /// The pairs `(i, j)` of capsule indices with `i < j`, in lexicographic order.
    ///
    /// # Example
    /// ```
    /// use rdcbf::kinematics::ur5e_on_holonomic_base;
    /// let model = ur5e_on_holonomic_base();
    /// let adjacent_excluded = model.self_collision_pairs(1);
    /// let two_links_excluded = model.self_collision_pairs(2);
    /// assert!(two_links_excluded.len() < adjacent_excluded.len());
    /// ```
    pub fn self_collision_pairs(&self, exclude_within: usize) -> Vec<(usize, usize)> {
        let mut pairs = Vec::new();
        for (i, ci) in self.capsules.iter().enumerate() {
            for (j, cj) in self.capsules.iter().enumerate().skip(i + 1) {
                if ci.body == cj.body {
                    continue;
                }
                match self.tree_distance(ci.body, cj.body) {
                    Some(links) if links > exclude_within => pairs.push((i, j)),
                    _ => {}
                }
            }
        }
        pairs
    }
}

fn invalid(name: &'static str, reason: String) -> RdcbfError {
    RdcbfError::InvalidArgument { name, reason }
}

/// Checks the bodies and returns them with normalised quaternions and axes.
fn validate_bodies(mut bodies: Vec<BodySpec>) -> Result<Vec<BodySpec>> {
    let mut dof_owner: [Option<(usize, usize)>; NDOF] = [None; NDOF];
    for i in 0..bodies.len() {
        let (before, rest) = bodies.split_at_mut(i);
        let Some(body) = rest.first_mut() else {
            break;
        };
        let label = format!("body {i} (`{}`)", body.name);
        if let Some(p) = body.parent {
            if p >= i {
                return Err(invalid(
                    "bodies.parent",
                    format!("{label} has parent {p}, which does not precede it"),
                ));
            }
        }
        if !body.name.is_empty() && before.iter().any(|b| b.name == body.name) {
            return Err(invalid(
                "bodies.name",
                format!("{label}: the name is used by an earlier body"),
            ));
        }
        ensure_all_finite("bodies.pos", body.pos.iter())?;
        let q = body.quat.quaternion();
        ensure_all_finite("bodies.quat", q.coords.iter())?;
        let norm = q.norm();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(invalid(
                "bodies.quat",
                format!("{label} has a quaternion of norm {norm}, expected 1"),
            ));
        }
        body.quat = UnitQuaternion::from_quaternion(*q);
        for (k, joint) in body.joints.iter_mut().enumerate() {
            ensure_all_finite("bodies.joints.axis", joint.axis.iter())?;
            ensure_all_finite("bodies.joints.anchor", joint.anchor.iter())?;
            ensure_finite("bodies.joints.qpos0", joint.qpos0)?;
            let n = joint.axis.norm();
            if n < MIN_AXIS_NORM {
                return Err(invalid(
                    "bodies.joints.axis",
                    format!(
                        "joint {k} of {label} has a zero axis {:?}",
                        joint.axis.as_slice()
                    ),
                ));
            }
            joint.axis /= n;
            match dof_owner.get_mut(joint.dof) {
                None => {
                    return Err(invalid(
                        "bodies.joints.dof",
                        format!(
                            "joint {k} of {label} has dof {}, expected 0..{NDOF}",
                            joint.dof
                        ),
                    ))
                }
                Some(Some((b, j))) => {
                    return Err(invalid(
                        "bodies.joints.dof",
                        format!(
                        "joint {k} of {label} uses dof {}, already used by joint {j} of body {b}",
                        joint.dof
                    ),
                    ))
                }
                Some(slot) => *slot = Some((i, k)),
            }
        }
    }
    if let Some(missing) = dof_owner.iter().position(Option::is_none) {
        return Err(invalid(
            "bodies.joints.dof",
            format!("dof {missing} is used by no joint; every dof 0..{NDOF} needs exactly one"),
        ));
    }
    Ok(bodies)
}

/// Checks the capsules against the number of bodies.
fn validate_capsules(capsules: Vec<CapsuleSpec>, n_bodies: usize) -> Result<Vec<CapsuleSpec>> {
    for (i, c) in capsules.iter().enumerate() {
        if c.body >= n_bodies {
            return Err(invalid(
                "capsules.body",
                format!(
                    "capsule {i} (`{}`) is on body {}, but there are {n_bodies} bodies",
                    c.name, c.body
                ),
            ));
        }
        ensure_all_finite("capsules.p0", c.p0.coords.iter())?;
        ensure_all_finite("capsules.p1", c.p1.coords.iter())?;
        ensure_finite("capsules.radius", c.radius)?;
        if c.radius <= 0.0 {
            return Err(invalid(
                "capsules.radius",
                format!(
                    "capsule {i} (`{}`) has radius {}, must be > 0",
                    c.name, c.radius
                ),
            ));
        }
    }
    Ok(capsules)
}
