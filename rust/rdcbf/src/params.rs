//! The filter's parameters, their defaults (defined here, once) and the checks of the RDCBF
//! theorem's conditions.

use crate::error::{RdcbfError, Result};
use crate::math::Real;

/// Which barrier the filter enforces: the paper's method and its ablation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variant {
    /// Classic CBF: obstacles treated as static, no prediction, no `dh/dp` term.
    Cbf,
    /// Dynamic CBF: prediction over `horizon` and the `dh/dp v_hat` term.
    Dcbf,
    /// DCBF plus the disturbance-observer term.
    R1cbf,
    /// DCBF plus the velocity-error term.
    R2cbf,
    /// Both compensation terms: the paper's RDCBF.
    Rdcbf,
}

impl Variant {
    /// Every variant, in the paper's order.
    pub const ALL: [Variant; 5] = [
        Variant::Cbf,
        Variant::Dcbf,
        Variant::R1cbf,
        Variant::R2cbf,
        Variant::Rdcbf,
    ];

    /// The lower-case name (`"rdcbf"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Variant::Cbf => "cbf",
            Variant::Dcbf => "dcbf",
            Variant::R1cbf => "r1cbf",
            Variant::R2cbf => "r2cbf",
            Variant::Rdcbf => "rdcbf",
        }
    }

    /// Parses a lower-case name.
    ///
    /// # Example
    /// ```
    /// use rdcbf::params::Variant;
    /// assert_eq!(Variant::from_name("rdcbf").unwrap(), Variant::Rdcbf);
    /// assert!(Variant::from_name("mpc").is_err());
    /// ```
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|v| v.name() == name)
            .ok_or_else(|| RdcbfError::InvalidArgument {
                name: "variant",
                reason: format!("must be one of cbf, dcbf, r1cbf, r2cbf, rdcbf, got {name:?}"),
            })
    }

    /// Whether obstacles are predicted over the horizon and their velocity enters `phi`.
    pub fn dynamic(self) -> bool {
        self != Variant::Cbf
    }

    /// Whether the disturbance-observer term is included.
    pub fn disturbance_term(self) -> bool {
        matches!(self, Variant::R1cbf | Variant::Rdcbf)
    }

    /// Whether the velocity-error term is included.
    pub fn velocity_error_term(self) -> bool {
        matches!(self, Variant::R2cbf | Variant::Rdcbf)
    }
}

/// How the filter keeps its answer safe when the CBF-QP alone cannot (`docs/architecture.md`,
/// "The feasibility-preserving shield").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Feasibility {
    /// The paper's filter exactly: one slack shared by every row when the QP is infeasible, no
    /// look-ahead.
    None,
    /// The QP of [`Feasibility::Backup`] without its look-ahead: when the QP is infeasible,
    /// the least violation per priority class (obstacles first) before the distance to
    /// `u_nom`.
    LeastViolation,
    /// [`Feasibility::LeastViolation`] plus a gatekeeper: the QP's answer is applied only if
    /// an escape of the base (hold the arm, drive at a constant velocity or stand still) is
    /// verified collision-free from the state it leads to, over `backup_horizon`, under the
    /// shield's error bounds; otherwise a verified escape from the current state is applied
    /// (module [`crate::backup`]).
    Backup,
}

impl Feasibility {
    /// Every mode.
    pub const ALL: [Feasibility; 3] = [
        Feasibility::None,
        Feasibility::LeastViolation,
        Feasibility::Backup,
    ];

    /// The lower-case name (`"none"`, `"least_violation"`, `"backup"`).
    pub fn name(self) -> &'static str {
        match self {
            Feasibility::None => "none",
            Feasibility::LeastViolation => "least_violation",
            Feasibility::Backup => "backup",
        }
    }

    /// Parses a name.
    ///
    /// # Example
    /// ```
    /// use rdcbf::params::Feasibility;
    /// assert_eq!(Feasibility::from_name("backup").unwrap(), Feasibility::Backup);
    /// assert!(Feasibility::from_name("maybe").is_err());
    /// ```
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|v| v.name() == name)
            .ok_or_else(|| RdcbfError::InvalidArgument {
                name: "feasibility",
                reason: format!("must be one of none, least_violation, backup, got {name:?}"),
            })
    }

    /// Whether this is one of our modes (not the paper's filter).
    pub fn extended(self) -> bool {
        self != Feasibility::None
    }
}

/// Every tunable of the filter. [`FilterParams::default`] is the one place defaults live.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterParams {
    /// The barrier enforced.
    pub variant: Variant,
    /// Class-K gain `gamma` (1/s): how fast `h` may decay toward 0.
    pub gamma: Real,
    /// Disturbance-observer gain `alpha` (1/s).
    pub alpha: Real,
    /// Weight `beta` of `h` in the theorem's candidate `beta h - |e_d|^2 / 2`.
    pub beta: Real,
    /// `mu` of the observer's error bound, `0 < mu < 2 alpha`.
    pub mu: Real,
    /// Bound `omega0` on `|d|` (rad/s or m/s, the command's units).
    pub omega0: Real,
    /// Bound `omega1` on `|d d/dt|`.
    pub omega1: Real,
    /// Absolute bound on the obstacle velocity error (m/s).
    pub eps_v_abs: Real,
    /// Velocity error bound relative to the measured speed: `eps_v = abs + rel |v_hat|`.
    pub eps_v_rel: Real,
    /// Whether the relative part of the velocity error lies along the measured velocity (a
    /// speed-gain error of the sensor, `v_hat = s v + b + noise` with a scalar `s`, as in
    /// safe_env's measurement model): the true velocity is then within `eps_v_rel |v_hat|` of
    /// `v_hat` on the line through it, and within `eps_v_abs` of that segment. The backup
    /// check predicts that segment (module [`crate::backup`], `CheckSetup::along`); the QP's
    /// rows keep the isotropic bound `eps_v` of the paper's theorem either way. `false` (the
    /// default) assumes an error in any direction.
    pub eps_v_along: bool,
    /// Prediction time `T` (s) of the dynamic safety function: obstacles are evaluated at
    /// `p + T v_hat`.
    pub horizon: Real,
    /// Prediction time (s) of the robot: links are evaluated at `q + robot_horizon qdot`. The
    /// paper uses `T` for both; a sampled velocity-controlled robot's `qdot` is the previous
    /// command, so `h` then jumps by `robot_horizon (u_k - u_{k-1})` between steps, a change the
    /// CBF condition does not see. The closed-loop tests measured that jump breaking the
    /// barrier, so the default is 0 (see the README's notes on departures from the paper).
    pub robot_horizon: Real,
    /// Distance (m) kept on top of the robot's and the obstacle's radii.
    pub margin: Real,
    /// Pairs farther apart than this (m, beyond the safe distance) are left out of the QP.
    pub activation_distance: Real,
    /// Whether self-collision constraints between non-adjacent links are enforced.
    pub self_collision: bool,
    /// Distance (m) kept between non-adjacent links.
    pub self_margin: Real,
    /// Whether link capsules are kept above the floor (`z = 0`).
    pub floor: bool,
    /// Distance (m) kept between link capsules and the floor.
    pub floor_margin: Real,
    /// Whether joint position limits are enforced as barriers.
    pub joint_limits: bool,
    /// Row-norm below which a constraint row is considered zero and dropped.
    pub min_row_norm: Real,
    /// `|u_safe - u_nom|` above which the filter reports that it intervened.
    pub intervention_tolerance: Real,
    /// The paper's filter (`None`) or a feasibility-preserving one (see [`Feasibility`]).
    pub feasibility: Feasibility,
    /// How far ahead (s) the backup escapes are checked.
    pub backup_horizon: Real,
    /// The clearance (m) beyond the barrier's safe distance (radii, the obstacle's safe
    /// distance and `margin`), after the uncertainty growth, that every measured time of a
    /// backup must keep (module [`crate::backup`]).
    pub backup_margin: Real,
    /// The extra clearance (m) the QP's answer must leave for its escape to count as verified
    /// (a constraint tightening: the escape applied when it does not keep `backup_buffer` of
    /// slack for the changes of the next steps).
    pub backup_buffer: Real,
    /// How much of its measured speed an obstacle may turn with in the backup check, in
    /// `[0, 1]` (module [`crate::backup`], `CheckSetup::turn`): 0 predicts constant velocities,
    /// 1 any direction at the measured speed plus `eps_v`.
    pub backup_turn: Real,
    /// How much of each obstacle's own turn share ([`Obstacle::turn`]: 1 for a path's corners,
    /// as the shield is told it) the backup check assumes, in `[0, 1]`: an obstacle is predicted
    /// with the larger of `backup_turn` and `backup_path_turn * turn`. 1 (the default) takes the
    /// share as told; 0 ignores it (the check before 2026-12-17, late: `backup_turn` alone stood
    /// in for the corners).
    ///
    /// [`Obstacle::turn`]: crate::obstacle::Obstacle::turn
    pub backup_path_turn: Real,
    /// Stopping short of structures, in `[0, 1)`: a straight escape that a structure (or the
    /// workspace's edge) ends after `t` seconds also counts as the backup that drives for
    /// `backup_stop_share t` and then stands still, if that one verifies. 0 turns it off.
    pub backup_stop_share: Real,
    /// How much of the barrier's margin band around structures (obstacles measured static)
    /// the escapes from now may use, in `[0, 1]`: the check keeps `(1 - backup_band_share)
    /// margin` from them (`CheckSetup::static_margin`). 0 keeps the whole margin, as the QP's
    /// rows do; 1 lets an escape pass a structure at the check's tolerance from it.
    pub backup_band_share: Real,
    /// How much of each obstacle's acceleration bound ([`Obstacle::accel_bound`]) the backup
    /// check assumes, `>= 0`: 1 (the default) widens an obstacle's predicted position by
    /// `accel_bound t² / 2`, 0 predicts as if every velocity stayed within `eps_v` of its
    /// measurement for the whole horizon (the check before 2026-12-17's acceleration bounds).
    ///
    /// [`Obstacle::accel_bound`]: crate::obstacle::Obstacle::accel_bound
    pub backup_accel_scale: Real,
    /// How much longer (s) than `backup_horizon` the escape from where the QP's answer leads
    /// must verify, `>= 0`: a tightening in time, as `backup_buffer` is one in distance. The
    /// robot accepts the QP's answer only into states it could escape from for
    /// `backup_horizon + backup_reserve`, while the escapes from now need only
    /// `backup_horizon` (they prefer the longer one with `backup_reserve_escapes`); so it
    /// turns to a verified escape while one still exists, before the state closes in. 0.25 is
    /// the default since 2026-12-18 (docs/experiments.md, "A reserve of a quarter second"); 0
    /// asks the same horizon of both, as before.
    pub backup_reserve: Real,
    /// What the filter applies when no escape verifies and the longest-surviving one is clear
    /// of every structure (obstacles measured static) over the horizon: `true` applies that
    /// escape as it is, at full speed away from the movers (the default since 2026-12-17,
    /// night); `false` makes it the nominal of a second QP solve, whose rows of the structures
    /// the robot passes may slow it down (module [`crate::filter`], the gatekeeper's unverified
    /// branch).
    pub backup_direct: bool,
    /// With `backup_direct`: whether the escape applied as it is must also keep the QP's rows
    /// of every moving obstacle at this step (`true`), so that only the rows of the structures
    /// are skipped; an escape that breaks a mover's row goes through the second QP solve
    /// instead. `false` (the default) skips every row.
    pub backup_direct_movers: bool,
    /// Commitment (s) among unverified escapes: when no escape verifies, the committed one
    /// (that of the last step) is kept unless another stays clear longer by more than this.
    /// Without it the longest-surviving escape can flip between opposite directions step after
    /// step (their survivals differ by less than a step), so that the robot stands in a
    /// closing trap instead of leaving it. 0 (the default) ranks by survival alone.
    pub backup_hysteresis: Real,
    /// How the filter picks an escape when none verifies under the full bounds: `true` (the
    /// default since 2026-12-17, late night) prefers the escapes verified under the largest
    /// share (1/2, 1/4 or 1/8) of every obstacle's uncertainty (its `eps_v`, turn share,
    /// along-error and acceleration bound), the longest-surviving of those under the full
    /// bounds; only when none verifies even at 1/8 the longest-surviving escape of all (which
    /// `backup_hysteresis` then refines). `false` ranks every escape by its survival under the
    /// full bounds alone.
    pub backup_graded: bool,
    /// How the filter ranks the escapes when every one fails at once (the robot is already
    /// inside some clearance) and the QP is infeasible: `true` takes the least penetration of
    /// the structures and the workspace first (known exactly), then the least of the moving
    /// obstacles (a predicted worst case); `false` (the default) the least of both at once.
    pub backup_structures_first: bool,
    /// Whether an unverified escape applied as it is (the direct escape, the least-penetration
    /// one, a dogleg verified under a share) leaves the arm to the QP: `true` (the default since
    /// 2026-12-18) pins the base's velocity to the escape's and solves the QP's rows for the
    /// arm's joints (their least violation when infeasible), so that the arm can keep the rows
    /// of a plate or mover closing on it; `false` holds the arm, as the escape's check assumes.
    /// Verified escapes always hold the arm.
    pub backup_arm_dodge: bool,
    /// Whether, when no straight or braking escape from now verifies, the filter also tries
    /// doglegs: drive (or stand) at one escape velocity for a whole number of control periods,
    /// then at another (`true`, the default), before it falls back to an unverified escape.
    pub backup_dogleg: bool,
    /// With `backup_dogleg` and `backup_graded`: whether the graded search, at a share of the
    /// bounds under which no straight escape verifies, also looks for a dogleg verified under
    /// that share and applies its first leg as it is (`true`, the default since 2026-12-18,
    /// `dogleg_unverified`), before it moves on to the next share.
    pub backup_graded_dogleg: bool,
    /// Whether the escapes from now also prefer the reserve (`backup_reserve > 0`): the search
    /// from now first looks, in its order, for an escape that verifies for `backup_horizon +
    /// backup_reserve`, and only if none does for one that verifies for `backup_horizon`
    /// (`true`, the default since 2026-12-18, evening; `false`: every escape from now needs
    /// only `backup_horizon`). A chain of escapes each verified for the horizon alone can lead
    /// the robot, one step at a time, into a state with none; preferring the longer ones keeps
    /// the reserve while escaping (docs/experiments.md, "Escapes that keep the reserve").
    pub backup_reserve_escapes: bool,
    /// Whether the feasibility-preserving shield projects the observer's estimate `d_hat`
    /// onto the ball `|d| <= omega0` the disturbance is known to stay in before using it, in
    /// its rows and its backup (`true`, the default). The projection onto a convex set that
    /// holds the true disturbance never moves the estimate away from it, so the observer's
    /// error bound still holds; it matters where the robot's motion leaves the observer's
    /// model (a contact with a structure, whose reaction the observer would read as a
    /// disturbance beyond the bound, and the escape would then push against). Only with
    /// `feasibility = backup`: the paper's filter uses the estimate as it is.
    pub clamp_estimate: bool,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            variant: Variant::Rdcbf,
            gamma: 5.0,
            alpha: 50.0,
            beta: 10.0,
            mu: 40.0,
            omega0: 1.0,
            omega1: 2.0,
            eps_v_abs: 0.02,
            eps_v_rel: 0.7,
            eps_v_along: false,
            horizon: 0.1,
            robot_horizon: 0.0,
            margin: 0.03,
            activation_distance: 0.5,
            self_collision: true,
            self_margin: 0.01,
            floor: true,
            floor_margin: 0.02,
            joint_limits: true,
            min_row_norm: 1e-12,
            intervention_tolerance: 1e-6,
            feasibility: Feasibility::Backup,
            backup_horizon: 1.0,
            backup_margin: 0.005,
            backup_buffer: 0.02,
            backup_turn: 0.25,
            backup_path_turn: 1.0,
            backup_stop_share: 0.9,
            backup_band_share: 0.0,
            backup_accel_scale: 1.0,
            backup_reserve: 0.25,
            backup_direct: true,
            backup_direct_movers: false,
            backup_hysteresis: 0.0,
            backup_graded: true,
            backup_structures_first: false,
            backup_arm_dodge: true,
            backup_dogleg: true,
            backup_graded_dogleg: true,
            backup_reserve_escapes: true,
            clamp_estimate: true,
        }
    }
}

/// `Ok` when `v` is finite and > 0, else an [`RdcbfError::InvalidArgument`] naming `name`.
pub(crate) fn positive(name: &'static str, v: Real) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(RdcbfError::InvalidArgument {
            name,
            reason: format!("must be finite and > 0, got {v}"),
        })
    }
}

fn non_negative(name: &'static str, v: Real) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(RdcbfError::InvalidArgument {
            name,
            reason: format!("must be finite and >= 0, got {v}"),
        })
    }
}

impl FilterParams {
    /// The defaults with another variant.
    pub fn for_variant(variant: Variant) -> Self {
        Self {
            variant,
            ..Self::default()
        }
    }

    /// The paper's filter for `variant`: the defaults with [`Feasibility::None`].
    pub fn paper(variant: Variant) -> Self {
        Self {
            variant,
            feasibility: Feasibility::None,
            ..Self::default()
        }
    }

    /// `4 alpha - 2 mu - 2 gamma`, the denominator of the disturbance term (> 0 when valid).
    pub fn chi_denominator(&self) -> Real {
        4.0 * self.alpha - 2.0 * self.mu - 2.0 * self.gamma
    }

    /// The smallest initial `h` a pair can have when it enters the QP: pairs are activated at
    /// `activation_distance` beyond their safe distance `R >= margin`, so
    /// `h0 >= (margin + a)^2 - margin^2`.
    pub fn activation_h0(&self) -> Real {
        let (m, a) = (self.margin, self.activation_distance);
        (m + a).powi(2) - m * m
    }

    /// Checks domains and, for the variants with the disturbance term, the theorem's
    /// conditions: `alpha > (gamma + mu) / 2`, `0 < mu < 2 alpha` and
    /// `beta > omega0^2 / (2 h0)` with `h0` from [`activation_h0`](Self::activation_h0)
    /// (with `d_hat(0) = 0`, `|e_d(0)| <= omega0`).
    ///
    /// # Example
    /// ```
    /// use rdcbf::params::FilterParams;
    /// assert!(FilterParams::default().validate().is_ok());
    /// let bad = FilterParams { alpha: 1.0, ..FilterParams::default() };
    /// assert!(bad.validate().unwrap_err().to_string().contains("alpha"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        positive("gamma", self.gamma)?;
        positive("alpha", self.alpha)?;
        positive("beta", self.beta)?;
        positive("mu", self.mu)?;
        non_negative("omega0", self.omega0)?;
        non_negative("omega1", self.omega1)?;
        non_negative("eps_v_abs", self.eps_v_abs)?;
        non_negative("eps_v_rel", self.eps_v_rel)?;
        non_negative("horizon", self.horizon)?;
        non_negative("robot_horizon", self.robot_horizon)?;
        non_negative("margin", self.margin)?;
        positive("activation_distance", self.activation_distance)?;
        non_negative("self_margin", self.self_margin)?;
        non_negative("floor_margin", self.floor_margin)?;
        positive("min_row_norm", self.min_row_norm)?;
        non_negative("intervention_tolerance", self.intervention_tolerance)?;
        positive("backup_horizon", self.backup_horizon)?;
        positive("backup_margin", self.backup_margin)?;
        non_negative("backup_buffer", self.backup_buffer)?;
        if !(0.0..=1.0).contains(&self.backup_turn) {
            return Err(RdcbfError::InvalidArgument {
                name: "backup_turn",
                reason: format!("must be in [0, 1], got {}", self.backup_turn),
            });
        }
        if !(0.0..=1.0).contains(&self.backup_path_turn) {
            return Err(RdcbfError::InvalidArgument {
                name: "backup_path_turn",
                reason: format!("must be in [0, 1], got {}", self.backup_path_turn),
            });
        }
        if !(0.0..1.0).contains(&self.backup_stop_share) {
            return Err(RdcbfError::InvalidArgument {
                name: "backup_stop_share",
                reason: format!("must be in [0, 1), got {}", self.backup_stop_share),
            });
        }
        if !(0.0..=1.0).contains(&self.backup_band_share) {
            return Err(RdcbfError::InvalidArgument {
                name: "backup_band_share",
                reason: format!("must be in [0, 1], got {}", self.backup_band_share),
            });
        }
        non_negative("backup_accel_scale", self.backup_accel_scale)?;
        non_negative("backup_reserve", self.backup_reserve)?;
        non_negative("backup_hysteresis", self.backup_hysteresis)?;
        if !self.variant.disturbance_term() {
            return Ok(());
        }
        if self.mu >= 2.0 * self.alpha {
            return Err(RdcbfError::Parameters(format!(
                "need 0 < mu < 2 alpha, got mu = {} and alpha = {}",
                self.mu, self.alpha
            )));
        }
        if self.alpha <= 0.5 * (self.gamma + self.mu) {
            return Err(RdcbfError::Parameters(format!(
                "need alpha > (gamma + mu) / 2 = {}, got alpha = {}",
                0.5 * (self.gamma + self.mu),
                self.alpha
            )));
        }
        let beta_min = self.omega0 * self.omega0 / (2.0 * self.activation_h0());
        if self.beta <= beta_min {
            return Err(RdcbfError::Parameters(format!(
                "need beta > omega0^2 / (2 h0) = {beta_min} (h0 = {} at the activation distance), got beta = {}",
                self.activation_h0(),
                self.beta
            )));
        }
        Ok(())
    }
}

/// A parameter's value, addressed by name: what [`FilterParams::set`] takes and
/// [`FilterParams::get`] returns (the Python binding and the benches' logs use these, so the
/// list of fields lives here once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue<'a> {
    /// A number (every `Real` field).
    Real(Real),
    /// A switch (`self_collision`, `floor`, `joint_limits`, `eps_v_along`,
    /// `backup_direct`, `backup_direct_movers`, `backup_graded`,
    /// `backup_structures_first`, `backup_arm_dodge`, `backup_dogleg`, `backup_graded_dogleg`,
    /// `backup_reserve_escapes`, `clamp_estimate`).
    Bool(bool),
    /// A mode by name (`variant`, `feasibility`).
    Name(&'a str),
}

macro_rules! real_fields {
    ($mac:ident) => {
        $mac!(
            gamma,
            alpha,
            beta,
            mu,
            omega0,
            omega1,
            eps_v_abs,
            eps_v_rel,
            horizon,
            robot_horizon,
            margin,
            activation_distance,
            self_margin,
            floor_margin,
            min_row_norm,
            intervention_tolerance,
            backup_horizon,
            backup_margin,
            backup_buffer,
            backup_turn,
            backup_path_turn,
            backup_stop_share,
            backup_band_share,
            backup_accel_scale,
            backup_reserve,
            backup_hysteresis
        )
    };
}
macro_rules! bool_fields {
    ($mac:ident) => {
        $mac!(
            self_collision,
            floor,
            joint_limits,
            eps_v_along,
            backup_direct,
            backup_direct_movers,
            backup_graded,
            backup_structures_first,
            backup_arm_dodge,
            backup_dogleg,
            backup_graded_dogleg,
            backup_reserve_escapes,
            clamp_estimate
        )
    };
}

impl FilterParams {
    /// Every parameter's name: `variant`, `feasibility`, then the numbers and the switches.
    pub fn names() -> Vec<&'static str> {
        let mut names = vec!["variant", "feasibility"];
        macro_rules! push {
            ($($f:ident),*) => { $(names.push(stringify!($f));)* };
        }
        real_fields!(push);
        bool_fields!(push);
        names
    }

    /// The value of the parameter `key`, `None` for an unknown name.
    ///
    /// # Example
    /// ```
    /// use rdcbf::params::{FilterParams, ParamValue};
    /// let p = FilterParams::default();
    /// assert_eq!(p.get("variant"), Some(ParamValue::Name("rdcbf")));
    /// assert_eq!(p.get("gamma"), Some(ParamValue::Real(p.gamma)));
    /// assert_eq!(p.get("nope"), None);
    /// ```
    pub fn get(&self, key: &str) -> Option<ParamValue<'static>> {
        macro_rules! real {
            ($($f:ident),*) => { $(if key == stringify!($f) { return Some(ParamValue::Real(self.$f)); })* };
        }
        macro_rules! switch {
            ($($f:ident),*) => { $(if key == stringify!($f) { return Some(ParamValue::Bool(self.$f)); })* };
        }
        match key {
            "variant" => return Some(ParamValue::Name(self.variant.name())),
            "feasibility" => return Some(ParamValue::Name(self.feasibility.name())),
            _ => {}
        }
        real_fields!(real);
        bool_fields!(switch);
        None
    }

    /// Sets the parameter `key` (no domain check: [`validate`](Self::validate) does those).
    ///
    /// # Errors
    /// [`RdcbfError::InvalidArgument`] for an unknown name (the message lists the known ones),
    /// a value of the wrong kind, or an unknown mode name.
    ///
    /// # Example
    /// ```
    /// use rdcbf::params::{FilterParams, ParamValue};
    /// let mut p = FilterParams::default();
    /// p.set("gamma", ParamValue::Real(2.0)).unwrap();
    /// p.set("feasibility", ParamValue::Name("none")).unwrap();
    /// assert_eq!((p.gamma, p.feasibility.name()), (2.0, "none"));
    /// assert!(p.set("gamma", ParamValue::Bool(true)).is_err());
    /// assert!(p.set("nope", ParamValue::Real(1.0)).is_err());
    /// ```
    pub fn set(&mut self, key: &str, value: ParamValue<'_>) -> Result<()> {
        let Some(current) = self.get(key) else {
            return Err(RdcbfError::InvalidArgument {
                name: "key",
                reason: format!(
                    "unknown filter parameter `{key}`; known: {}",
                    Self::names().join(", ")
                ),
            });
        };
        let wrong_kind = || RdcbfError::InvalidArgument {
            name: "value",
            reason: format!("parameter `{key}` takes a value like {current:?}, got {value:?}"),
        };
        match (key, value) {
            ("variant", ParamValue::Name(n)) => self.variant = Variant::from_name(n)?,
            ("feasibility", ParamValue::Name(n)) => self.feasibility = Feasibility::from_name(n)?,
            (_, ParamValue::Real(v)) if matches!(current, ParamValue::Real(_)) => {
                macro_rules! put {
                    ($($f:ident),*) => { $(if key == stringify!($f) { self.$f = v; })* };
                }
                real_fields!(put);
            }
            (_, ParamValue::Bool(v)) if matches!(current, ParamValue::Bool(_)) => {
                macro_rules! put {
                    ($($f:ident),*) => { $(if key == stringify!($f) { self.$f = v; })* };
                }
                bool_fields!(put);
            }
            _ => return Err(wrong_kind()),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_satisfy_the_theorem() {
        for v in Variant::ALL {
            FilterParams::for_variant(v).validate().unwrap();
        }
    }

    #[test]
    fn every_name_reads_and_writes_its_own_field() {
        let names = FilterParams::names();
        let mut seen = std::collections::HashSet::new();
        for &key in &names {
            assert!(seen.insert(key), "{key} listed twice");
            let mut p = FilterParams::default();
            let changed = match p.get(key).expect(key) {
                ParamValue::Real(v) => ParamValue::Real(v + 0.5),
                ParamValue::Bool(b) => ParamValue::Bool(!b),
                ParamValue::Name(_) if key == "variant" => ParamValue::Name("dcbf"),
                ParamValue::Name(_) => ParamValue::Name("least_violation"),
            };
            p.set(key, changed).unwrap();
            assert_eq!(p.get(key), Some(changed), "{key}");
            // Exactly this field moved.
            for &other in &names {
                if other != key {
                    assert_eq!(
                        p.get(other),
                        FilterParams::default().get(other),
                        "{key} moved {other}"
                    );
                }
            }
            assert_ne!(p, FilterParams::default(), "{key} is not a field");
        }
        let err = FilterParams::default()
            .set("gama", ParamValue::Real(1.0))
            .unwrap_err();
        assert!(err.to_string().contains("gama") && err.to_string().contains("gamma"));
        let err = FilterParams::default()
            .set("floor", ParamValue::Real(1.0))
            .unwrap_err();
        assert!(err.to_string().contains("floor"));
        assert!(FilterParams::default()
            .set("variant", ParamValue::Name("mpc"))
            .is_err());
    }

    #[test]
    fn each_condition_is_enforced_with_a_message_naming_it() {
        let base = FilterParams::default();
        let cases = [
            (FilterParams { mu: 100.0, ..base }, "mu < 2 alpha"),
            (
                FilterParams {
                    alpha: 22.0,
                    ..base
                },
                "alpha > (gamma + mu) / 2",
            ),
            (FilterParams { beta: 0.5, ..base }, "beta >"),
            (
                FilterParams {
                    gamma: -1.0,
                    ..base
                },
                "gamma",
            ),
            (
                FilterParams {
                    horizon: f64::NAN,
                    ..base
                },
                "horizon",
            ),
        ];
        for (p, needle) in cases {
            let e = p.validate().unwrap_err().to_string();
            assert!(e.contains(needle), "{e} should mention {needle}");
        }
        // The theorem's conditions only bind the variants that use the observer.
        assert!(FilterParams {
            beta: 0.5,
            variant: Variant::Dcbf,
            ..base
        }
        .validate()
        .is_ok());
    }
}
