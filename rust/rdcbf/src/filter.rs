//! The RDCBF safety filter: owns the robot model, the observer and the solver workspaces, and
//! turns a nominal command into the closest command that keeps every barrier.

use crate::backup::{
    escape_direction, escape_velocity, BasePath, CapsuleSnapshot, CheckSetup, Penetration, Verdict,
    ALONG_PIECES, BACKUP_FEEDBACK_GAIN, ESCAPE_DIRECTIONS,
};
use crate::barrier::{JointColumns, PhiTerms};
use crate::error::{ensure_all_finite, ensure_positive, RdcbfError, Result};
use crate::kinematics::{FkState, RobotModel};
use crate::math::{Jacobian, Point3, Real, Vector3, VectorN, NDOF};
use crate::observer::{estimation_error_bound, sampling_error_bound, DisturbanceObserver};
use crate::obstacle::Obstacle;
use crate::params::{Feasibility, FilterParams};
use crate::qp::{Constraints, QpOutcome, QpSettings, QpSolver, Relaxation};

/// Limits of the robot that the filter enforces besides obstacles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower command bound (the actuators' ctrlrange).
    pub velocity_lo: VectorN,
    /// Upper command bound.
    pub velocity_hi: VectorN,
    /// Joint position range per degree of freedom, `None` for unlimited joints.
    pub position: [Option<(Real, Real)>; NDOF],
    /// Optional box `[x_min, x_max, y_min, y_max]` the base (dofs 0 and 1) must stay in.
    pub workspace: Option<[Real; 4]>,
}

impl Limits {
    /// Velocity bounds only.
    pub fn velocity(lo: VectorN, hi: VectorN) -> Self {
        Self {
            velocity_lo: lo,
            velocity_hi: hi,
            position: [None; NDOF],
            workspace: None,
        }
    }

    fn validate(&self) -> Result<()> {
        ensure_all_finite("velocity_lo", self.velocity_lo.iter())?;
        ensure_all_finite("velocity_hi", self.velocity_hi.iter())?;
        for k in 0..NDOF {
            if self.velocity_lo[k] > self.velocity_hi[k] {
                return Err(RdcbfError::InvalidArgument {
                    name: "velocity_lo",
                    reason: format!(
                        "must not exceed velocity_hi, got {} > {} at dof {k}",
                        self.velocity_lo[k], self.velocity_hi[k]
                    ),
                });
            }
            if let Some((lo, hi)) = self.position[k] {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(RdcbfError::InvalidArgument {
                        name: "position",
                        reason: format!("need finite lo < hi, got ({lo}, {hi}) at dof {k}"),
                    });
                }
            }
        }
        if let Some(w) = self.workspace {
            if !(w.iter().all(|v| v.is_finite()) && w[0] < w[1] && w[2] < w[3]) {
                return Err(RdcbfError::InvalidArgument {
                    name: "workspace",
                    reason: format!("need finite x_min < x_max, y_min < y_max, got {w:?}"),
                });
            }
        }
        Ok(())
    }
}

/// How the filter's answer was obtained.
pub type Outcome = QpOutcome;

/// What the backup check (the gatekeeper of [`Feasibility::Backup`]) did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BackupUse {
    /// No check: another feasibility mode, or no obstacles.
    NotChecked,
    /// The QP's answer was applied: an escape from the state it leads to is verified.
    QpVerified,
    /// The QP's answer was applied (the QP was feasible) although no escape is verified, from
    /// the state it leads to nor from now, because every escape fails at once (the robot is
    /// already within the check's tolerance of an obstacle).
    QpUnverified,
    /// A verified escape from now replaced the QP's answer.
    Escape,
    /// No straight or braking escape verifies from now; a verified dogleg (two legs,
    /// [`FilterParams::backup_dogleg`]) replaced the QP's answer with its first leg.
    Dogleg,
    /// No escape verifies: the QP was solved again with the escape that stays clear longest as
    /// its nominal (its least violation when infeasible).
    EscapeUnverified,
    /// No escape verifies under the full bounds, and the first straight or two-leg escape
    /// verified under a share of them ([`FilterParams::backup_graded`]) is a dogleg: its first
    /// leg was applied as it is.
    DoglegUnverified,
}

impl BackupUse {
    /// Every kind, in the order of the declaration.
    pub const ALL: [BackupUse; 7] = [
        BackupUse::NotChecked,
        BackupUse::QpVerified,
        BackupUse::QpUnverified,
        BackupUse::Escape,
        BackupUse::Dogleg,
        BackupUse::EscapeUnverified,
        BackupUse::DoglegUnverified,
    ];

    /// The lower-case name (`"not_checked"`, `"qp_verified"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            BackupUse::NotChecked => "not_checked",
            BackupUse::QpVerified => "qp_verified",
            BackupUse::QpUnverified => "qp_unverified",
            BackupUse::Escape => "escape",
            BackupUse::Dogleg => "dogleg",
            BackupUse::EscapeUnverified => "escape_unverified",
            BackupUse::DoglegUnverified => "dogleg_unverified",
        }
    }

    /// Whether an escape (not the QP's answer) was applied.
    pub fn escaped(self) -> bool {
        matches!(
            self,
            BackupUse::Escape
                | BackupUse::Dogleg
                | BackupUse::EscapeUnverified
                | BackupUse::DoglegUnverified
        )
    }
}

/// One escape as the gatekeeper's search from now checks it ([`Filter::explain_escapes`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscapeVerdict {
    /// The base velocity the escape drives at (m/s; zero: standing still).
    pub velocity: Vector3,
    /// Whether this is the committed escape's slot (the first one, re-scaled to the bounds).
    pub committed: bool,
    /// The check's verdict over the whole horizon (every obstacle, the workspace).
    pub verdict: Verdict,
    /// The obstacle (its index in the list) whose pair fails first, or `None` when none does
    /// (verified, or only the workspace ends the escape).
    pub blocker: Option<usize>,
    /// When the straight escape is not verified but stopping short of a structure is
    /// ([`FilterParams::backup_stop_share`]): how long (s) that backup drives before it stands.
    pub stop: Option<Real>,
    /// How deep and how long the escape stays inside the required clearance over the
    /// horizon (what ranks the escapes when every one fails at once).
    pub penetration: Penetration,
    /// For an escape not verified under the full bounds: the largest share of every
    /// obstacle's uncertainty under which it verifies (of 1/2, 1/4 and 1/8; what
    /// [`FilterParams::backup_graded`] ranks by), `None` when it does under none of them or
    /// under the full bounds.
    pub graded_share: Option<Real>,
    /// Whether the escape (straight, or stopping short of a structure) also verifies for
    /// `backup_horizon + backup_reserve`: what the search from now prefers with
    /// [`FilterParams::backup_reserve_escapes`]. Equal to `verified || stop.is_some()` when
    /// `backup_reserve` is 0.
    pub keeps_reserve: bool,
}

/// What one filter step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Which stage of the QP chain produced the command.
    pub outcome: Outcome,
    /// Whether `u_safe` differs from `u_nom` by more than the intervention tolerance.
    pub intervened: bool,
    /// `|u_safe - u_nom|`.
    pub correction: Real,
    /// (capsule, obstacle) pairs considered.
    pub n_candidates: usize,
    /// Pairs whose distance was computed (they passed the bounding-sphere test).
    pub n_evaluated: usize,
    /// Rows in the QP (obstacle, self-collision, floor, limit and workspace barriers).
    pub n_constraints: usize,
    /// Constraints active at the solution.
    pub n_active: usize,
    /// The smallest obstacle barrier `h` among the evaluated pairs (m²; `+inf` if none).
    pub h_min: Real,
    /// The slack of the relaxed QP (0 unless `outcome` is `Relaxed`).
    pub slack: Real,
    /// Solver iterations.
    pub iterations: usize,
    /// The largest constraint violation of the QP's answer.
    pub max_violation: Real,
    /// What the backup check did.
    pub backup: BackupUse,
    /// How long (s) the backup that was verified or applied stays clear (the horizon when
    /// verified; NaN when not checked).
    pub backup_survival: Real,
}

impl Report {
    /// Whether the CBF-QP was infeasible this step (whatever answered).
    pub fn qp_infeasible(&self) -> bool {
        self.outcome.infeasible()
    }
}

/// Tags identify constraints across steps, for the solver's warm start.
mod tag {
    pub const OBSTACLE: u64 = 1 << 60;
    pub const SELF: u64 = 2 << 60;
    pub const FLOOR: u64 = 3 << 60;
    pub const LIMIT: u64 = 4 << 60;
    pub const WORKSPACE: u64 = 5 << 60;

    pub fn pair(kind: u64, i: usize, j: usize) -> u64 {
        kind | ((j as u64) << 24) | i as u64
    }

    /// The kind of row a tag names (`OBSTACLE`, `SELF`, ...): its top four bits.
    pub fn kind(tag: u64) -> u64 {
        tag & (0xF << 60)
    }

    /// The obstacle index `j` of an obstacle row's tag (`None` for the other kinds).
    pub fn obstacle_of(tag: u64) -> Option<usize> {
        (kind(tag) == OBSTACLE).then_some(((tag >> 24) & 0xF_FFFF_FFFF) as usize)
    }

    /// The relaxation class of a row (used when the QP is infeasible and the relaxation is
    /// lexicographic): obstacles, then self-collision, then floor and joint limits, then the
    /// workspace.
    pub fn priority(tag: u64) -> u8 {
        use crate::qp::{
            PRIORITY_LIMIT, PRIORITY_OBSTACLE, PRIORITY_SELF_COLLISION, PRIORITY_WORKSPACE,
        };
        match kind(tag) {
            OBSTACLE => PRIORITY_OBSTACLE,
            SELF => PRIORITY_SELF_COLLISION,
            FLOOR | LIMIT => PRIORITY_LIMIT,
            _ => PRIORITY_WORKSPACE,
        }
    }
}

/// The RDCBF safety filter.
///
/// # Example
/// ```
/// use rdcbf::filter::{Filter, Limits};
/// use rdcbf::kinematics::ur5e_on_holonomic_base;
/// use rdcbf::math::{Point3, Vector3, VectorN};
/// use rdcbf::obstacle::Obstacle;
/// use rdcbf::params::FilterParams;
/// let limits = Limits::velocity(VectorN::repeat(-1.0), VectorN::repeat(1.0));
/// let mut filter = Filter::new(ur5e_on_holonomic_base(), limits, FilterParams::default()).unwrap();
/// // A sphere right ahead of the base, driving toward it.
/// let ball = Obstacle::sphere(Point3::new(0.7, 0.0, 0.3), 0.1, Vector3::zeros()).unwrap();
/// let mut u_nom = VectorN::zeros();
/// u_nom[0] = 1.0;
/// let (u, report) = filter.step(&VectorN::zeros(), &VectorN::zeros(), &u_nom, &[ball], 0.02).unwrap();
/// assert!(report.intervened && u[0] < 1.0);
/// ```
pub struct Filter {
    model: RobotModel,
    limits: Limits,
    params: FilterParams,
    self_pairs: Vec<(usize, usize)>,
    fk: FkState,
    observer: DisturbanceObserver,
    constraints: Constraints,
    solver: QpSolver,
    previous: Option<(VectorN, VectorN)>,
    /// Per-capsule bounding spheres of the current step (one per capsule, filled in place).
    spheres: Vec<CapsuleSphere>,
    /// The joint columns of the current step, for the barrier gradients.
    columns: JointColumns,
    /// The backup check's state (used with [`Feasibility::Backup`]).
    backup: BackupState,
}

/// The gatekeeper's workspaces and memory.
#[derive(Debug, Clone)]
struct BackupState {
    /// Kinematics at the state the QP's answer leads to.
    fk_next: FkState,
    /// The capsules now and after the QP's answer.
    now: Vec<CapsuleSnapshot>,
    next: Vec<CapsuleSnapshot>,
    /// Per capsule, the largest Frobenius norm of its point Jacobian over its axis.
    levers: Vec<Real>,
    /// Per obstacle, `eps_v`.
    eps_v: Vec<Real>,
    /// Per obstacle, a share of `eps_v` (`backup_graded`).
    eps_v_graded: Vec<Real>,
    /// The escape velocity verified last (the first one tried next).
    committed: Option<Vector3>,
    /// The dogleg applied at the last step (advanced by the time since, it is the first one the
    /// next step's dogleg search tries); `None` after any other answer.
    dogleg: Option<BasePath>,
    /// Time since the last reset (s), for the observer's error bound.
    elapsed: Real,
}

impl Filter {
    /// A filter for `model` with the given limits and parameters; self-collision pairs are the
    /// capsules on bodies more than two links apart.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` or `Err(Parameters)` when the parameters are out of their domain
    /// or break the theorem's conditions, `Err(InvalidArgument)` for bad limits.
    pub fn new(model: RobotModel, limits: Limits, params: FilterParams) -> Result<Self> {
        let pairs = model.self_collision_pairs(2);
        Self::with_self_pairs(model, limits, params, pairs)
    }

    /// As [`new`](Self::new), with an explicit list of self-collision capsule pairs.
    pub fn with_self_pairs(
        model: RobotModel,
        limits: Limits,
        params: FilterParams,
        self_pairs: Vec<(usize, usize)>,
    ) -> Result<Self> {
        params.validate()?;
        limits.validate()?;
        let n = model.n_capsules();
        if let Some(&(a, b)) = self_pairs
            .iter()
            .find(|(a, b)| *a >= n || *b >= n || a == b)
        {
            return Err(RdcbfError::InvalidArgument {
                name: "self_pairs",
                reason: format!("pair ({a}, {b}) is not two distinct capsules of {n}"),
            });
        }
        let fk = FkState::new(&model);
        let columns = JointColumns::new(&model, &fk);
        let observer = DisturbanceObserver::new(params.alpha)?;
        let capacity = 64 + n * 32 + self_pairs.len();
        let backup = BackupState {
            fk_next: fk.clone(),
            now: Vec::with_capacity(n),
            next: Vec::with_capacity(n),
            levers: vec![0.0; n],
            eps_v: Vec::with_capacity(32),
            eps_v_graded: Vec::with_capacity(32),
            committed: None,
            dogleg: None,
            elapsed: 0.0,
        };
        Ok(Self {
            backup,
            fk,
            observer,
            constraints: Constraints::with_capacity(capacity),
            solver: QpSolver::with_capacity(capacity, qp_settings(&params))?,
            model,
            limits,
            params,
            self_pairs,
            previous: None,
            spheres: vec![CapsuleSphere::new(&Point3::origin(), &Point3::origin(), 0.0); n],
            columns,
        })
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The parameters.
    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The self-collision pairs enforced.
    pub fn self_pairs(&self) -> &[(usize, usize)] {
        &self.self_pairs
    }

    /// The observer's current disturbance estimate.
    pub fn disturbance_estimate(&self) -> &VectorN {
        self.observer.estimate()
    }

    /// The constraints of the last step (`a . u >= b` rows).
    pub fn constraints(&self) -> &Constraints {
        &self.constraints
    }

    /// The dogleg the last [`step`](Self::step) applied, from that step's start (its first leg
    /// was the command); `None` when it applied anything else.
    pub fn dogleg(&self) -> Option<BasePath> {
        self.backup.dogleg
    }

    /// Forgets the previous step (observer estimate, warm start): call at episode start.
    pub fn reset(&mut self) {
        self.observer.reset();
        self.solver.clear_warm_start();
        self.previous = None;
        self.backup.committed = None;
        self.backup.dogleg = None;
        self.backup.elapsed = 0.0;
    }

    /// One filter step.
    ///
    /// # Arguments
    /// * `q`, `qdot` - measured joint positions and velocities.
    /// * `u_nom` - the nominal command.
    /// * `obstacles` - the latest obstacle measurements (same order every step).
    /// * `dt` - time since the previous step (s), used by the observer.
    ///
    /// # Returns
    /// The safe command (finite, inside the velocity bounds) and a [`Report`];
    /// `Err(NonFinite)` / `Err(InvalidArgument)` naming the bad input.
    pub fn step(
        &mut self,
        q: &VectorN,
        qdot: &VectorN,
        u_nom: &VectorN,
        obstacles: &[Obstacle],
        dt: Real,
    ) -> Result<(VectorN, Report)> {
        ensure_all_finite("q", q.iter())?;
        ensure_all_finite("qdot", qdot.iter())?;
        ensure_all_finite("u_nom", u_nom.iter())?;
        ensure_positive("dt", dt)?;
        if let Some((q_prev, u_prev)) = self.previous {
            self.observer.update(&q_prev, &u_prev, q, dt)?;
        }
        let (n_evaluated, h_min) = self.build_constraints(q, qdot, obstacles)?;
        let result = self.solver.solve(
            u_nom,
            &self.constraints,
            &self.limits.velocity_lo,
            &self.limits.velocity_hi,
        )?;
        let (u, backup, backup_survival) =
            if self.params.feasibility == Feasibility::Backup && !obstacles.is_empty() {
                self.gatekeeper(q, u_nom, &result.u, result.outcome, obstacles, dt)?
            } else {
                (result.u, BackupUse::NotChecked, Real::NAN)
            };
        self.backup.elapsed += dt;
        self.previous = Some((*q, u));
        let correction = (u - u_nom).norm();
        Ok((
            u,
            Report {
                outcome: result.outcome,
                intervened: correction > self.params.intervention_tolerance,
                correction,
                n_candidates: obstacles.len() * self.model.n_capsules(),
                n_evaluated,
                n_constraints: self.constraints.len(),
                n_active: result.n_active,
                h_min,
                slack: result.slack,
                iterations: result.iterations,
                max_violation: result.max_violation,
                backup,
                backup_survival,
            },
        ))
    }

    /// The gatekeeper: keeps the QP's answer `u_qp` if an escape is verified from the state it
    /// leads to, else applies a verified escape from now (module [`crate::backup`]); an escape
    /// that a structure ends may stop short of it (`verified_escape`). An answer
    /// that retreats against the nominal gives way to a verified escape from now that keeps
    /// more of the nominal's direction (docs/architecture.md, "Herding").
    fn gatekeeper(
        &mut self,
        q: &VectorN,
        u_nom: &VectorN,
        u_qp: &VectorN,
        outcome: QpOutcome,
        obstacles: &[Obstacle],
        dt: Real,
    ) -> Result<(VectorN, BackupUse, Real)> {
        let p = self.params;
        let (d_hat, e_d) = backup_disturbance(&p, &self.observer, self.backup.elapsed, dt)?;
        let b = &mut self.backup;
        // The last step's dogleg, `dt` on (the time since that step); any other answer of this
        // step forgets it.
        let last_dogleg = b.dogleg.take().map(|path| path.advanced(dt));
        // The posture now (the constraints were built at q + robot_horizon qdot).
        if p.variant.dynamic() && p.robot_horizon != 0.0 {
            self.model.forward(q, &mut b.fk_next)?;
            fill_levers(&self.model, &b.fk_next, &mut b.levers)?;
            fill_snapshots(&self.model, &b.fk_next, &b.levers, e_d, &mut b.now);
        } else {
            fill_levers(&self.model, &self.fk, &mut b.levers)?;
            fill_snapshots(&self.model, &self.fk, &b.levers, e_d, &mut b.now);
        }
        // The posture one step after the QP's answer.
        let q_next = q + (u_qp + d_hat) * dt;
        self.model.forward(&q_next, &mut b.fk_next)?;
        fill_snapshots(&self.model, &b.fk_next, &b.levers, e_d, &mut b.next);
        fill_eps_v(&p, obstacles, &mut b.eps_v);

        let (lo, hi) = (&self.limits.velocity_lo, &self.limits.velocity_hi);
        let stop_share = p.backup_stop_share;
        let mut buffer = [Vector3::zeros(); ESCAPE_DIRECTIONS + 2];
        let n = escape_candidates(b.committed, &self.limits, &d_hat, u_nom, &mut buffer);
        let candidates = &buffer[..n];
        // Escapes closest to where the nominal command drives the base are tried first.
        let reference = Vector3::new(u_nom[0], u_nom[1], 0.0);

        let base = |q: &VectorN| Point3::new(q[0], q[1], 0.0);
        let workspace = self.limits.workspace;
        let now = search_from_now(
            &p,
            &b.now,
            obstacles,
            &b.eps_v,
            workspace.map(|w| (base(q), w)),
        );
        let after = CheckSetup {
            capsules: &b.next,
            t0: dt,
            horizon: dt + (p.backup_horizon + p.backup_reserve),
            // Tightened: the QP's answer must leave `backup_buffer` more from moving obstacles
            // than the escapes from now need, so the committed escape stays verified through
            // the small changes of the next steps (their measurements, the escape's speed).
            moving_buffer: p.backup_buffer,
            static_buffer: p.backup_buffer * STATIC_BUFFER_SHARE,
            workspace: workspace.map(|w| (base(&q_next), w)),
            ..now
        };
        // Drive the base at v and hold the arm, cancelling the estimated disturbance.
        let command = |v: &Vector3| {
            let mut escape = -d_hat;
            escape[0] += v.x;
            escape[1] += v.y;
            escape.zip_zip_map(lo, hi, |x, l, h| x.max(l).min(h))
        };
        // A QP answer that drives the base back against the nominal (a mover coming head on,
        // say) is herded: retreating ahead of the mover keeps its barrier but can lead into a
        // dead end farther than the horizon. A verified escape from now that leaves less of
        // the caller's direction behind replaces it.
        let nominal = reference.try_normalize(1e-9);
        let cosine = |v: &Vector3| match (v.try_normalize(1e-9), nominal) {
            (Some(a), Some(r)) => a.dot(&r),
            _ => 0.0,
        };
        let qp_base = Vector3::new(u_qp[0], u_qp[1], 0.0);
        let qp_cosine = cosine(&qp_base);
        if qp_cosine < 0.0 && qp_base.norm() > HERDED_SPEED {
            // The QP's answer kept every barrier: the escape replacing it keeps the margin from
            // structures too (the escapes of the search below may use it, see `static_margin`).
            let aside = CheckSetup {
                static_margin: p.margin,
                ..now
            };
            let ahead = candidates
                .iter()
                .filter(|v| v.norm() > 1e-9 && cosine(v) > qp_cosine);
            if let Some(v) = first_verified(&aside, ahead, stop_share, dt) {
                b.committed = Some(v);
                return Ok((command(&v), BackupUse::Escape, now.horizon));
            }
        }
        if let Some(v) = first_verified(&after, candidates.iter(), stop_share, dt) {
            b.committed = Some(v);
            return Ok((*u_qp, BackupUse::QpVerified, after.horizon));
        }

        // The verified escape from now closest to the nominal direction (the least change of
        // what the caller wants; the committed one is not preferred here: re-committing to the
        // same retreat lets an obstacle herd the robot ahead of it).
        let skip = usize::from(b.committed.is_some());
        let order = || side_first(b.committed, &candidates[skip..]);
        // With `backup_reserve_escapes`, an escape that keeps the reserve comes first.
        let longer =
            (p.backup_reserve_escapes && p.backup_reserve > 0.0).then(|| keeping_reserve(&p, &now));
        let verified = longer
            .and_then(|s| first_verified(&s, order(), stop_share, dt).map(|v| (v, s.horizon)))
            .or_else(|| first_verified(&now, order(), stop_share, dt).map(|v| (v, now.horizon)));
        if verified.is_none() && p.backup_dogleg {
            // No straight or braking escape verifies: one that turns (or waits, then leaves)
            // may.
            if let Some(path) = dogleg_escape(&now, candidates, last_dogleg, dt) {
                b.committed = Some(path.first);
                b.dogleg = Some(path);
                return Ok((command(&path.first), BackupUse::Dogleg, now.horizon));
            }
        }
        let qp_feasible = !outcome.infeasible();
        // The escape with the least penetration, when every escape fails at once and no
        // command keeps every barrier (below).
        let mut least: Option<(Vector3, (Real, Real))> = None;
        let (v, survival, verified) = match verified {
            Some((v, horizon)) => (v, horizon, true),
            // Nothing verified: the escape that stays clear longest.
            None => {
                // With `backup_graded`, the escapes verified under the largest share of the
                // bounds come first: the full bounds' survival is the worst case of every
                // obstacle at once, and an escape that holds if each errs by half as much is a
                // better bet than one that survives a little longer in that worst case.
                let doglegs =
                    (p.backup_dogleg && p.backup_graded_dogleg).then_some((last_dogleg, dt));
                let graded = if p.backup_graded {
                    graded_escape(&now, candidates, doglegs, &mut b.eps_v_graded)
                } else {
                    None
                };
                if let Some((path, survival, _)) = graded {
                    if path.switch.is_finite() {
                        // A dogleg verified under a share of the bounds: its first leg as it
                        // is (a second solve would bend it off the path it was checked on),
                        // and the next step tries the same path one period on first.
                        b.committed = Some(path.first);
                        b.dogleg = Some(path);
                        let u = self.arm_dodge(command(&path.first))?;
                        return Ok((u, BackupUse::DoglegUnverified, survival));
                    }
                }
                let graded = graded.map(|(path, s, c)| (path.first, s, c));
                let best = match graded {
                    Some(pick) => pick,
                    None => longest_surviving(&now, candidates, skip, p.backup_hysteresis),
                };
                // Every escape fails at once (the robot is already within the tolerance and
                // the tube of something, typically a static structure it passes closely): the
                // ranking says nothing, and a feasible QP's answer keeps the barrier.
                if best.1 <= 0.0 {
                    if qp_feasible {
                        return Ok((*u_qp, BackupUse::QpUnverified, 0.0));
                    }
                    // ... and no command keeps every barrier now. The QP's least violation is
                    // the locally best command, which can keep the robot ahead of an obstacle
                    // faster than it for good; the escape that leaves every clearance soonest
                    // and least deep over the horizon replaces it if it does better by that
                    // measure (the QP's answer measured as a base motion, the arm held).
                    for v in candidates {
                        let depth = penetration_rank(&now, v, p.backup_structures_first);
                        if least.is_none_or(|(_, d)| depth < d) {
                            least = Some((*v, depth));
                        }
                    }
                }
                (best.0, best.1, false)
            }
        };
        let escape = command(&v);
        if verified {
            // Verified to keep every obstacle barrier h >= 0 over the horizon: applied as it is
            // (through the QP, rows of a static obstacle the escape passes could slow it down
            // until a moving one catches it).
            b.committed = Some(v);
            return Ok((escape, BackupUse::Escape, survival));
        }
        // No escape is verified: the longest-surviving one becomes the QP's nominal. A feasible
        // QP keeps every barrier while heading out of the closing trap (rather than on toward
        // the caller's goal); an infeasible one gives its least violation, the escape deciding
        // among the commands that achieve it. With `backup_direct`, an escape clear of every
        // structure over the horizon is applied as it is instead: the QP's rows of the
        // structures it passes would slow it to a crawl, and the answer would flip between that
        // crawl and the least-penetration escape step after step while a mover closes in.
        if p.backup_direct
            && survival > 0.0
            && now.check_structures(&v).verified
            && (!p.backup_direct_movers
                || !qp_feasible
                || keeps_mover_rows(&self.constraints, obstacles, &now, &escape))
        {
            b.committed = Some(v);
            let u = self.arm_dodge(escape)?;
            return Ok((u, BackupUse::EscapeUnverified, survival));
        }
        let (lo, hi) = (self.limits.velocity_lo, self.limits.velocity_hi);
        let res = self.solver.solve(&escape, &self.constraints, &lo, &hi)?;
        let u = if res.outcome == QpOutcome::Braking {
            escape
        } else {
            res.u
        };
        if let Some((w, depth)) = least {
            let moved = Vector3::new(u[0] + d_hat[0], u[1] + d_hat[1], 0.0);
            if depth < penetration_rank(&now, &moved, p.backup_structures_first) {
                b.committed = Some(w);
                let u = self.arm_dodge(command(&w))?;
                return Ok((u, BackupUse::EscapeUnverified, 0.0));
            }
        }
        b.committed = Some(v);
        Ok((u, BackupUse::EscapeUnverified, survival))
    }

    /// With `backup_arm_dodge`, the unverified `escape` with its base velocity pinned and the
    /// arm's joints chosen by this step's QP rows (their least violation when infeasible, the
    /// escape itself if the chain brakes); without it, `escape` as it is.
    fn arm_dodge(&mut self, escape: VectorN) -> Result<VectorN> {
        if !self.params.backup_arm_dodge {
            return Ok(escape);
        }
        let (mut lo, mut hi) = (self.limits.velocity_lo, self.limits.velocity_hi);
        for k in 0..2 {
            lo[k] = escape[k];
            hi[k] = escape[k];
        }
        let res = self.solver.solve(&escape, &self.constraints, &lo, &hi)?;
        Ok(if res.outcome == QpOutcome::Braking {
            escape
        } else {
            res.u
        })
    }

    /// Every escape the gatekeeper's search from now would check if the next
    /// [`step`](Self::step) were called with these arguments, in its order (the committed
    /// escape's slot first), each with its full verdict and the obstacle that ends it first.
    /// The filter is not changed: the observer's update of that step is made on a copy. The
    /// gatekeeper runs only with [`Feasibility::Backup`] and obstacles; this answers for any
    /// parameters. For diagnostics (it allocates): why no escape verified at a step, and which
    /// obstacle closed each way out.
    ///
    /// # Returns
    /// `Err(InvalidArgument)` for non-finite inputs or `dt <= 0`, as [`step`](Self::step).
    pub fn explain_escapes(
        &self,
        q: &VectorN,
        u_nom: &VectorN,
        obstacles: &[Obstacle],
        dt: Real,
    ) -> Result<Vec<EscapeVerdict>> {
        ensure_all_finite("q", q.iter())?;
        ensure_all_finite("u_nom", u_nom.iter())?;
        ensure_positive("dt", dt)?;
        let p = self.params;
        let mut observer = self.observer.clone();
        if let Some((q_prev, u_prev)) = self.previous {
            observer.update(&q_prev, &u_prev, q, dt)?;
        }
        let (d_hat, e_d) = backup_disturbance(&p, &observer, self.backup.elapsed, dt)?;
        let mut fk = FkState::new(&self.model);
        self.model.forward(q, &mut fk)?;
        let mut levers = vec![0.0; self.model.n_capsules()];
        fill_levers(&self.model, &fk, &mut levers)?;
        let mut now = Vec::new();
        fill_snapshots(&self.model, &fk, &levers, e_d, &mut now);
        let mut eps_v = Vec::new();
        fill_eps_v(&p, obstacles, &mut eps_v);
        let mut buffer = [Vector3::zeros(); ESCAPE_DIRECTIONS + 2];
        let n = escape_candidates(
            self.backup.committed,
            &self.limits,
            &d_hat,
            u_nom,
            &mut buffer,
        );
        let workspace = self
            .limits
            .workspace
            .map(|w| (Point3::new(q[0], q[1], 0.0), w));
        let setup = search_from_now(&p, &now, obstacles, &eps_v, workspace);
        let longer = keeping_reserve(&p, &setup);
        let mut scratch = Vec::new();
        let out = buffer[..n]
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let verdict = setup.check(v, Real::NEG_INFINITY);
                // The obstacle whose pairs fail soonest, the workspace aside (the full walk's
                // blocker is the one each obstacle's own walk would name: a unit test in
                // backup.rs compares them).
                let blocker = CheckSetup {
                    workspace: None,
                    ..setup
                }
                .check(v, Real::NEG_INFINITY)
                .blocker;
                let stop = if verdict.verified {
                    None
                } else {
                    stops_short(&setup, v, p.backup_stop_share, dt)
                };
                EscapeVerdict {
                    velocity: *v,
                    committed: k == 0 && self.backup.committed.is_some(),
                    verdict,
                    blocker,
                    stop,
                    keeps_reserve: verified_escape(&longer, v, p.backup_stop_share, dt).is_some(),
                    penetration: setup.penetration_parts(v, PENETRATION_SAMPLES),
                    graded_share: if verdict.verified {
                        None
                    } else {
                        GRADED_SHARES.into_iter().find(|&share| {
                            setup
                                .with_uncertainty_share(share, &mut scratch)
                                .verifies(v)
                        })
                    },
                }
            })
            .collect();
        Ok(out)
    }

    /// Fills [`constraints`](Self::constraints) for the state `(q, qdot)` and `obstacles`
    /// (the barrier half of [`step`](Self::step), public for benchmarks and diagnostics).
    ///
    /// # Returns
    /// The number of evaluated obstacle pairs and the smallest obstacle `h`.
    pub fn build_constraints(
        &mut self,
        q: &VectorN,
        qdot: &VectorN,
        obstacles: &[Obstacle],
    ) -> Result<(usize, Real)> {
        let p = self.params;
        let (horizon, robot_horizon) = if p.variant.dynamic() {
            (p.horizon, p.robot_horizon)
        } else {
            (0.0, 0.0)
        };
        let q_pred = q + qdot * robot_horizon;
        self.model.forward(&q_pred, &mut self.fk)?;
        self.columns.update(&self.model, &self.fk);
        let d_hat = clamped_estimate(&p, self.observer.estimate());
        let terms = PhiTerms::new(&p);
        self.constraints.clear();
        let (mut n_evaluated, mut h_min) = (0, Real::INFINITY);
        let capsules = self.model.capsules();
        let segments = self.fk.capsule_segments();
        for ((sphere, cap), [a0, a1]) in self.spheres.iter_mut().zip(capsules).zip(segments) {
            *sphere = CapsuleSphere::new(a0, a1, cap.radius);
        }

        for (j, obs) in obstacles.iter().enumerate() {
            let offset = obs.velocity * horizon;
            // A sphere around the obstacle at both its measured and its predicted position.
            let (centre, radius) = obs.bounding_sphere();
            let (centre, radius) = (centre + offset * 0.5, radius + 0.5 * offset.norm());
            let eps_v = p.eps_v_abs + p.eps_v_rel * obs.velocity.norm();
            let dh_dp_scale = p.margin + obs.safe_distance;
            let parts = capsules.iter().zip(segments).zip(&self.spheres);
            for (i, ((cap, [a0, a1]), sphere)) in parts.enumerate() {
                let reach = sphere.reach + dh_dp_scale;
                let gap = (sphere.centre - centre).norm() - reach - radius;
                if gap > p.activation_distance {
                    continue;
                }
                n_evaluated += 1;
                // The barrier holds at the obstacle's measured position and at its predicted one
                // (p + T v_hat): the predicted position alone lets a link trail an obstacle
                // that moves away from it while touching where it is now.
                let mut res = obs.closest_to_segment(a0, a1, &Vector3::zeros());
                if horizon > 0.0 {
                    let ahead = obs.closest_to_segment(a0, a1, &offset);
                    if ahead.d2 < res.d2 {
                        res = ahead;
                    }
                }
                let big_r = cap.radius + obs.radius() + dh_dp_scale;
                let h = res.d2 - big_r * big_r;
                h_min = h_min.min(h);
                if res.d2.sqrt() - big_r > p.activation_distance {
                    continue;
                }
                let w: Vector3 = (res.point_on_segment - res.point_on_shape) * 2.0;
                let mut dh_dq = VectorN::zeros();
                self.columns.add_point_gradient(
                    &self.model,
                    cap.body,
                    &res.point_on_segment,
                    &w,
                    &mut dh_dq,
                );
                let dh_dp = -w;
                let n2 = dh_dq.norm_squared();
                let phi = terms.eval(h, &dh_dq, n2, Some((&dh_dp, &obs.velocity, eps_v)), &d_hat);
                push_row(
                    &mut self.constraints,
                    p.min_row_norm,
                    (&dh_dq, n2.sqrt()),
                    phi,
                    tag::pair(tag::OBSTACLE, i, j),
                    true,
                );
            }
        }

        if p.self_collision {
            for (k, &(i, j)) in self.self_pairs.iter().enumerate() {
                let (Some(ci), Some(cj)) = (capsules.get(i), capsules.get(j)) else {
                    continue;
                };
                let (Some(&[a0, a1]), Some(&[b0, b1])) = (segments.get(i), segments.get(j)) else {
                    continue;
                };
                let big_r = ci.radius + cj.radius + p.self_margin;
                if let (Some(si), Some(sj)) = (self.spheres.get(i), self.spheres.get(j)) {
                    if si.lower_bound(sj) - big_r > p.activation_distance + SELF_CULL_SLACK {
                        continue;
                    }
                }
                let res = crate::geometry::closest_points_segment_segment(&a0, &a1, &b0, &b1);
                if res.d2.sqrt() - big_r > p.activation_distance {
                    continue;
                }
                let h = res.d2 - big_r * big_r;
                let w: Vector3 = (res.point_a - res.point_b) * 2.0;
                let mut dh_dq = VectorN::zeros();
                self.columns.add_pair_gradient(
                    &self.model,
                    (ci.body, &res.point_a),
                    (cj.body, &res.point_b),
                    &w,
                    &mut dh_dq,
                );
                let n2 = dh_dq.norm_squared();
                let phi = terms.eval(h, &dh_dq, n2, None, &d_hat);
                push_row(
                    &mut self.constraints,
                    p.min_row_norm,
                    (&dh_dq, n2.sqrt()),
                    phi,
                    tag::pair(tag::SELF, k, 0),
                    false,
                );
            }
        }

        if p.floor {
            for (i, (cap, [a0, a1])) in capsules.iter().zip(segments).enumerate() {
                let low: Point3 = if a0.z <= a1.z { *a0 } else { *a1 };
                let h = low.z - cap.radius - p.floor_margin;
                if h > p.activation_distance {
                    continue;
                }
                let mut dh_dq = VectorN::zeros();
                self.columns.add_point_gradient(
                    &self.model,
                    cap.body,
                    &low,
                    &Vector3::z(),
                    &mut dh_dq,
                );
                let n2 = dh_dq.norm_squared();
                let phi = terms.eval(h, &dh_dq, n2, None, &d_hat);
                push_row(
                    &mut self.constraints,
                    p.min_row_norm,
                    (&dh_dq, n2.sqrt()),
                    phi,
                    tag::pair(tag::FLOOR, i, 0),
                    false,
                );
            }
        }

        // Joint-limit and workspace barriers `q_k - lo` and `hi - q_k`: rows `+-e_k` of norm 1.
        let mut push_range = |k: usize, lo: Real, hi: Real, kind: u64| {
            let mut e = VectorN::zeros();
            e[k] = 1.0;
            let phi_lo = terms.eval_unit(q_pred[k] - lo, d_hat[k]);
            push_row(
                &mut self.constraints,
                p.min_row_norm,
                (&e, 1.0),
                phi_lo,
                tag::pair(kind, k, 0),
                false,
            );
            let phi_hi = terms.eval_unit(hi - q_pred[k], -d_hat[k]);
            push_row(
                &mut self.constraints,
                p.min_row_norm,
                (&(-e), 1.0),
                phi_hi,
                tag::pair(kind, k, 1),
                false,
            );
        };
        if p.joint_limits {
            for (k, range) in self.limits.position.iter().enumerate() {
                if let Some((lo, hi)) = *range {
                    push_range(k, lo, hi, tag::LIMIT);
                }
            }
        }
        if let Some([x_min, x_max, y_min, y_max]) = self.limits.workspace {
            push_range(0, x_min, x_max, tag::WORKSPACE);
            push_range(1, y_min, y_max, tag::WORKSPACE);
        }
        Ok((n_evaluated, h_min))
    }
}

/// Fills `out` with the gatekeeper's candidates for one step and returns how many: the
/// [`order_candidates`] order around `u_nom`'s base velocity, each direction at the fastest
/// speed the base's bounds allow once `d_hat` is cancelled ([`escape_velocity`]). The step and
/// [`Filter::explain_escapes`] share it, so that the explanation lists what the step tries.
fn escape_candidates(
    committed: Option<Vector3>,
    limits: &Limits,
    d_hat: &VectorN,
    u_nom: &VectorN,
    out: &mut [Vector3; ESCAPE_DIRECTIONS + 2],
) -> usize {
    let (lo, hi) = (&limits.velocity_lo, &limits.velocity_hi);
    let (lo2, hi2, dh2) = ([lo[0], lo[1]], [hi[0], hi[1]], [d_hat[0], d_hat[1]]);
    let reference = Vector3::new(u_nom[0], u_nom[1], 0.0);
    order_candidates(committed, &reference, out, |dir| {
        escape_velocity(dir, lo2, hi2, dh2)
    })
}

/// Whether `setup` verifies the escape at `v`: straight over the horizon, or else, when a
/// structure or the workspace's edge ends the straight escape after `t` seconds, as the backup
/// that drives for `share t` and then stands still (stopping short of structures; none for
/// `share = 0` or standing still). The drive must last at least the control period `dt`, for
/// which the escape's command is held.
///
/// # Returns
/// `Some(INFINITY)` for the straight escape, `Some(stop)` with the drive time (s from
/// `setup.t0`) for the stopping one, `None` when neither verifies.
fn verified_escape(setup: &CheckSetup<'_>, v: &Vector3, share: Real, dt: Real) -> Option<Real> {
    if setup.verifies(v) {
        return Some(Real::INFINITY);
    }
    stops_short(setup, v, share, dt)
}

/// The first of `candidates`, in their order, that [`verified_escape`] verifies (straight or
/// stopping short of a structure).
fn first_verified<'a>(
    setup: &CheckSetup<'_>,
    mut candidates: impl Iterator<Item = &'a Vector3>,
    share: Real,
    dt: Real,
) -> Option<Vector3> {
    candidates
        .find(|v| verified_escape(setup, v, share, dt).is_some())
        .copied()
}

/// The stopping half of [`verified_escape`]: the drive time of the backup that stops short of
/// the structure ending the straight escape at `v`, if that backup verifies.
fn stops_short(setup: &CheckSetup<'_>, v: &Vector3, share: Real, dt: Real) -> Option<Real> {
    if share <= 0.0 || v.norm() < 1e-9 {
        return None;
    }
    // The stop is placed by the escapes' own clearance from structures
    // (`CheckSetup::static_margin`): outside the barrier's margin band by default, inside it
    // with `backup_band_share` 1. (Outside the band while the straight escapes used it,
    // scenario B collided in 2 of 200 episodes: docs/architecture.md.)
    let walls = setup.check_structures(v);
    if walls.verified {
        // Something that moves ends it: stopping does not help against that.
        return None;
    }
    let stop = (walls.survival - setup.t0) * share;
    (stop >= dt && setup.check_stopping(v, stop, setup.horizon).verified).then_some(stop)
}

/// The search from now (`now`) over `backup_horizon + backup_reserve`: the escapes that keep
/// the reserve, which `backup_reserve_escapes` prefers and [`EscapeVerdict::keeps_reserve`]
/// reports.
fn keeping_reserve<'a>(p: &FilterParams, now: &CheckSetup<'a>) -> CheckSetup<'a> {
    CheckSetup {
        horizon: p.backup_horizon + p.backup_reserve,
        ..*now
    }
}

/// What the backup command cancels of the disturbance (`d_hat`, the observer's estimate, for
/// the variants with the disturbance term) and the bound `e_d` on what it cannot (the
/// observer's error bound at `elapsed - dt`, else `omega0`).
fn backup_disturbance(
    p: &FilterParams,
    observer: &DisturbanceObserver,
    elapsed: Real,
    dt: Real,
) -> Result<(VectorN, Real)> {
    if p.variant.disturbance_term() {
        let t = (elapsed - dt).max(0.0);
        let e = estimation_error_bound(p.omega0, p.alpha, p.mu, p.omega1, t)?
            + sampling_error_bound(p.alpha, p.omega1, dt, t)?;
        Ok((clamped_estimate(p, observer.estimate()), e))
    } else {
        Ok((VectorN::zeros(), p.omega0))
    }
}

/// The estimate the filter uses: with the backup and `clamp_estimate`, the observer's `d_hat`
/// projected onto the ball `|d| <= omega0` the disturbance is known to stay in (for any `d` in
/// the ball, `|P(d_hat) - d| <= |d_hat - d|`: the error bound holds for the projection too).
fn clamped_estimate(p: &FilterParams, d_hat: &VectorN) -> VectorN {
    let n = d_hat.norm();
    if p.clamp_estimate && p.feasibility == Feasibility::Backup && n > p.omega0 {
        d_hat * (p.omega0 / n)
    } else {
        *d_hat
    }
}

/// Per obstacle, the backup check's isotropic velocity error bound: `eps_v = eps_v_abs +
/// eps_v_rel |v_hat|`, or `eps_v_abs` alone when `eps_v_along` puts the relative part on the
/// measured velocity's line (`CheckSetup::along`).
fn fill_eps_v(p: &FilterParams, obstacles: &[Obstacle], out: &mut Vec<Real>) {
    out.clear();
    let (rel, _) = eps_v_rel_split(p);
    out.extend(
        obstacles
            .iter()
            .map(|o| p.eps_v_abs + rel * o.velocity.norm()),
    );
}

/// `eps_v_rel` split into `(isotropic, along the measured velocity)`: all of it along with
/// `eps_v_along`, all of it isotropic without.
fn eps_v_rel_split(p: &FilterParams) -> (Real, Real) {
    if p.eps_v_along {
        (0.0, p.eps_v_rel)
    } else {
        (p.eps_v_rel, 0.0)
    }
}

/// The check of the escapes from now (the gatekeeper's herding search and step 4): from
/// the capsules `now` at `t0 = 0` over `backup_horizon`, keeping `backup_margin` beyond the
/// filter's margin from moving obstacles (none beyond it from structures, whose margin band an escape
/// may use: [`CheckSetup::static_margin`]).
fn search_from_now<'a>(
    p: &FilterParams,
    now: &'a [CapsuleSnapshot],
    obstacles: &'a [Obstacle],
    eps_v: &'a [Real],
    workspace: Option<(Point3, [Real; 4])>,
) -> CheckSetup<'a> {
    CheckSetup {
        capsules: now,
        obstacles,
        eps_v,
        t0: 0.0,
        horizon: p.backup_horizon,
        margin: p.margin,
        tolerance: p.backup_margin,
        moving_buffer: 0.0,
        static_buffer: 0.0,
        // Structures: the escape may use this share of the barrier's margin band (see
        // `static_margin`).
        static_margin: p.margin * (1.0 - p.backup_band_share),
        tube_gain: BACKUP_FEEDBACK_GAIN,
        turn: p.backup_turn,
        path_turn: p.backup_path_turn,
        along: eps_v_rel_split(p).1,
        pieces: ALONG_PIECES,
        accel_scale: p.backup_accel_scale,
        workspace,
    }
}

/// The escape of `candidates` that stays clear longest under `now`'s bounds, then the one with
/// the largest clearance: `(v, survival, clearance)`. The first `committed` slots (the escape
/// committed at the last step) count `hysteresis` longer, so that the choice does not flip step
/// after step between directions whose survivals differ by less than that; an escape that fails
/// at once gets no bonus (it has nothing to commit to).
fn longest_surviving(
    now: &CheckSetup<'_>,
    candidates: &[Vector3],
    committed: usize,
    hysteresis: Real,
) -> (Vector3, Real, Real) {
    let mut best = (Vector3::zeros(), Real::NEG_INFINITY, Real::NEG_INFINITY);
    let mut best_rank = Real::NEG_INFINITY;
    for (k, v) in candidates.iter().enumerate() {
        let bonus = if k < committed { hysteresis } else { 0.0 };
        // A candidate whose survival falls below the best one's rank cannot win: its walk stops
        // there (the ranking is the same as with full walks).
        let verdict = now.check(v, best_rank - bonus);
        let rank = if verdict.survival > 0.0 {
            verdict.survival + bonus
        } else {
            verdict.survival
        };
        if (rank, verdict.clearance) > (best_rank, best.2) {
            best = (*v, verdict.survival, verdict.clearance);
            best_rank = rank;
        }
    }
    best
}

/// How many first legs the dogleg search turns from: the straight escapes that survive longest.
const DOGLEG_FIRST_LEGS: usize = 6;

/// Where along a first leg's straight survival the dogleg search turns, latest first.
const DOGLEG_SWITCH_SHARES: [Real; 3] = [0.9, 0.6, 0.3];

/// A verified dogleg from now (`now.t0` is 0): the previous step's dogleg one period on, if it
/// still verifies, else the first verified of the paths that drive (or stand) at one of the
/// [`DOGLEG_FIRST_LEGS`] longest-surviving `candidates` for a whole number of control periods
/// `dt` (a share of its straight survival, [`DOGLEG_SWITCH_SHARES`]) and then at another
/// candidate. The first leg lasts at least `dt`, for which its command is held.
fn dogleg_escape(
    now: &CheckSetup<'_>,
    candidates: &[Vector3],
    last: Option<BasePath>,
    dt: Real,
) -> Option<BasePath> {
    if let Some(path) = last {
        if path.switch.is_finite()
            && path.switch >= dt
            && now.check_path(&path, now.horizon).verified
        {
            return Some(path);
        }
    }
    // The longest-surviving first legs, longest first (insertion into a short list), and what
    // ends each candidate's straight escape: a dogleg fails on its second leg (the first one
    // survives past the switch), most often at the obstacle that ends that leg's straight
    // escape, so its pairs are walked first (the verdict is the same in any order).
    let mut firsts: [(Real, usize); DOGLEG_FIRST_LEGS] =
        [(Real::NEG_INFINITY, 0); DOGLEG_FIRST_LEGS];
    let mut blockers = [None; ESCAPE_DIRECTIONS + 2];
    for (k, v) in candidates.iter().enumerate() {
        let verdict = now.check(v, Real::NEG_INFINITY);
        if let Some(b) = blockers.get_mut(k) {
            *b = verdict.blocker;
        }
        let mut slot = (verdict.survival, k);
        for entry in firsts.iter_mut() {
            if slot.0 > entry.0 {
                std::mem::swap(entry, &mut slot);
            }
        }
    }
    for &(survival, k) in &firsts {
        let first = candidates[k];
        let legs = (survival - now.t0) / dt;
        let mut last_periods = 0.0;
        for share in DOGLEG_SWITCH_SHARES {
            let periods = (legs * share).floor();
            if periods < 1.0 || periods == last_periods {
                continue;
            }
            last_periods = periods;
            for (m, then) in candidates.iter().enumerate() {
                if (then - first).norm() < 1e-9 {
                    continue;
                }
                let path = BasePath {
                    first,
                    switch: periods * dt,
                    then: *then,
                };
                let lead = blockers.get(m).copied().flatten();
                if now.check_path_led(&path, now.horizon, lead).verified {
                    return Some(path);
                }
            }
        }
    }
    None
}

/// The shares of every obstacle's uncertainty under which `backup_graded` looks for an escape
/// when none verifies under the full bounds, largest first.
const GRADED_SHARES: [Real; 3] = [0.5, 0.25, 0.125];

/// The escape of `candidates` verified under the largest of [`GRADED_SHARES`] of `now`'s
/// uncertainty ([`CheckSetup::with_uncertainty_share`]), the longest-surviving of those under
/// the full bounds (then the largest clearance): `(path, survival, clearance)` under the full
/// bounds. At a share where no straight escape verifies, with `doglegs` (the last step's
/// dogleg and the step's `dt`), the dogleg search's first path verified under that share
/// ([`dogleg_escape`]). `None` when nothing verifies even under the smallest share. `scratch`
/// holds the scaled `eps_v`.
fn graded_escape(
    now: &CheckSetup<'_>,
    candidates: &[Vector3],
    doglegs: Option<(Option<BasePath>, Real)>,
    scratch: &mut Vec<Real>,
) -> Option<(BasePath, Real, Real)> {
    for share in GRADED_SHARES {
        let shrunk = now.with_uncertainty_share(share, scratch);
        let mut best: Option<(Vector3, Real, Real)> = None;
        for v in candidates {
            if !shrunk.verifies(v) {
                continue;
            }
            let verdict = now.check(v, Real::NEG_INFINITY);
            if best.is_none_or(|(_, s, c)| (verdict.survival, verdict.clearance) > (s, c)) {
                best = Some((*v, verdict.survival, verdict.clearance));
            }
        }
        if let Some((v, s, c)) = best {
            return Some((BasePath::straight(v), s, c));
        }
        // No straight escape at this share: a dogleg verified under it, searched as from now.
        if let Some((last, dt)) = doglegs {
            if let Some(path) = dogleg_escape(&shrunk, candidates, last, dt) {
                let verdict = now.check_path(&path, Real::NEG_INFINITY);
                return Some((path, verdict.survival, verdict.clearance));
            }
        }
    }
    None
}

/// The QP's settings for `params`: the paper's shared slack for [`Feasibility::None`], the
/// lexicographic least violation by priority class otherwise.
fn qp_settings(params: &FilterParams) -> QpSettings {
    QpSettings {
        relaxation: if params.feasibility.extended() {
            Relaxation::LeastViolation
        } else {
            Relaxation::SharedSlack
        },
        ..QpSettings::default()
    }
}

/// Times at which [`CheckSetup::penetration`] measures an escape that fails at once (every
/// 0.083 s over the default 1 s horizon; chosen as every 0.05 s over the 0.6 s it was then).
const PENETRATION_SAMPLES: usize = 13;

/// What ranks the escapes when every one fails at once (the least first): the penetration
/// over the horizon ([`CheckSetup::penetration`]), or with `structures_first` its part from the
/// structures and the workspace, then its part from the movers. A structure's clearance is
/// known but for the robot's own tube; a mover's shortfall is its predicted worst case.
fn penetration_rank(now: &CheckSetup<'_>, v: &Vector3, structures_first: bool) -> (Real, Real) {
    let parts = now.penetration_parts(v, PENETRATION_SAMPLES);
    if structures_first {
        (parts.structures, parts.movers)
    } else {
        (parts.total, 0.0)
    }
}

/// The base speed (m/s) above which a QP answer against the nominal counts as a retreat.
const HERDED_SPEED: Real = 0.05;

/// The share of `backup_buffer` the QP's answer must leave from static obstacles: they do not
/// move, but between two steps the posture and the escape's speed (through `d_hat`) change a
/// little; with no buffer from them the robot crept into tight passages (scenario B's archway)
/// until no escape verified any more.
const STATIC_BUFFER_SHARE: Real = 0.25;

/// Standing still is tried before the escape directions whose cosine to the nominal direction is
/// below this (waiting for traffic to pass keeps the robot where its nominal wants it, an escape
/// sideways may take it off its way). At 1.0 it comes before every direction except one lying
/// exactly along the nominal (cosine 1.0 to rounding, as for a nominal straight along +y), which
/// stays first; that is the behaviour the README's figures were measured with.
const STOP_BEFORE_COSINE: Real = 1.0;

/// Fills `out` with the backup velocities in the order they are tried and returns how many:
/// the committed escape (re-scaled to the current bounds), then the [`ESCAPE_DIRECTIONS`]
/// directions by their angle to `reference` (the nominal base velocity: the escape that
/// changes the caller's command least comes first), standing still at [`STOP_BEFORE_COSINE`] (or
/// first, when `reference` is zero). `velocity` maps a unit direction to its escape velocity.
///
/// Everything after the committed escape is the full set, standing still included when it is
/// the committed one: the search from now skips the committed slot (the gatekeeper's step 4), and a committed stop that was not also in its own place was never tried there again. A robot
/// waiting for traffic then lost its verified wait as soon as the QP's answer failed, and was
/// left to the unverified ranking (`gen-easy-mixed-1324` and `gen-hard-mixed-1744` collided so).
fn order_candidates(
    committed: Option<Vector3>,
    reference: &Vector3,
    out: &mut [Vector3; ESCAPE_DIRECTIONS + 2],
    velocity: impl Fn(&Vector3) -> Vector3,
) -> usize {
    let mut n = 0;
    let mut push = |v: Vector3, out: &mut [Vector3; ESCAPE_DIRECTIONS + 2]| {
        if let Some(slot) = out.get_mut(n) {
            *slot = v;
            n += 1;
        }
    };
    if let Some(v) = committed {
        push(
            v.try_normalize(1e-12)
                .map_or(Vector3::zeros(), |d| velocity(&d)),
            out,
        );
    }
    // Each direction's sine and cosine once per step (the sort below compares them often).
    let dirs: [Vector3; ESCAPE_DIRECTIONS] = std::array::from_fn(escape_direction);
    let Some(r) = reference.try_normalize(1e-9) else {
        push(Vector3::zeros(), out);
        for d in &dirs {
            push(velocity(d), out);
        }
        return n;
    };
    // Directions by decreasing cosine to the reference (insertion sort of 16 indices).
    let cos: [Real; ESCAPE_DIRECTIONS] = std::array::from_fn(|k| dirs[k].dot(&r));
    let mut order: [usize; ESCAPE_DIRECTIONS] = std::array::from_fn(|k| k);
    for i in 1..ESCAPE_DIRECTIONS {
        let mut j = i;
        while j > 0 && cos[order[j]] > cos[order[j - 1]] {
            order.swap(j, j - 1);
            j -= 1;
        }
    }
    let mut stopped = false;
    for k in order {
        if !stopped && cos[k] < STOP_BEFORE_COSINE {
            push(Vector3::zeros(), out);
            stopped = true;
        }
        push(velocity(&dirs[k]), out);
    }
    if !stopped {
        push(Vector3::zeros(), out);
    }
    n
}

/// `candidates` in their order, those that keep to the committed escape's side (a
/// non-negative dot product with it: standing still does) first, then the ones that turn back
/// against it. Flipping between opposite sides of an obstacle from step to step loses the time
/// either side offered (an overtaking mover and a slow one ahead closed such a gap on a robot
/// whose escapes alternated left and right).
fn side_first(
    committed: Option<Vector3>,
    candidates: &[Vector3],
) -> impl Iterator<Item = &Vector3> {
    let keeps = move |v: &&Vector3| committed.is_none_or(|c| c.dot(v) >= 0.0);
    let turns = move |v: &&Vector3| !keeps(v);
    candidates
        .iter()
        .filter(keeps)
        .chain(candidates.iter().filter(turns))
}

/// For each capsule, the largest Frobenius norm of the point Jacobian over its axis (the
/// norm is convex in the point, so its largest value is at an endpoint): a bound on how fast
/// the capsule moves for a joint-velocity error of unit norm.
fn fill_levers(model: &RobotModel, fk: &FkState, levers: &mut [Real]) -> Result<()> {
    let mut jac = Jacobian::zeros();
    for ((lever, cap), ends) in levers
        .iter_mut()
        .zip(model.capsules())
        .zip(fk.capsule_segments())
    {
        *lever = 0.0;
        for p in ends {
            model.point_jacobian(fk, cap.body, p, &mut jac)?;
            *lever = lever.max(jac.norm());
        }
    }
    Ok(())
}

/// How far (in the rows' units) a command may fall short of a row and still keep it: far
/// above the rounding of `a . u`, far below any margin the rows carry.
const ROW_KEPT_TOLERANCE: Real = 1e-9;

/// Whether `u` keeps every QP row of an obstacle that `check` treats as moving (the rows of
/// structures, self-collision, limits and the workspace are not looked at).
fn keeps_mover_rows(
    constraints: &Constraints,
    obstacles: &[Obstacle],
    check: &CheckSetup<'_>,
    u: &VectorN,
) -> bool {
    constraints.iter().all(|row| {
        let Some(j) = tag::obstacle_of(row.tag) else {
            return true;
        };
        match obstacles.get(j) {
            Some(obs) if check.moves(obs) => {
                row.a.dot(u) >= row.b - ROW_KEPT_TOLERANCE * (1.0 + row.b.abs())
            }
            _ => true,
        }
    })
}

/// The capsules of `fk` as backup snapshots drifting at `e_d` times their lever.
fn fill_snapshots(
    model: &RobotModel,
    fk: &FkState,
    levers: &[Real],
    e_d: Real,
    out: &mut Vec<CapsuleSnapshot>,
) {
    out.clear();
    let parts = model
        .capsules()
        .iter()
        .zip(fk.capsule_segments())
        .zip(levers);
    out.extend(
        parts.map(|((cap, [a0, a1]), lever)| {
            CapsuleSnapshot::new(*a0, *a1, cap.radius, e_d * lever)
        }),
    );
}

/// How much farther (m) than the activation distance a self-collision pair's bounding-sphere
/// bound must be before the pair is skipped without its exact query: far above the rounding
/// of the bound (`~1e-16` of the coordinates), so the cull never drops a pair the exact test
/// would keep.
const SELF_CULL_SLACK: Real = 1e-9;

/// A capsule's bounding sphere for one step: the segment's midpoint, half its length, and half
/// its length plus the capsule radius (the sphere's radius).
#[derive(Debug, Clone, Copy, PartialEq)]
struct CapsuleSphere {
    centre: Point3,
    half_length: Real,
    reach: Real,
}

impl CapsuleSphere {
    fn new(a0: &Point3, a1: &Point3, radius: Real) -> Self {
        let half_length = 0.5 * (a1 - a0).norm();
        Self {
            centre: nalgebra::center(a0, a1),
            half_length,
            reach: half_length + radius,
        }
    }

    /// A lower bound on the distance between the two segments: every point of a segment is
    /// within half its length of its midpoint.
    fn lower_bound(&self, other: &Self) -> Real {
        (self.centre - other.centre).norm() - self.half_length - other.half_length
    }
}

/// Adds the row `dh/dq . u >= -phi`. A row whose gradient vanishes is a barrier `u` cannot
/// affect: for obstacles (`keep_null`) it stays in when violated (`phi < 0`), which makes the QP
/// infeasible and the relaxed QP reports the slack honestly; for self-collision, floor and limit
/// barriers of links that cannot move in that direction it is dropped.
///
/// The gradient comes with its norm, which the caller has at hand.
fn push_row(
    constraints: &mut Constraints,
    min_row_norm: Real,
    (dh_dq, norm): (&VectorN, Real),
    phi: Real,
    tag: u64,
    keep_null: bool,
) {
    if norm > min_row_norm || (keep_null && phi < 0.0) {
        constraints.push_with_priority(dh_dq, -phi, tag, tag::priority(tag));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backup::CapsuleSnapshot;

    /// A robot capsule of radius 0.2 standing upright on the origin.
    fn upright_capsule() -> CapsuleSnapshot {
        CapsuleSnapshot::new(
            Point3::new(0.0, 0.0, 0.1),
            Point3::new(0.0, 0.0, 1.0),
            0.2,
            0.0,
        )
    }

    #[test]
    fn the_clamped_estimate_never_moves_away_from_a_disturbance_inside_the_bound() {
        // Brute force: estimates inside and outside the ball, disturbances inside it.
        let p = FilterParams {
            omega0: 0.5,
            ..FilterParams::default()
        };
        let mut unit = crate::backup::tests::uniform(0x2545_f491_4f6c_dd1d);
        let mut uniform = move || 2.0 * unit() - 1.0;
        for k in 0..2000 {
            let estimate = VectorN::from_fn(|_, _| uniform()) * (0.1 + 0.002 * k as Real);
            let used = clamped_estimate(&p, &estimate);
            assert!(used.norm() <= p.omega0 * (1.0 + 1e-12));
            if estimate.norm() <= p.omega0 {
                assert_eq!(
                    used, estimate,
                    "an estimate inside the ball is kept to the bit"
                );
            } else {
                let cos = used.dot(&estimate) / (used.norm() * estimate.norm());
                assert!(
                    (cos - 1.0).abs() < 1e-12,
                    "the projection keeps the direction"
                );
            }
            for _ in 0..20 {
                let d = VectorN::from_fn(|_, _| uniform());
                let d = d * (p.omega0 * uniform().abs() / d.norm());
                assert!((used - d).norm() <= (estimate - d).norm() + 1e-12);
            }
            // The paper's filter and the switch off: the estimate as it is.
            for q in [
                FilterParams {
                    feasibility: Feasibility::None,
                    ..p
                },
                FilterParams {
                    clamp_estimate: false,
                    ..p
                },
            ] {
                assert_eq!(clamped_estimate(&q, &estimate), estimate);
            }
        }
    }

    /// A static pillar 10 cm square and 1.2 m tall centred at `(x, y)`.
    fn pillar(x: Real, y: Real) -> Obstacle {
        Obstacle::cuboid(
            Point3::new(x, y, 0.6),
            crate::math::Matrix3::identity(),
            Vector3::new(0.05, 0.05, 0.6),
            crate::obstacle::CuboidModel::Exact,
            Vector3::zeros(),
        )
        .unwrap()
    }

    #[test]
    fn an_escape_toward_a_pillar_verifies_by_stopping_short_unless_told_not_to() {
        // A robot capsule (radius 0.2) and a pillar whose face is 0.8 m ahead: over 1 s the
        // straight escape at 1 m/s runs into it, the one that stops at 0.9 of that time not.
        let caps = [upright_capsule()];
        let obs = [pillar(0.85, 0.0)];
        let eps = [0.0];
        let p = FilterParams::default();
        let s = search_from_now(&p, &caps, &obs, &eps, None);
        let ahead = Vector3::new(1.0, 0.0, 0.0);
        let dt = 0.02;
        let stop = verified_escape(&s, &ahead, 0.9, dt).expect("stops short");
        assert!(stop > dt && stop < 0.6, "{stop}");
        // It stands short of the pillar by more than the check's tolerance.
        assert!(0.8 - 0.2 - stop > p.backup_margin, "{stop}");
        assert_eq!(verified_escape(&s, &ahead, 0.0, dt), None);
        // Sideways: straight, no stop; standing still never needs one.
        let side = Vector3::new(0.0, 1.0, 0.0);
        assert_eq!(verified_escape(&s, &side, 0.9, dt), Some(Real::INFINITY));
        assert_eq!(
            verified_escape(&s, &Vector3::zeros(), 0.9, dt),
            Some(Real::INFINITY)
        );
        // Touching the pillar already: no drive of one control period fits.
        let close = [pillar(0.26, 0.0)];
        let near = search_from_now(&p, &caps, &close, &eps, None);
        assert_eq!(verified_escape(&near, &ahead, 0.9, dt), None);
    }

    #[test]
    fn the_dogleg_search_keeps_the_last_dogleg_while_it_verifies() {
        // The workspace leaves a lane toward -y; a sphere crosses it now, another comes head
        // on. No straight escape verifies; waiting 0.7 s and then taking the lane does.
        let caps = [upright_capsule()];
        let obs = crate::backup::tests::lane_traffic(1.3);
        let eps = [0.02, 0.02];
        let p = FilterParams {
            backup_turn: 0.0,
            ..FilterParams::default()
        };
        let lane = Some((Point3::origin(), [-0.3, 0.3, -3.0, 0.3]));
        let s = search_from_now(&p, &caps, &obs, &eps, lane);
        let mut candidates = vec![Vector3::zeros()];
        candidates.extend((0..ESCAPE_DIRECTIONS).map(escape_direction));
        let dt = 0.02;
        assert!(candidates.iter().all(|v| !s.verifies(v)));
        let found = dogleg_escape(&s, &candidates, None, dt).expect("a dogleg");
        assert!(s.check_path(&found, s.horizon).verified);
        assert!(found.switch >= dt && found.first != found.then);
        // A verified last dogleg comes first, even where the search would pick another.
        let wait = BasePath {
            first: Vector3::zeros(),
            switch: 0.7,
            then: Vector3::new(0.0, -1.0, 0.0),
        };
        assert!(s.check_path(&wait, s.horizon).verified);
        assert_ne!(wait, found);
        assert_eq!(dogleg_escape(&s, &candidates, Some(wait), dt), Some(wait));
        // One that no longer verifies, or whose first leg is shorter than a period, is not.
        let early = BasePath {
            switch: 0.2,
            ..wait
        };
        assert!(!s.check_path(&early, s.horizon).verified);
        assert_eq!(dogleg_escape(&s, &candidates, Some(early), dt), Some(found));
        let short = BasePath {
            switch: 0.5 * dt,
            ..found
        };
        assert_eq!(dogleg_escape(&s, &candidates, Some(short), dt), Some(found));
    }

    #[test]
    fn escapes_keep_the_margin_from_structures_unless_given_the_band() {
        // A capsule of radius 0.2 drives past a pillar 10 cm square whose face is 2 cm beside
        // its path: inside the barrier's 3 cm margin, outside the check's 5 mm tolerance.
        let caps = [upright_capsule()];
        let eps = [0.0];
        let beside = [pillar(0.5, 0.2 + 0.05 + 0.02)];
        let ahead = Vector3::new(1.0, 0.0, 0.0);
        let dt = 0.02;
        let p = FilterParams::default();
        assert_eq!(p.backup_band_share, 0.0);
        let with_band = FilterParams {
            backup_band_share: 1.0,
            ..p
        };
        // The default keeps the whole margin: driving on past it does not verify; with the
        // band it does.
        let keep = search_from_now(&p, &caps, &beside, &eps, None);
        assert!(!keep.verifies(&ahead));
        let band = search_from_now(&with_band, &caps, &beside, &eps, None);
        assert!(band.verifies(&ahead));
        // Stopping short of a pillar ahead (face 0.6 m beyond the capsule): by default the stop
        // leaves the margin and the tolerance; with the band only the tolerance.
        let front = [pillar(0.85, 0.0)];
        let gap = 0.8 - 0.2;
        let keep = search_from_now(&p, &caps, &front, &eps, None);
        let stop = verified_escape(&keep, &ahead, 0.9, dt).expect("stops short");
        assert!(gap - stop > p.margin + p.backup_margin, "{stop}");
        let band = search_from_now(&with_band, &caps, &front, &eps, None);
        let stop_band = verified_escape(&band, &ahead, 0.9, dt).expect("stops short");
        assert!(
            stop_band > stop && gap - stop_band > p.backup_margin,
            "{stop_band}"
        );
    }

    #[test]
    fn every_backup_use_has_its_own_name() {
        let names: Vec<&str> = BackupUse::ALL.iter().map(|u| u.name()).collect();
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
        let escaped: Vec<&str> = BackupUse::ALL
            .iter()
            .filter(|u| u.escaped())
            .map(|u| u.name())
            .collect();
        assert_eq!(
            escaped,
            ["escape", "dogleg", "escape_unverified", "dogleg_unverified"]
        );
    }

    #[test]
    fn the_candidates_after_the_committed_one_are_the_full_set() {
        let v = |x: Real, y: Real| Vector3::new(x, y, 0.0);
        let unit = |d: &Vector3| *d;
        let mut out = [Vector3::zeros(); ESCAPE_DIRECTIONS + 2];
        let uncommitted = {
            let n = order_candidates(None, &v(0.3, -1.0), &mut out, unit);
            out[..n].to_vec()
        };
        assert_eq!(uncommitted.len(), ESCAPE_DIRECTIONS + 1);
        assert_eq!(uncommitted.iter().filter(|c| c.norm() == 0.0).count(), 1);
        for committed in [v(0.0, 0.0), v(1.0, 0.0), v(0.6, -0.8)] {
            for reference in [v(0.3, -1.0), v(0.0, 0.0)] {
                let n = order_candidates(Some(committed), &reference, &mut out, unit);
                assert_eq!(out[0], committed.try_normalize(1e-12).unwrap_or_default());
                let rest = &out[1..n];
                assert_eq!(rest.len(), ESCAPE_DIRECTIONS + 1, "committed {committed:?}");
                // Standing still keeps its place, also when it is the committed escape.
                assert!(
                    rest.iter().any(|c| c.norm() == 0.0),
                    "committed {committed:?}"
                );
                if reference.norm() > 0.0 {
                    assert_eq!(rest, &uncommitted[..]);
                }
            }
        }
    }

    #[test]
    fn side_first_keeps_the_order_and_puts_reversals_last() {
        let v = |x: Real, y: Real| Vector3::new(x, y, 0.0);
        let cands = [
            v(-1.0, 0.0),
            v(0.0, 1.0),
            v(1.0, 0.0),
            v(0.0, -1.0),
            v(0.0, 0.0),
        ];
        let order =
            |c: Option<Vector3>| -> Vec<Vector3> { side_first(c, &cands).copied().collect() };
        // No committed escape, or standing still committed: the order is unchanged.
        assert_eq!(order(None), cands);
        assert_eq!(order(Some(v(0.0, 0.0))), cands);
        // Committed to +x: -x turns back and goes last, the others keep their order (a
        // perpendicular escape and standing still keep the side).
        assert_eq!(
            order(Some(v(0.8, 0.0))),
            [cands[1], cands[2], cands[3], cands[4], cands[0]]
        );
        // Committed to (1, 1): -x and -y both turn back, in their own order.
        assert_eq!(
            order(Some(v(1.0, 1.0))),
            [cands[1], cands[2], cands[4], cands[0], cands[3]]
        );
    }
}
