"""The paper's MPC baseline (section IV): an N-step nonlinear program solved by IPOPT (CasADi).

The robot is a single integrator over the prediction step ``dt``, ``q_{k+1} = q_k + dt u_k``;
every robot capsule must keep clear of every obstacle at the obstacle's predicted position
``p + t_k v`` (the measured velocity held constant: the obstacles' motion is part of the model).
The distances are the paper's: point-segment for spheres, Algorithm 1 (segment-segment) for
capsules and Algorithm 2 (segment-rectangle) against the rectangle ``R2`` of the paper's cuboid
bounding box for boxes, written as CasADi ``SX`` expressions so IPOPT gets exact derivatives.

The distance functions and the symbolic forward kinematics are public so that they can be checked
against the native ones (:mod:`safe_env.geometry`, :func:`safe_env.filter.robot_model`).
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import gymnasium
import numpy as np
from numpy.typing import NDArray

from safe_env import geometry
from safe_env.filter import robot_model
from safe_env.planners import GoalPlanner, Planner, VelocityPlanner
from safe_env.robot_model import RobotDescription, quat_to_mat

__all__ = [
    "MpcPlanner",
    "capsule_segments",
    "point_segment_d2",
    "segment_rectangle_d2",
    "segment_segment_d2",
]

FloatArray = NDArray[np.float64]
Sym = Any  # a CasADi SX / MX / DM expression

#: Segments with ``|dA x dB|^2 <= PARALLEL_TOLERANCE |dA|^2 |dB|^2`` are treated as parallel.
PARALLEL_TOLERANCE = 1e-12
#: Squared lengths below this count as zero (a point segment) when dividing by them.
ZERO_LENGTH = 1e-18
#: A rectangle-frame direction component below this counts as "the segment does not move".
STATIC_AXIS = 1e-12
#: Stand-in squared distance of a candidate that does not exist (kept finite for the derivatives).
FAR = 1e6
#: Smoothing length (m) of the terminal distance to the goal.
GOAL_SMOOTHING = 1e-3
#: IPOPT return statuses whose solution is used.
ACCEPTED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

# Columns of the obstacle parameter matrix (one column per obstacle).
_P, _B, _V, _HALF, _VEL, _R = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 11), slice(11, 14), 14
_OBSTACLE_ROWS = 15
#: Obstacle types, in the order of their constraint slots.
_KINDS = ("sphere", "capsule", "box")


# ------------------------------------------------------------------------------------ geometry


def _vec3(x: Any) -> Sym:
    return ca.DM(np.asarray(x, dtype=np.float64).reshape(3)) if isinstance(x, np.ndarray) else x


def _clamp01(x: Sym) -> Sym:
    return ca.fmin(ca.fmax(x, 0.0), 1.0)


def point_segment_d2(p: Sym, a0: Sym, a1: Sym) -> Sym:
    """Squared distance from point ``p`` to segment ``a0``-``a1`` (clamped projection).

    Accepts CasADi expressions (SX, MX, DM) or numpy 3-vectors; a zero-length segment is a point.
    """
    p, a0, a1 = _vec3(p), _vec3(a0), _vec3(a1)
    d = a1 - a0
    xi = _clamp01(ca.dot(p - a0, d) / ca.fmax(ca.dot(d, d), ZERO_LENGTH))
    e = a0 + xi * d - p
    return ca.dot(e, e)


def segment_segment_d2(a0: Sym, a1: Sym, b0: Sym, b1: Sym) -> Sym:
    """Squared distance between segments ``a0``-``a1`` and ``b0``-``b1`` (paper Algorithm 1).

    ``D(xi, tau)`` is a convex quadratic on the unit square. When the segments are not parallel
    and the centre ``(xi_bar, tau_bar)`` of its elliptic level curves lies in the square, the
    minimum is ``D0 = D(xi_bar, tau_bar)``; otherwise it lies on the square's boundary, whose four
    sides are point-segment queries (an endpoint of one segment against the other), and the
    smallest of the four is taken. The parallel branch (``Delta ~ 0``) uses the same four sides:
    the paper's two (``A0`` and ``A1`` against ``l_B``) miss the case of a short ``B`` lying
    alongside a long ``A``. Branches are ``if_else``/``fmin``, so the expression is exact and
    differentiable almost everywhere.
    """
    a0, a1, b0, b1 = _vec3(a0), _vec3(a1), _vec3(b0), _vec3(b1)
    da, db, r = a1 - a0, b1 - b0, a0 - b0
    z1, z2, z3 = ca.dot(da, da), ca.dot(da, db), ca.dot(db, db)
    z4, z5 = ca.dot(da, r), ca.dot(db, r)
    cross = ca.cross(da, db)
    delta = ca.dot(cross, cross)  # = z1 z3 - z2^2, without the cancellation
    parallel = delta <= PARALLEL_TOLERANCE * z1 * z3 + ZERO_LENGTH
    delta_safe = ca.if_else(parallel, 1.0, delta)
    xi_bar = (z2 * z5 - z3 * z4) / delta_safe
    tau_bar = (z1 * z5 - z2 * z4) / delta_safe
    inside = ca.logic_and(
        ca.logic_and(xi_bar >= 0.0, xi_bar <= 1.0), ca.logic_and(tau_bar >= 0.0, tau_bar <= 1.0)
    )
    e = r + xi_bar * da - tau_bar * db
    d0 = ca.dot(e, e)
    sides = ca.fmin(
        ca.fmin(point_segment_d2(a0, b0, b1), point_segment_d2(a1, b0, b1)),
        ca.fmin(point_segment_d2(b0, a0, a1), point_segment_d2(b1, a0, a1)),
    )
    return ca.if_else(ca.logic_and(ca.logic_not(parallel), inside), d0, sides)


def _slab(p: Sym, d: Sym, h: Sym) -> tuple[Sym, Sym]:
    """Parameter interval of ``p + lambda d`` within ``[-h, h]`` (one Liang-Barsky slab)."""
    moving = ca.fabs(d) > STATIC_AXIS
    d_safe = ca.if_else(moving, d, 1.0)
    e0, e1 = (-h - p) / d_safe, (h - p) / d_safe
    within = ca.fabs(p) <= h
    enter = ca.if_else(moving, ca.fmin(e0, e1), ca.if_else(within, 0.0, 2.0))
    leave = ca.if_else(moving, ca.fmax(e0, e1), ca.if_else(within, 1.0, -1.0))
    return enter, leave


def segment_rectangle_d2(
    p0: Sym, p1: Sym, center: Sym, axis_u: Sym, axis_v: Sym, half_sizes: Sym
) -> Sym:
    """Squared distance between segment ``p0``-``p1`` and a rectangle (paper Algorithm 2).

    The rectangle is ``center + s axis_u + t axis_v``, ``|s| <= half_sizes[0]``,
    ``|t| <= half_sizes[1]`` (orthonormal axes). In its frame, the projection ``l_proj`` of the
    segment is clipped to the rectangle (slab clipping gives the paper's intersection points
    ``I``, ``I0``, ``I1``); above the clipped part ``l_c`` the distance is the height ``|z|``,
    linear along the segment, so it is 0 when the height changes sign (the segment pierces the
    rectangle) and the smaller end value otherwise. As in the native implementation
    (``rust/rdcbf/src/geometry/segment_rectangle.rs``), the four edges are also tried with
    Algorithm 1 (the paper's ``n = 0`` case), since a segment that leaves the region above the
    rectangle can be closer to an edge than to ``l_c``; the minimum of all candidates is exact.
    """
    p0, p1, center, u, v = (_vec3(x) for x in (p0, p1, center, axis_u, axis_v))
    if isinstance(half_sizes, np.ndarray | list | tuple):
        hu, hv = (float(x) for x in half_sizes)
    else:
        hu, hv = half_sizes[0], half_sizes[1]
    n = ca.cross(u, v)

    def local(p: Sym) -> Sym:
        w = p - center
        return ca.vertcat(ca.dot(w, u), ca.dot(w, v), ca.dot(w, n))

    q0, q1 = local(p0), local(p1)
    d = q1 - q0
    enter_u, leave_u = _slab(q0[0], d[0], hu)
    enter_v, leave_v = _slab(q0[1], d[1], hv)
    lo = ca.fmax(0.0, ca.fmax(enter_u, enter_v))
    hi = ca.fmin(1.0, ca.fmin(leave_u, leave_v))
    z_lo, z_hi = q0[2] + lo * d[2], q0[2] + hi * d[2]
    above = ca.if_else(z_lo * z_hi <= 0.0, 0.0, ca.fmin(z_lo * z_lo, z_hi * z_hi))
    best = ca.if_else(lo <= hi, above, FAR)

    def corner(s: float, t: float) -> Sym:
        return ca.vertcat(s * hu, t * hv, 0.0)

    for c0, c1 in (
        (corner(1, -1), corner(1, 1)),
        (corner(-1, -1), corner(-1, 1)),
        (corner(-1, 1), corner(1, 1)),
        (corner(-1, -1), corner(1, -1)),
    ):
        best = ca.fmin(best, segment_segment_d2(q0, q1, c0, c1))
    return best


# ---------------------------------------------------------------------------------- kinematics


def _axis_angle(axis: FloatArray, angle: Sym) -> Sym:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues), as a CasADi 3x3."""
    a = np.asarray(axis, dtype=np.float64)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    c, s = ca.cos(angle), ca.sin(angle)
    return c * ca.DM.eye(3) + s * ca.DM(k) + (1.0 - c) * ca.DM(np.outer(a, a))


def capsule_segments(description: RobotDescription, q: Sym) -> list[tuple[Sym, Sym]]:
    """World-frame segment ends ``(p0, p1)`` of every robot capsule at the joint positions ``q``.

    MuJoCo's kinematics (see :mod:`safe_env.robot_model`) written in CasADi: ``q`` may be an SX
    or MX symbol (8,) or numbers. Only joints with ``dof >= 0`` move (the frozen ones are folded
    into the body transforms). Matches ``safe_env.filter.robot_model(description)
    .capsule_segments(q)``.
    """
    if isinstance(q, np.ndarray | list | tuple):
        q = ca.DM(np.asarray(q, dtype=np.float64))
    xpos: list[Sym] = []
    xmat: list[Sym] = []
    for body in description.bodies:
        if body.parent < 0:
            parent_pos, parent_mat = ca.DM.zeros(3), ca.DM.eye(3)
        else:
            parent_pos, parent_mat = xpos[body.parent], xmat[body.parent]
        pos = parent_pos + ca.mtimes(parent_mat, ca.DM(body.pos))
        mat = ca.mtimes(parent_mat, ca.DM(quat_to_mat(body.quat)))
        for joint in body.joints:
            if joint.dof < 0:
                continue
            delta = q[joint.dof] - joint.qpos0
            if joint.kind == "slide":
                pos = pos + ca.mtimes(mat, ca.DM(joint.axis)) * delta
            else:
                anchor = pos + ca.mtimes(mat, ca.DM(joint.anchor))
                mat = ca.mtimes(mat, _axis_angle(joint.axis, delta))
                pos = anchor - ca.mtimes(mat, ca.DM(joint.anchor))
        xpos.append(pos)
        xmat.append(mat)
    return [
        (
            xpos[c.body] + ca.mtimes(xmat[c.body], ca.DM(c.p0)),
            xpos[c.body] + ca.mtimes(xmat[c.body], ca.DM(c.p1)),
        )
        for c in description.capsules
    ]


# -------------------------------------------------------------------------------------- planner


def _box_core(rotation: FloatArray, half_extents: FloatArray) -> tuple[FloatArray, ...]:
    """The paper's bounding box of a cuboid: ``R2``'s axes (2, 3), half sizes (2,) and ``r_e``."""
    order = np.argsort(-np.asarray(half_extents), kind="stable")
    d_re, r_e, _ = geometry.cuboid_bounding_box(half_extents)
    axes = np.asarray(rotation)[:, order[:2]].T.copy()
    half = np.asarray(half_extents)[order[:2]] - d_re
    return axes, half, np.array(float(r_e))


class MpcPlanner(VelocityPlanner):
    """The paper's MPC baseline: track the nominal command, keep every capsule clear of every
    obstacle's predicted position over ``horizon`` steps, solved by IPOPT each call.

    * Model: ``q_{k+1} = q_k + dt u_k`` (8 DoF), ``u_k`` within the velocity limits, ``q_k``
      within the joint position limits of the limited joints, ``k = 1..N``.
    * Cost: ``sum_k sum_d weights_d (u_k,d - u_nom,d)^2`` with ``u_nom`` the nominal planner's
      command (:class:`~safe_env.planners.GoalPlanner` by default), plus the terminal term
      ``terminal_weight * max(0, |x_N - g| - |x_N^nom - g|)^2`` on the base position ``x_N``
      relative to the nominal rollout's ``x_N^nom``: it pulls the base toward the goal ``g``
      whenever the plan falls behind the nominal one, and is zero (with zero gradient) at the
      nominal plan, so without obstacles in reach the MPC reproduces the nominal command.
    * Constraints, for each capsule ``i`` (segment at ``q_k``, radius ``r_i``), obstacle ``j``
      and step ``k``: ``d2_ij(q_k, p_j + k dt v_j) - (r_i + r_j + margin)^2 + s_jk >= 0`` with
      ``v_j`` the measured velocity and a slack ``s_jk >= 0`` penalised by
      ``slack_weight (s + s^2)``, so the program stays feasible. ``d2`` is the point-segment
      distance (sphere), Algorithm 1 (capsule; a cylinder is handed over as its capsule) or
      Algorithm 2 against the rectangle ``R2`` of the paper's bounding box (box: ``R2`` swept by
      ``r_e`` contains the cuboid, ``r_j = r_e``; the same bounding model as the shield's
      default).
    * Only pairs whose current clearance, less the obstacle's travel over the horizon, is below
      ``activation_distance`` are constrained. The program is built once (per set of obstacle
      types) with ``max_pairs`` constraint slots per obstacle type and step; each call puts the
      closest active pairs into the slots (a pair keeps its slot while it stays active, so the
      multipliers warm-start) through parameters (a one-hot capsule selector, the obstacle's
      shape, velocity and reach), and unused slots are relaxed (``lbg = -inf``). A type with at
      most ``2 max_pairs`` pairs (scenario A) gets a dedicated slot per pair instead, its
      capsule fixed in the expression. Building every pair of scenario B into the program and
      relaxing the inactive ones was measured slower (~100 ms per call against ~30 ms), since
      IPOPT evaluates the derivatives of every row.
    * IPOPT is warm-started from the previous solution shifted by one step (primal and, with
      ``warm_start``, the multipliers). On a solver failure the previous plan's next command is
      returned (then zero once the plan runs out) and ``failures`` is incremented.

    Attributes:
        last_solve_time: Wall time of the last IPOPT call (s).
        last_plan_time: Wall time of the last :meth:`velocity` call, solve included (s).
        last_status: IPOPT's return status of the last call (the program is solved on every
            call, obstacles in reach or not).
        last_iterations: IPOPT iterations of the last call.
        last_active: Number of active (capsule, obstacle, step) constraints of the last call.
        last_slack: Largest slack of the last solution (m^2; > 0 means a relaxed constraint).
        last_dropped: Active pairs of the last call left out for want of slots (the farthest).
        failures: Number of calls whose solution was not used since construction or ``reset``.
        solves: Number of calls since construction or ``reset``.

    Args:
        env: A :class:`~safe_env.envs.mobile_manipulator_v0.MobileManipulatorEnv`, possibly
            wrapped.
        horizon: Prediction steps ``N``, an int in 1..10 (the paper: 2, 3, 4).
        dt: Prediction step (s). ``None`` uses the environment's ``control_dt``.
        margin: Clearance added to the radii (m), >= 0.
        activation_distance: Clearance below which a pair is constrained (m), > 0.
        weights: Tracking weight of each DoF, shape (8,), > 0; ``None`` for ones.
        terminal_weight: Weight of the terminal goal term, >= 0.
        slack_weight: Penalty of the slacks, > 0.
        max_pairs: Constraint slots per obstacle type (sphere, capsule, box) and step, an
            int >= 1.
        max_iter: IPOPT iteration limit, an int >= 1.
        tol: IPOPT tolerance, > 0 (``acceptable_tol`` is 100 times it).
        warm_start: Whether IPOPT also starts from the shifted multipliers.
        hessian: ``"exact"`` (the Lagrangian's Hessian by CasADi's AD) or ``"limited-memory"``
            (IPOPT's L-BFGS).
        nominal: The planner whose command is tracked; ``None`` for ``GoalPlanner(env)``.

    Raises:
        ValueError: when an argument is outside its range (the message names it).

    Example:
        >>> import gymnasium, safe_env
        >>> from safe_env.baselines.mpc import MpcPlanner
        >>> env = gymnasium.make("safe_env/MobileManipulatorApproach-v0")
        >>> obs, _ = env.reset(seed=0)
        >>> planner = MpcPlanner(env, horizon=2)
        >>> action, _ = planner.predict(obs)
        >>> action.shape, action.dtype, planner.failures
        ((8,), dtype('float32'), 0)
        >>> env.close()
    """

    def __init__(
        self,
        env: gymnasium.Env,
        horizon: int = 2,
        dt: float | None = 0.05,
        margin: float = 0.03,
        activation_distance: float = 1.0,
        weights: Any = None,
        terminal_weight: float = 10.0,
        slack_weight: float = 1e4,
        max_pairs: int = 16,
        max_iter: int = 50,
        tol: float = 1e-6,
        warm_start: bool = True,
        hessian: str = "exact",
        nominal: Planner | None = None,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer):
            raise ValueError(f"horizon must be an int in 1..10, got {horizon!r}")
        if not 1 <= horizon <= 10:
            raise ValueError(f"horizon must be an int in 1..10, got {horizon!r}")
        if isinstance(max_pairs, bool) or not isinstance(max_pairs, int | np.integer):
            raise ValueError(f"max_pairs must be an int >= 1, got {max_pairs!r}")
        if max_pairs < 1:
            raise ValueError(f"max_pairs must be an int >= 1, got {max_pairs!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, int | np.integer):
            raise ValueError(f"max_iter must be an int >= 1, got {max_iter!r}")
        if max_iter < 1:
            raise ValueError(f"max_iter must be an int >= 1, got {max_iter!r}")
        self.env = env.unwrapped
        if dt is None:
            dt = self.env.control_dt
        for name, value, positive in (
            ("dt", dt, True),
            ("margin", margin, False),
            ("activation_distance", activation_distance, True),
            ("terminal_weight", terminal_weight, False),
            ("slack_weight", slack_weight, True),
            ("tol", tol, True),
        ):
            ok = isinstance(value, int | float | np.floating | np.integer) and np.isfinite(value)
            if not ok or (value <= 0.0 if positive else value < 0.0):
                bound = "> 0" if positive else ">= 0"
                raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
        n_dof = self.env.robot_description.n_dof
        if weights is None:
            weights = np.ones(n_dof)
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (n_dof,) or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
            raise ValueError(f"weights must be {n_dof} finite numbers > 0, got {weights!r}")
        self.horizon = int(horizon)
        self.dt = float(dt)
        self.margin = float(margin)
        self.activation_distance = float(activation_distance)
        self.weights = w
        self.terminal_weight = float(terminal_weight)
        self.slack_weight = float(slack_weight)
        self.max_pairs = int(max_pairs)
        self.max_iter = int(max_iter)
        self.last_dropped = 0
        self.tol = float(tol)
        if hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
        self.hessian = hessian
        self.warm_start = bool(warm_start)
        self.nominal: Planner = GoalPlanner(env) if nominal is None else nominal

        self.description = self.env.robot_description
        self._native = robot_model(self.description)
        self._capsule_radii = np.array([c.radius for c in self.description.capsules])
        self._signature: tuple[str, ...] | None = None
        self.failures = 0
        self.solves = 0
        self.last_solve_time = 0.0
        self.last_plan_time = 0.0
        self.last_status = ""
        self.last_iterations = 0
        self.last_active = 0
        self.last_slack = 0.0
        self._prepare_obstacles()
        self._build()
        self.reset()

    # ------------------------------------------------------------------------------- building

    def _prepare_obstacles(self) -> None:
        """Reads the obstacles' shapes (constant within an episode): types, radii, box cores,
        and the constraint slots per obstacle type."""
        states = self.env.measured_obstacles()
        self._types = tuple(s.type for s in states)
        n = len(states)
        shape = np.zeros((_OBSTACLE_ROWS, n))
        offsets = np.zeros((n, 3))  # capsule: half axis, the ends are position -+ offset
        for j, s in enumerate(states):
            if s.type == "sphere":
                shape[_R, j] = s.radius
            elif s.type == "capsule":
                offsets[j] = np.asarray(s.rotation)[:, 2] * s.half_height
                shape[_R, j] = s.radius
            elif s.type == "box":
                axes, half, r_e = _box_core(s.rotation, s.half_extents)
                shape[_B, j], shape[_V, j] = axes[0], axes[1]
                shape[_HALF, j] = half
                shape[_R, j] = r_e
            else:
                raise ValueError(f"obstacle {s.name!r} has unknown type {s.type!r}")
        self._shape = shape
        self._offsets = offsets
        self._obstacle_radii = shape[_R].copy()
        self._is_capsule = np.array([t == "capsule" for t in self._types], dtype=bool)
        n_caps = len(self.description.capsules)
        self._of_kind = {
            kind: np.array([j for j, t in enumerate(self._types) if t == kind], dtype=np.int64)
            for kind in _KINDS
        }
        # A type with at most 2 max_pairs pairs gets one dedicated slot per pair (its capsule
        # fixed in the expression, cheaper than a selector); the others share max_pairs slots.
        self._capacity: dict[str, int] = {}
        self._dedicated: dict[str, list[tuple[int, int]] | None] = {}
        slots: list[tuple[str, int]] = []
        for kind in _KINDS:
            pairs = [(int(j), i) for j in self._of_kind[kind] for i in range(n_caps)]
            if len(pairs) <= 2 * self.max_pairs:
                self._dedicated[kind] = pairs
                self._capacity[kind] = len(pairs)
                slots += [(kind, i) for _, i in pairs]
            else:
                self._dedicated[kind] = None
                self._capacity[kind] = self.max_pairs
                slots += [(kind, -1)] * self.max_pairs
        self._slot_kinds = tuple(slots)

    def _build(self) -> None:
        """The NLP for the current slots (rebuilt only when they change).

        Each slot holds one (capsule, obstacle) pair of its obstacle type: the obstacle's shape,
        velocity and the reach ``r_i + r_j + margin`` are parameters; the capsule is fixed in a
        dedicated slot, else picked by a one-hot selector parameter out of the symbolic
        kinematics of all capsules.
        """
        if self._signature == self._slot_kinds:
            return
        desc = self.description
        n_dof, horizon, dt = desc.n_dof, self.horizon, self.dt
        n_slots, n_caps = len(self._slot_kinds), len(desc.capsules)
        u = ca.SX.sym("u", n_dof, horizon)
        s = ca.SX.sym("s", n_slots, horizon)
        q0 = ca.SX.sym("q0", n_dof)
        u_nom = ca.SX.sym("u_nom", n_dof)
        goal = ca.SX.sym("goal", 2)
        d_nom = ca.SX.sym("d_nom")
        slot = ca.SX.sym("slot", _OBSTACLE_ROWS + n_caps, n_slots)

        cost = 0
        for k in range(horizon):
            e = u[:, k] - u_nom
            cost += ca.dot(ca.DM(self.weights) * e, e)
        cost += self.slack_weight * (ca.sum1(ca.vec(s)) + ca.sumsqr(s))
        base_n = q0[:2] + dt * ca.sum2(u[:2, :])
        dist = ca.sqrt(ca.sumsqr(base_n - goal) + GOAL_SMOOTHING**2)
        cost += self.terminal_weight * ca.fmax(0.0, dist - d_nom) ** 2

        finite = np.isfinite(desc.position_lower) | np.isfinite(desc.position_upper)
        limited = np.flatnonzero(finite)
        g_obs, g_lim = [], []
        q = q0
        for k in range(horizon):
            q = q + dt * u[:, k]
            t = (k + 1) * dt
            segments = capsule_segments(desc, q)
            ends0 = ca.horzcat(*[a0 for a0, _ in segments])  # 3 x n_caps
            ends1 = ca.horzcat(*[a1 for _, a1 in segments])
            for m, (kind, fixed) in enumerate(self._slot_kinds):
                if fixed >= 0:
                    a0, a1 = segments[fixed]
                else:
                    select = slot[_OBSTACLE_ROWS:, m]
                    a0, a1 = ca.mtimes(ends0, select), ca.mtimes(ends1, select)
                shift = t * slot[_VEL, m]
                p = slot[_P, m] + shift
                if kind == "sphere":
                    d2 = point_segment_d2(p, a0, a1)
                elif kind == "capsule":
                    d2 = segment_segment_d2(a0, a1, p, slot[_B, m] + shift)
                else:
                    d2 = segment_rectangle_d2(a0, a1, p, slot[_B, m], slot[_V, m], slot[_HALF, m])
                reach = slot[_R, m]
                g_obs.append(d2 - reach * reach + s[m, k])
            g_lim.append(q[limited])

        nlp = {
            "x": ca.vertcat(ca.vec(u), ca.vec(s)),
            "p": ca.vertcat(q0, u_nom, goal, d_nom, ca.vec(slot)),
            "f": cost,
            "g": ca.vertcat(*g_obs, *g_lim),
        }
        ipopt: dict[str, Any] = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": self.max_iter,
            "tol": self.tol,
            "acceptable_tol": 100.0 * self.tol,
            "acceptable_iter": 3,
            "mu_strategy": "adaptive",
            "hessian_approximation": self.hessian,
        }
        if self.warm_start:
            ipopt.update(
                {
                    "warm_start_init_point": "yes",
                    "warm_start_bound_push": 1e-6,
                    "warm_start_mult_bound_push": 1e-6,
                }
            )
        self._solver = ca.nlpsol("mpc", "ipopt", nlp, {"print_time": False, "ipopt": ipopt})
        self._n_slots = n_slots
        self._n_g_obs = len(g_obs)
        self._limited = limited
        lo, hi = self.env.velocity_limits
        self._lbx = np.concatenate([np.tile(lo, horizon), np.zeros(n_slots * horizon)])
        self._ubx = np.concatenate([np.tile(hi, horizon), np.full(n_slots * horizon, np.inf)])
        self._lbg_lim = np.tile(desc.position_lower[limited], horizon)
        self._ubg_lim = np.tile(desc.position_upper[limited], horizon)
        self._signature = self._slot_kinds

    # -------------------------------------------------------------------------------- running

    def reset(self) -> None:
        """Drops the warm start and the counters; rebuilds if the slots changed."""
        self._prepare_obstacles()
        self._build()
        self._x: FloatArray | None = None
        self._lam_x: FloatArray | None = None
        self._lam_g: FloatArray | None = None
        self._plan: FloatArray | None = None  # (N, 8) commands of the last accepted solution
        self._plan_step = 0
        self._pairs: list[tuple[int, int] | None] = [None] * len(self._slot_kinds)
        self.failures = 0
        self.solves = 0
        self.last_dropped = 0
        self.nominal.reset()

    def _assign(self, clearance: FloatArray, active: NDArray[np.bool_]) -> list[bool]:
        """Puts the active pairs into slots, closest first, a pair keeping its slot from the
        previous call; returns for each slot whether it holds the same pair as before."""
        previous = list(self._pairs)
        pairs: list[tuple[int, int] | None] = [None] * len(self._slot_kinds)
        start = 0
        self.last_dropped = 0
        for kind in _KINDS:
            cap = self._capacity[kind]
            js = self._of_kind[kind]
            if cap == 0:
                continue
            dedicated = self._dedicated[kind]
            if dedicated is not None:
                for m, (j, i) in zip(range(start, start + cap), dedicated, strict=True):
                    pairs[m] = (j, i) if active[j, i] else None
                    previous[m] = pairs[m]  # the slot is the pair's: its multipliers stay
                start += cap
                continue
            sub = clearance[js]
            rows, cols = np.nonzero(active[js])
            order = np.argsort(sub[rows, cols], kind="stable")
            wanted = [(int(js[rows[o]]), int(cols[o])) for o in order]
            self.last_dropped += max(0, len(wanted) - cap)
            keep = set(wanted[:cap])
            slots = range(start, start + cap)
            for m in slots:
                if previous[m] in keep:
                    pairs[m] = previous[m]
                    keep.discard(previous[m])
            free = [m for m in slots if pairs[m] is None]
            for m, pair in zip(free, [p for p in wanted[:cap] if p in keep], strict=False):
                pairs[m] = pair
            start += cap
        self._pairs = pairs
        return [p is not None and p == q for p, q in zip(pairs, previous, strict=True)]

    def _clearances(self, q: FloatArray, positions: FloatArray) -> FloatArray:
        """Current clearance of every (obstacle, capsule) pair (m), shape (n_obs, n_caps)."""
        seg = self._native.capsule_segments(q)
        n_caps = seg.shape[0]
        out = np.empty((len(self._types), n_caps))
        for kind in _KINDS:
            js = self._of_kind[kind]
            if js.size == 0:
                continue
            m = js.size
            a0 = np.tile(seg[:, 0], (m, 1))
            a1 = np.tile(seg[:, 1], (m, 1))
            p = np.repeat(positions[js], n_caps, axis=0)
            if kind == "sphere":
                d2, _ = geometry.point_segment(p, a0, a1)
            elif kind == "capsule":
                off = np.repeat(self._offsets[js], n_caps, axis=0)
                d2, _, _ = geometry.segment_segment(a0, a1, p - off, p + off)
            else:
                sh = self._shape[:, js]
                axes = np.repeat(np.stack([sh[_B].T, sh[_V].T], axis=1), n_caps, axis=0)
                half = np.repeat(sh[_HALF].T, n_caps, axis=0)
                d2, _, _ = geometry.segment_rectangle(a0, a1, p, axes, half)
            out[js] = np.sqrt(np.asarray(d2)).reshape(m, n_caps)
        return out - self._capsule_radii[None, :] - self._obstacle_radii[:, None]

    def _shifted(self, x: FloatArray, rows: int) -> FloatArray:
        """``x`` read as (N, rows) blocks, shifted one step earlier, the last block repeated."""
        if rows == 0:
            return x.copy()
        blocks = x.reshape(self.horizon, rows)
        return np.vstack([blocks[1:], blocks[-1:]]).reshape(-1)

    def _warm(self, x: FloatArray, kept: NDArray[np.bool_]) -> FloatArray:
        """A decision vector (or its bound multipliers) shifted one step earlier; the slacks of
        slots that changed pair start from zero."""
        split = self.description.n_dof * self.horizon
        slack = self._shifted(x[split:], self._n_slots) * np.tile(kept, self.horizon)
        return np.concatenate([self._shifted(x[:split], self.description.n_dof), slack])

    def _fallback(self) -> FloatArray:
        """The previous plan's next command, zero once it runs out."""
        self.failures += 1
        if self._plan is None or self._plan_step + 1 >= self.horizon:
            self._plan = None
            return np.zeros(self.description.n_dof)
        self._plan_step += 1
        return self._plan[self._plan_step].copy()

    def velocity(self) -> FloatArray:
        """The MPC's velocity command (8,) for the environment's current state."""
        start = time.perf_counter()
        env = self.env
        n_dof, horizon, n_slots = self.description.n_dof, self.horizon, self._n_slots
        n_caps = len(self.description.capsules)
        q, _ = env.robot_state()
        u_nom = np.asarray(self.nominal.velocity(), dtype=np.float64)
        goals = env.scenario.goals
        if env.goal_index < len(goals):
            goal = np.asarray(goals[env.goal_index].base, dtype=np.float64)
        else:
            goal = q[:2].copy()
        d_nom = np.sqrt(
            np.sum((q[:2] + horizon * self.dt * u_nom[:2] - goal) ** 2) + GOAL_SMOOTHING**2
        )

        # Obstacle parameters, the active pairs and their slots.
        slot = np.zeros((_OBSTACLE_ROWS + n_caps, n_slots))
        kept = np.zeros(n_slots, dtype=bool)
        if self._types:
            positions, velocities = env.measured_obstacle_arrays()
            obs = self._shape.copy()
            obs[_P] = (positions - self._offsets).T
            obs[_B, self._is_capsule] = (positions + self._offsets)[self._is_capsule].T
            obs[_VEL] = velocities.T
            clearance = self._clearances(q, positions)
            travel = np.linalg.norm(velocities, axis=1) * horizon * self.dt
            active = clearance - travel[:, None] < self.activation_distance
            kept = np.array(self._assign(clearance, active), dtype=bool)
            for m, pair in enumerate(self._pairs):
                if pair is None:
                    continue
                j, i = pair
                slot[:_OBSTACLE_ROWS, m] = obs[:, j]
                slot[_R, m] = self._capsule_radii[i] + self._obstacle_radii[j] + self.margin
                slot[_OBSTACLE_ROWS + i, m] = 1.0
        used = np.array([p is not None for p in self._pairs], dtype=bool)
        lbg_obs = np.tile(np.where(used, 0.0, -np.inf), horizon)
        self.last_active = int(np.count_nonzero(used)) * horizon
        args: dict[str, Any] = {
            "p": np.concatenate([q, u_nom, goal, [d_nom], slot.reshape(-1, order="F")]),
            "lbx": self._lbx,
            "ubx": self._ubx,
            "lbg": np.concatenate([lbg_obs, self._lbg_lim]),
            "ubg": np.concatenate([np.full(lbg_obs.size, np.inf), self._ubg_lim]),
        }
        if self._x is None:
            lo, hi = env.velocity_limits
            u0 = np.tile(np.clip(u_nom, lo, hi), horizon)
            args["x0"] = np.concatenate([u0, np.zeros(n_slots * horizon)])
        else:
            args["x0"] = self._warm(self._x, kept)
            if self.warm_start and self._lam_x is not None and self._lam_g is not None:
                args["lam_x0"] = self._warm(self._lam_x, kept)
                lam_obs = self._shifted(self._lam_g[: self._n_g_obs], n_slots)
                lam_obs *= np.tile(kept, horizon)
                n_lim = (self._lam_g.size - self._n_g_obs) // horizon
                lam_lim = self._shifted(self._lam_g[self._n_g_obs :], n_lim)
                args["lam_g0"] = np.concatenate([lam_obs, lam_lim])

        solve_start = time.perf_counter()
        sol = self._solver(**args)
        self.last_solve_time = time.perf_counter() - solve_start
        stats = self._solver.stats()
        self.solves += 1
        self.last_status = str(stats.get("return_status", ""))
        self.last_iterations = int(stats.get("iter_count", 0))
        x = np.asarray(sol["x"]).reshape(-1)
        if self.last_status in ACCEPTED_STATUSES and np.all(np.isfinite(x)):
            self._x = x
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._plan = x[: n_dof * horizon].reshape(horizon, n_dof).copy()
            self._plan_step = 0
            self.last_slack = float(np.max(x[n_dof * horizon :], initial=0.0))
            u = self._plan[0].copy()
        else:
            self._x = self._lam_x = self._lam_g = None
            u = self._fallback()
        lo, hi = env.velocity_limits
        self.last_plan_time = time.perf_counter() - start
        return np.clip(u, lo, hi)
