//! The barrier terms of DESIGN.md: for every constraint its safety function `h`, the gradient
//! `dh/dq` (a row of the QP), `dh/dp` for obstacles, and `phi` per variant, so that the QP
//! constraint reads `dh/dq . u >= -phi`.

use crate::kinematics::{FkState, JointKind, RobotModel};
use crate::math::{Point3, Real, Vector3, VectorN};
use crate::params::FilterParams;

/// `w . J(point)` for a point attached to `body`: the gradient, with respect to `q`, of
/// `w . p` where `p` moves with the body. Adds into `out` (the caller zeroes it).
///
/// This is the product of a 3-vector with the point Jacobian, computed column by column from
/// the joint axes and anchors of `fk` without forming the Jacobian.
pub fn add_point_gradient(
    model: &RobotModel,
    fk: &FkState,
    body: usize,
    point: &Point3,
    w: &Vector3,
    out: &mut VectorN,
) {
    let (axes, anchors) = (fk.joint_axes(), fk.joint_anchors());
    let joints = model.joints();
    for &j in model.chain_joints(body) {
        let joint = &joints[j];
        let axis = &axes[j];
        out[joint.dof] += match joint.kind {
            JointKind::Slide => w.dot(axis),
            // w . (axis x (p - anchor)) = axis . ((p - anchor) x w)
            JointKind::Hinge => axis.dot(&(point - anchors[j]).cross(w)),
        };
    }
}

/// The terms of one obstacle barrier `h = D - R^2` at the closest points `a` (on the link) and
/// `b` (on the obstacle), with `r = a - b`: `dD/da = 2 r` and `dD/dp = -2 r`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleTerms {
    /// `h` (m²).
    pub h: Real,
    /// `dh/dq`.
    pub dh_dq: VectorN,
    /// `dh/dp`, the gradient with respect to the obstacle's translation.
    pub dh_dp: Vector3,
}

/// `phi` of a constraint with gradient `dh_dq`, according to the variant:
///
/// ```text
/// phi = gamma h
///     + dh/dp . v_hat                                            (dynamic variants)
///     + dh/dq . d_hat - omega1^2 / (2 mu beta)
///       - beta |dh/dq|^2 / (4 alpha - 2 mu - 2 gamma)             (r1cbf, rdcbf)
///     - |dh/dp|_1 eps_v                                          (r2cbf, rdcbf)
/// ```
///
/// `obstacle` is `Some((dh/dp, v_hat, eps_v))` for obstacle barriers and `None` for barriers
/// that do not depend on an obstacle (joint limits, self-collision, floor).
pub fn phi(
    params: &FilterParams,
    h: Real,
    dh_dq: &VectorN,
    obstacle: Option<(&Vector3, &Vector3, Real)>,
    d_hat: &VectorN,
) -> Real {
    let v = params.variant;
    let mut phi = params.gamma * h;
    if let Some((dh_dp, v_hat, eps_v)) = obstacle {
        if v.dynamic() {
            phi += dh_dp.dot(v_hat);
        }
        if v.velocity_error_term() {
            phi -= dh_dp.lp_norm(1) * eps_v;
        }
    }
    if v.disturbance_term() {
        phi += dh_dq.dot(d_hat)
            - params.omega1 * params.omega1 / (2.0 * params.mu * params.beta)
            - params.beta * dh_dq.norm_squared() / params.chi_denominator();
    }
    phi
}
