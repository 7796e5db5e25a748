//! The backup check of the feasibility-preserving shield (a gatekeeper in the sense of Agrawal,
//! Chen and Panagou, with backup trajectories in the sense of Gurriet et al.'s backup CBFs).
//!
//! A backup is an escape of the base: hold the arm's posture, drive the base at a constant
//! velocity `v_b` in the floor plane (or stand still, `v_b = 0`), or along a [`BasePath`] of two
//! such legs (stop short of a structure, or a dogleg); `v_b (t - t0)` below is then the path's
//! displacement and `L` the larger of the two legs' closing speeds. While it runs the robot moves
//! as a rigid body, so its capsules at time `t` are the capsules of now translated by
//! `v_b (t - t0)`: no forward kinematics along the way. The obstacles move with their measured
//! velocities `v_hat`; what the shield cannot know grows the required distance linearly in time:
//!
//! * the obstacle's velocity error `eps_v` (the shield's bound, `eps_v_abs + eps_v_rel |v_hat|`),
//! * the robot's deviation from the rigid translation, at most `|J_i|_F e_d (1 - exp(-K t)) / K`
//!   under the backup's feedback of gain `K` ([`BACKUP_FEEDBACK_GAIN`]), with `e_d` a bound on
//!   the disturbance the backup command does not cancel (the observer's error bound when the
//!   variant uses the observer, else `omega0`) and `|J_i|_F` the largest Frobenius norm of the
//!   point Jacobian over the capsule's axis (a bound on `|J e|` for every `|e| <= e_d`).
//!
//! So the clearance of capsule `i` and obstacle `j` along a backup,
//! `c(t) = dist(capsule_i + v_b (t - t0), obstacle_j + v_hat t) - eps_v_j t - tube_i(t)`,
//! changes at most at the rate `L + g_ij`, `L = |v_hat_j - v_b|`,
//! `g_ij = eps_v_j + |J_i|_F e_d` (the tube's growth rate is at most `|J_i|_F e_d`). Distances are measured beyond the filter's safe distance
//! (`r_i + r_j + margin`), so `c >= 0` is the barrier's `h >= 0`. The check walks each pair by
//! conservative advancement: from a time with clearance `c >= tolerance` the clearance stays
//! positive until `t + c / (L + g)`, so it jumps there and measures again. A backup is
//! *verified* when every pair keeps `c >= tolerance` at every measured time up to the horizon
//! (and so `c > 0` everywhere in between) and the base stays in the workspace. Nothing is sampled blindly: a verified backup is collision-free for every
//! obstacle motion and disturbance inside the bounds, over the horizon.

use crate::math::{Point3, Real, Vector3};
use crate::obstacle::Obstacle;

/// Escape directions tried in the floor plane, evenly spaced (22.5 degrees apart), besides
/// standing still and the escape committed at the previous step. Sixteen keep a gap of at most
/// 11.25 degrees to any direction, so an escape channel about a fifth of the escape distance
/// wide is found.
pub const ESCAPE_DIRECTIONS: usize = 16;

/// Into how many pieces the filter's check splits an obstacle's along-error segment
/// ([`CheckSetup::pieces`]) when the whole segment's ball fails a pair.
pub const ALONG_PIECES: usize = 4;

/// Gain (1/s) of the backup's feedback on its own path: the backup command is
/// `v_b - d_hat - K (x - x_ref(t))` for the base and `-d_hat - K (q - q_ref)` for the arm, so a
/// disturbance error of norm `e_d` keeps the robot within `e_d (1 - exp(-K t)) / K` of the
/// rigid translation (in joint space) instead of letting it drift away linearly: the tube
/// saturates at `e_d / K`. Ten per second is a fifth of the 50 Hz control rate's stability
/// limit for a velocity-controlled joint.
pub const BACKUP_FEEDBACK_GAIN: Real = 10.0;

/// Obstacles measured slower than this (m/s) count as static for
/// [`CheckSetup::moving_buffer`].
pub const STATIC_SPEED: Real = 1e-3;

/// The most measurements the conservative advancement takes on one pair before it gives up and
/// reports the pair unverified at that time (a conservative answer: a pair grazing an obstacle
/// for the whole horizon needs about `(L + g) horizon / margin` of them).
pub const MAX_ADVANCE_STEPS: usize = 96;

/// The factor (a few ulps below 1) by which the walk's advance is rounded down, so that it never
/// exceeds the exact time the clearance is known to stay positive for.
const ADVANCE_SHRINK: Real = 1.0 - 4.0 * Real::EPSILON;

/// A capsule of the robot frozen at one posture, with its drift-rate bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleSnapshot {
    /// First endpoint of the axis.
    pub a0: Point3,
    /// Second endpoint of the axis.
    pub a1: Point3,
    /// The capsule's radius.
    pub radius: Real,
    /// Centre of the bounding sphere.
    pub centre: Point3,
    /// Radius of the bounding sphere (half length + radius).
    pub reach: Real,
    /// How fast (m/s) the capsule may leave the rigid translation under the disturbance the
    /// backup does not cancel.
    pub drift: Real,
}

impl CapsuleSnapshot {
    /// A snapshot of the capsule `a0`-`a1` of `radius` drifting at most at `drift` m/s.
    pub fn new(a0: Point3, a1: Point3, radius: Real, drift: Real) -> Self {
        let half = 0.5 * (a1 - a0).norm();
        Self {
            a0,
            a1,
            radius,
            centre: nalgebra::center(&a0, &a1),
            reach: half + radius,
            drift,
        }
    }
}

/// How deep and how long a backup stays inside the required clearance (m s), as
/// [`CheckSetup::penetration_parts`] measures it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penetration {
    /// Over every obstacle and the workspace (the deeper of the two parts at each time).
    pub total: Real,
    /// Over the structures (obstacles measured static) and the workspace alone.
    pub structures: Real,
    /// Over the moving obstacles alone.
    pub movers: Real,
}

/// What the check says of one backup.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Every pair kept its clearance up to the horizon and the base stayed in the workspace.
    pub verified: bool,
    /// The earliest time (s from now) at which a pair's clearance fell below the margin or the
    /// base left the workspace; the horizon's end when verified.
    pub survival: Real,
    /// The smallest clearance (m, uncertainty growth subtracted) measured before `survival`.
    pub clearance: Real,
    /// The obstacle (its index) whose pair set `survival`: `None` when verified or when the
    /// workspace's edge ends the backup first. (With a `floor` that cut the walk short, the
    /// pair that did, as for `survival`.)
    pub blocker: Option<usize>,
}

/// The base's path along a backup (the arm held throughout): `first` (m/s) for `switch`
/// seconds from the backup's start, then `then` to the horizon. A straight escape has
/// `switch = inf`; the braking backup that stops short of a structure has `then = 0`; a
/// dogleg turns (or, from `first = 0`, waits and then leaves).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePath {
    /// The base velocity of the first leg.
    pub first: Vector3,
    /// How long (s from the backup's start) the first leg lasts.
    pub switch: Real,
    /// The base velocity after it.
    pub then: Vector3,
}

impl BasePath {
    /// Driving at `v` for the whole backup.
    pub fn straight(v: Vector3) -> Self {
        Self {
            first: v,
            switch: Real::INFINITY,
            then: v,
        }
    }

    /// Driving at `v` for `stop` seconds, then standing still.
    pub fn stopping(v: Vector3, stop: Real) -> Self {
        Self {
            first: v,
            switch: stop.max(0.0),
            then: Vector3::zeros(),
        }
    }

    /// Where the base is `s` seconds after the backup's start, relative to where it started.
    pub fn displacement(&self, s: Real) -> Vector3 {
        if s <= self.switch {
            self.first * s
        } else {
            self.first * self.switch + self.then * (s - self.switch)
        }
    }

    /// The same path `elapsed` seconds later: the first leg shortened by it (to a straight
    /// escape at `then` once it is over).
    pub fn advanced(&self, elapsed: Real) -> Self {
        if self.switch.is_finite() && self.switch > elapsed + SWITCH_EPSILON {
            Self {
                switch: self.switch - elapsed,
                ..*self
            }
        } else {
            Self::straight(self.then)
        }
    }
}

/// How much (s) of a path's first leg may be left when it counts as over ([`BasePath::advanced`]):
/// far below a control period, far above the rounding of a sum of periods.
const SWITCH_EPSILON: Real = 1e-9;

/// The inputs every backup of one step shares.
#[derive(Debug, Clone, Copy)]
pub struct CheckSetup<'a> {
    /// The robot's capsules at the posture the backup starts from.
    pub capsules: &'a [CapsuleSnapshot],
    /// The obstacles as measured now.
    pub obstacles: &'a [Obstacle],
    /// Per obstacle, the velocity error bound `eps_v` (m/s).
    pub eps_v: &'a [Real],
    /// When the backup starts (s from now): the robot is at `capsules` then.
    pub t0: Real,
    /// When the check ends (s from now).
    pub horizon: Real,
    /// The distance (m) kept on top of the radii and the obstacle's safe distance: the
    /// filter's `margin`, so that a verified backup keeps every obstacle barrier `h >= 0`.
    pub margin: Real,
    /// The clearance (m) beyond `margin` each measured time must keep (it bounds the number
    /// of measurements: the walk advances at least `tolerance / (L + g)` per measurement).
    pub tolerance: Real,
    /// Extra clearance (m) required from obstacles that move (measured speed above
    /// [`STATIC_SPEED`]): a constraint tightening against the changes of their measurements
    /// between steps.
    pub moving_buffer: Real,
    /// Extra clearance (m) required from static obstacles: a smaller tightening (they do not
    /// move, but the robot's posture and the escape's speed change a little between steps).
    pub static_buffer: Real,
    /// What replaces `margin` for static obstacles (m): the filter passes 0, so an escape may
    /// use the barrier's margin band of a structure it passes closely (its tube and tolerance
    /// still keep it off the structure), while it keeps `h >= 0` from every moving obstacle.
    pub static_margin: Real,
    /// The backup's feedback gain `K` (1/s): the capsules' drift saturates at `drift / K`.
    pub tube_gain: Real,
    /// How much of its measured speed an obstacle may turn with (0 to 1): it is predicted at
    /// `p + (1 - turn) v_hat t`, within `(eps_v + turn |v_hat|) t` of there. At 0 that is the
    /// constant-velocity prediction; at 1 every motion at a speed up to `|v_hat| + eps_v` in
    /// any direction (an obstacle that turns, reverses or oscillates). Every value contains
    /// the constant-velocity prediction's set.
    pub turn: Real,
    /// How much of each obstacle's own turn share ([`Obstacle::turn`]) the check assumes: the
    /// obstacle turns with the larger of `turn` and `path_turn * obs.turn`.
    pub path_turn: Real,
    /// The part of each obstacle's velocity error that lies along its measured velocity,
    /// relative to the measured speed (a speed-gain error of the sensor: `v_hat = s v`, as in
    /// safe_env's measurement model). The true velocity is then within `along |v_hat|` of
    /// `v_hat` *on the line through it*, and within `eps_v` of that segment: the prediction
    /// is a segment of positions swept by a ball rather than one larger ball. 0 (and `eps_v`
    /// holding the whole error) is the isotropic bound of the paper's theorem.
    pub along: Real,
    /// Into how many equal pieces the check splits that segment when the whole segment's
    /// bounding ball fails a pair: each piece is predicted as a ball around its own velocity
    /// (their union covers the segment), so a verified pair is verified for every velocity
    /// on the segment. 1 never splits.
    pub pieces: usize,
    /// The share of each obstacle's [`Obstacle::accel_bound`] the prediction assumes (the
    /// filter's `backup_accel_scale`): obstacle `j` is within `accel_scale a_j t² / 2` more of
    /// its predicted position at time `t`.
    pub accel_scale: Real,
    /// The base position at `t0` and the box `[x_min, x_max, y_min, y_max]` it must stay in.
    pub workspace: Option<(Point3, [Real; 4])>,
}

impl<'a> CheckSetup<'a> {
    /// How far (m) a capsule drifting at most at `drift` m/s may be from the rigid translation
    /// at time `t` (s from now) under the feedback of gain `tube_gain`.
    pub fn tube(&self, drift: Real, t: Real) -> Real {
        self.tube_at(drift, self.tube_shape(t))
    }

    /// The part of [`tube`](Self::tube) that depends on `t` alone, `1 - exp(-K t)`: computed
    /// once for the times every pair shares, [`tube_at`](Self::tube_at) then scales it per
    /// capsule with the same result to the bit.
    ///
    /// `1 - exp` rather than `-exp_m1`: the two differ by at most about 1e-16 (the absolute
    /// rounding of `exp` near 1, which `exp_m1` avoids only for the relative error of tiny
    /// results), far below any clearance the check compares with, and glibc's `exp` takes about
    /// a quarter of `exp_m1`'s time (4 against 15 ns here). The walk evaluates it at every
    /// measured time, so it was a quarter of the default step in scenario A.
    fn tube_shape(&self, t: Real) -> Real {
        if self.tube_gain > 0.0 {
            1.0 - (-self.tube_gain * t).exp()
        } else {
            t
        }
    }

    /// [`tube`](Self::tube) from its `shape` at the time wanted.
    fn tube_at(&self, drift: Real, shape: Real) -> Real {
        if self.tube_gain > 0.0 {
            drift * shape / self.tube_gain
        } else {
            drift * shape
        }
    }

    /// This check with `share` (in `[0, 1]`) of every obstacle's uncertainty: its velocity
    /// error (each `eps_v` times `share`, written to `scratch`, which the returned check
    /// borrows), the turn shares, the along-error and the acceleration bounds. The robot's own
    /// tube, the margins and the tolerance are kept. At share 1 it is this check.
    pub fn with_uncertainty_share<'b>(
        &self,
        share: Real,
        scratch: &'b mut Vec<Real>,
    ) -> CheckSetup<'b>
    where
        'a: 'b,
    {
        scratch.clear();
        scratch.extend(self.eps_v.iter().map(|e| e * share));
        CheckSetup {
            eps_v: scratch,
            turn: self.turn * share,
            path_turn: self.path_turn * share,
            along: self.along * share,
            accel_scale: self.accel_scale * share,
            ..*self
        }
    }

    /// Checks the backup that drives the base at `v_b` from `t0` on.
    ///
    /// The walk ends as soon as the survival falls below `floor`; the verdict then only says
    /// that it is below (`survival` is that pair's time, not the minimum over pairs). `floor =
    /// horizon` gives a yes/no answer at the first failing pair ([`verifies`](Self::verifies)),
    /// `-inf` the full verdict, and the best survival found so far ranks candidates without
    /// walking the rest of those that cannot beat it.
    pub fn check(&self, v_b: &Vector3, floor: Real) -> Verdict {
        self.walk_all(&BasePath::straight(*v_b), floor, false, None)
    }

    /// As [`check`](Self::check), for the backup whose base follows `path` from `t0` on.
    pub fn check_path(&self, path: &BasePath, floor: Real) -> Verdict {
        self.walk_all(path, floor, false, None)
    }

    /// As [`check_path`](Self::check_path), walking the pairs of obstacle `lead` first (an
    /// index out of range is ignored). `verified` is the same in any order; with `floor` at
    /// the horizon a walk that fails stops at the first failing pair, so starting with the
    /// obstacle most likely to end the backup (the one that ended a similar one) saves the
    /// walks of the others.
    pub fn check_path_led(&self, path: &BasePath, floor: Real, lead: Option<usize>) -> Verdict {
        self.walk_all(path, floor, false, lead)
    }

    /// As [`check`](Self::check), for the backup that drives the base at `v_b` for `stop`
    /// seconds from `t0` and then stands still to the horizon (the arm held throughout): the
    /// braking backup of the backup-CBF papers, which no structure can end once it stands.
    pub fn check_stopping(&self, v_b: &Vector3, stop: Real, floor: Real) -> Verdict {
        self.walk_all(&BasePath::stopping(*v_b, stop), floor, false, None)
    }

    /// The straight backup at `v_b` checked against the structures (obstacles measured
    /// static) and the workspace alone: its survival is when the first of them ends it.
    pub fn check_structures(&self, v_b: &Vector3) -> Verdict {
        self.walk_all(&BasePath::straight(*v_b), Real::NEG_INFINITY, true, None)
    }

    /// The walk of every pair for the backup whose base follows `path`, over the structures
    /// alone when `structures_only`, the pairs of obstacle `lead` first.
    fn walk_all(
        &self,
        path: &BasePath,
        floor: Real,
        structures_only: bool,
        lead: Option<usize>,
    ) -> Verdict {
        let mut verdict = Verdict {
            verified: true,
            survival: self.horizon,
            clearance: Real::INFINITY,
            blocker: None,
        };
        let switches = self.t0 + path.switch < self.horizon;
        if let Some((base, box_)) = self.workspace {
            let exit = path_exit_time(&base, path, box_);
            if self.t0 + exit < self.horizon {
                verdict.verified = false;
                verdict.survival = self.t0 + exit;
                if verdict.survival < floor {
                    return verdict;
                }
            }
        }
        let shape0 = self.tube_shape(self.t0);
        let n = self.obstacles.len().min(self.eps_v.len());
        let lead = lead.filter(|&j| j < n);
        let order = lead.into_iter().chain((0..n).filter(|&j| Some(j) != lead));
        for j in order {
            let (obs, eps_v) = (&self.obstacles[j], self.eps_v[j]);
            let whole = self.predict(obs, eps_v, (0, 1));
            if structures_only && whole.moving {
                continue;
            }
            let tolerance = if whole.moving {
                self.tolerance + self.moving_buffer
            } else {
                self.tolerance + self.static_buffer
            };
            let pieces = self.pieces_of(obs);
            let rel = whole.closing(path, switches);
            for cap in self.capsules {
                // The walk need go no further than the earliest failure found so far.
                let end = verdict.survival;
                if end <= self.t0 {
                    break;
                }
                let pair = |pr: &Prediction, rel: Real| {
                    self.pair(cap, obs, (pr, rel), tolerance, path, end, shape0)
                };
                let Some((mut t_fail, mut c_min)) = pair(&whole, rel) else {
                    continue;
                };
                if t_fail < end && pieces > 1 {
                    // The whole segment's ball fails: each piece's own ball is smaller, and
                    // the pair holds if every piece does.
                    (t_fail, c_min) = (end, Real::INFINITY);
                    for k in 0..pieces {
                        let pr = self.predict(obs, eps_v, (k, pieces));
                        if let Some((t, c)) = pair(&pr, pr.closing(path, switches)) {
                            t_fail = t_fail.min(t);
                            c_min = c_min.min(c);
                        }
                    }
                }
                verdict.clearance = verdict.clearance.min(c_min);
                if t_fail < verdict.survival {
                    verdict.survival = t_fail;
                    verdict.verified = false;
                    verdict.blocker = Some(j);
                    if verdict.survival < floor {
                        return verdict;
                    }
                }
            }
        }
        verdict
    }

    /// One pair's walk under the prediction `pr` up to `end`: `None` when the bounding spheres
    /// keep the clearance for the whole of it, else `(t_fail, c_min)` as [`walk`](Self::walk).
    /// `rel_speed` bounds the pair's closing speed under `pr` ([`Prediction::closing`]).
    #[allow(clippy::too_many_arguments)]
    fn pair(
        &self,
        cap: &CapsuleSnapshot,
        obs: &Obstacle,
        (pr, rel_speed): (&Prediction, Real),
        tolerance: Real,
        path: &BasePath,
        end: Real,
        shape0: Real,
    ) -> Option<(Real, Real)> {
        let rate = rel_speed + pr.eps_v + cap.drift;
        // Whole-horizon cull on the bounding spheres at t0.
        let sphere_gap = pr.sphere_gap(cap, &(pr.velocity * self.t0));
        let growth0 = pr.eps_v * self.t0 + pr.swerve(self.t0) + self.tube_at(cap.drift, shape0);
        if sphere_gap - growth0 - rate * (end - self.t0) - (pr.swerve(end) - pr.swerve(self.t0))
            >= tolerance
        {
            return None;
        }
        Some(self.walk(
            cap,
            obs,
            pr,
            (tolerance, rate),
            path,
            end,
            (sphere_gap, growth0),
        ))
    }

    /// How many pieces of the along-error segment the check predicts `obs` by (1 when it has
    /// no such error, or when it may turn with all of its speed: every piece is then the
    /// same ball around its position now).
    fn pieces_of(&self, obs: &Obstacle) -> usize {
        if self.along > 0.0 && obs.velocity.norm() > 0.0 && self.turn_of(obs) < 1.0 {
            self.pieces.max(1)
        } else {
            1
        }
    }

    /// The share of its speed `obs` is predicted to turn with: the larger of the filter's
    /// `turn` and its own share as told, times `path_turn`.
    fn turn_of(&self, obs: &Obstacle) -> Real {
        self.turn.max(self.path_turn * obs.turn)
    }

    /// How deep and how long the backup at `v_b` stays inside the required clearance: the sum
    /// over `samples` evenly spaced times in `[t0, horizon]` of the deepest shortfall
    /// `max(0, -c_ij(t))` over every pair (and of the base's distance outside the workspace),
    /// times the spacing (m s). 0 for a backup that keeps every clearance at those times.
    ///
    /// A structure (an obstacle measured static) does not let the robot through: from the first
    /// time a backup runs into one, its deepest shortfall from it so far counts at every later
    /// time too.
    ///
    /// This ranks escapes when every one fails at once (the robot is already inside some
    /// obstacle's clearance): the one that gets out soonest and least deep under the same
    /// conservative prediction, where the survival time says nothing. An obstacle faster than
    /// the base and behind it, say: running ahead keeps the shortfall, a sidestep out of its
    /// path ends it.
    pub fn penetration(&self, v_b: &Vector3, samples: usize) -> Real {
        self.penetration_parts(v_b, samples).total
    }

    /// [`penetration`](Self::penetration) and its two parts: the same sums over the
    /// structures and the workspace alone (known exactly: the robot's own tube is their only
    /// uncertainty) and over the moving obstacles alone (their predicted worst case).
    /// `total` sums the deeper of the two at each time, so it is at most their sum.
    pub fn penetration_parts(&self, v_b: &Vector3, samples: usize) -> Penetration {
        let samples = samples.max(2);
        let step = (self.horizon - self.t0).max(0.0) / (samples - 1) as Real;
        let mut sums = Penetration {
            total: 0.0,
            structures: 0.0,
            movers: 0.0,
        };
        // The deepest shortfall from a structure so far: the robot cannot pass through one, so
        // a backup that runs into it stays there as deep (the rigid translation alone would
        // let it out on the far side of a thin pillar, as if that cost nothing).
        let mut stuck: Real = 0.0;
        for k in 0..samples {
            let t = self.t0 + step * k as Real;
            let shape = self.tube_shape(t);
            // The deepest shortfall at `t` from the structures and the workspace, and from
            // the movers.
            let mut fixed: Real = stuck;
            let mut moving: Real = 0.0;
            if let Some((base, [x_min, x_max, y_min, y_max])) = self.workspace {
                let at = base + v_b * (t - self.t0);
                let out_x = (x_min - at.x).max(at.x - x_max).max(0.0);
                let out_y = (y_min - at.y).max(at.y - y_max).max(0.0);
                fixed = fixed.max(out_x.hypot(out_y));
            }
            let mut stuck_now = stuck;
            for (obs, &eps_v) in self.obstacles.iter().zip(self.eps_v) {
                let pieces = self.pieces_of(obs);
                for piece in 0..pieces {
                    let pr = self.predict(obs, eps_v, (piece, pieces));
                    let offset = pr.velocity * t - v_b * (t - self.t0);
                    for cap in self.capsules {
                        let growth = pr.eps_v * t + pr.swerve(t) + self.tube_at(cap.drift, shape);
                        // The spheres' gap bounds the clearance from below: no shortfall beyond
                        // what its part already holds.
                        let counted = if pr.moving { moving } else { stuck_now };
                        if pr.sphere_gap(cap, &offset) - growth >= -counted {
                            continue;
                        }
                        let res = obs.closest_to_segment(&cap.a0, &cap.a1, &offset);
                        let c = res.d2.sqrt() - cap.radius - pr.clear_r - growth;
                        if pr.moving {
                            moving = moving.max(-c);
                        } else {
                            stuck_now = stuck_now.max(-c);
                        }
                    }
                }
            }
            stuck = stuck_now;
            fixed = fixed.max(stuck_now);
            sums.total += fixed.max(moving);
            sums.structures += fixed;
            sums.movers += moving;
        }
        sums.total *= step;
        sums.structures *= step;
        sums.movers *= step;
        sums
    }

    /// What the check assumes of `obs` (velocity error bound `eps_v` off the along-error
    /// segment): where it is predicted to go and how far from it a capsule must stay
    /// ([`check`](Self::check) and [`penetration`](Self::penetration) share it). `(k, n)`
    /// predicts the `k`-th of `n` equal pieces of the segment; `(0, 1)` is the whole segment.
    ///
    /// The true velocity is `v = v_hat + delta u` (`u = v_hat / |v_hat|`, `|delta| <= A =
    /// along |v_hat|`) plus an error within `eps_v`; the turn model redirects `turn |v|` of it,
    /// and `|v| <= |v_hat| + A`. A piece of half-width `w` around `delta_k` is predicted at
    /// `(1 - turn)(v_hat + delta_k u)`, within `eps_v + (1 - turn) w + turn (|v_hat| + A)`. The
    /// whole segment (`w = A`, `delta = 0`) is the isotropic ball of radius `eps_v + A + turn
    /// |v_hat|`, the prediction without an along-error.
    fn predict(&self, obs: &Obstacle, eps_v: Real, (k, n): (usize, usize)) -> Prediction {
        let (centre, bound) = obs.bounding_sphere();
        let speed = obs.velocity.norm();
        let along = self.along * speed;
        // An obstacle told it may turn (a path's corners) turns with at least its own share.
        let turn = self.turn_of(obs);
        // The piece's half-width and centre; one piece (`-A + A`, exactly 0) is the whole.
        let width = along / n.max(1) as Real;
        let delta = -along + (2 * k + 1) as Real * width;
        let velocity = if delta != 0.0 {
            obs.velocity * (1.0 + delta / speed)
        } else {
            obs.velocity
        };
        let accel = self.accel_scale * obs.accel_bound;
        let moving = self.moves(obs);
        let margin = if moving {
            self.margin
        } else {
            self.static_margin
        };
        // The turn model stays on top of the acceleration bound: predicting an obstacle with a
        // bound by the bound alone collided in 13 of 8,000 held-out hard episodes against 9
        // with both (docs/experiments.md, "Acceleration bounds").
        Prediction {
            centre,
            bound,
            velocity: velocity * (1.0 - turn),
            eps_v: eps_v + (1.0 - turn) * width + turn * (speed + along),
            accel,
            moving,
            clear_r: obs.radius() + obs.safe_distance + margin,
            sphere_r: obs.safe_distance + margin,
        }
    }

    /// Whether the check treats `obs` as moving: measured faster than [`STATIC_SPEED`], or
    /// with an acceleration bound (an obstacle that may accelerate is never a structure, even
    /// at the end of a stroke). The others are the structures of
    /// [`check_structures`](Self::check_structures).
    pub fn moves(&self, obs: &Obstacle) -> bool {
        obs.velocity.norm() > STATIC_SPEED || self.accel_scale * obs.accel_bound > 0.0
    }

    /// Whether the backup at `v_b` is verified (the walk stops at the first failing pair).
    pub fn verifies(&self, v_b: &Vector3) -> bool {
        self.check(v_b, self.horizon).verified
    }

    /// Conservative advancement of one pair from `t0` to `end`: `(t_fail, c_min)` with
    /// `t_fail = end` when the pair kept its clearance (`c_min` the smallest one measured).
    /// `at_t0` is the bounding spheres' gap and the growth at `t0`, which the caller's cull has
    /// just computed (the first measurement starts from them).
    #[allow(clippy::too_many_arguments)]
    fn walk(
        &self,
        cap: &CapsuleSnapshot,
        obs: &Obstacle,
        pr: &Prediction,
        (tolerance, rate): (Real, Real),
        path: &BasePath,
        end: Real,
        at_t0: (Real, Real),
    ) -> (Real, Real) {
        let mut t = self.t0;
        let mut c_min = Real::INFINITY;
        let (mut sphere, mut growth) = at_t0;
        let bound = pr.bound + pr.sphere_r;
        let accel = pr.accel;
        // The advance `c / rate` as a product (the loop is one chain of dependent operations,
        // and a division is its longest link).
        let per_rate = ADVANCE_SHRINK / rate;
        for k in 0..MAX_ADVANCE_STEPS {
            let offset = pr.velocity * t - path.displacement(t - self.t0);
            if k > 0 {
                // The bounding spheres first: a lower bound on the clearance, cheap.
                sphere = (cap.centre - pr.centre - offset).norm() - cap.reach - bound;
                growth = pr.eps_v * t + pr.swerve(t) + self.tube(cap.drift, t);
            }
            let mut c = sphere - growth;
            if c < tolerance {
                let res = obs.closest_to_segment(&cap.a0, &cap.a1, &offset);
                c = res.d2.sqrt() - cap.radius - pr.clear_r - growth;
                c_min = c_min.min(c);
                if c < tolerance {
                    return (t, c_min);
                }
            }
            if rate <= 0.0 {
                return (end, c_min);
            }
            t += if accel > 0.0 {
                // The growth's part `accel t² / 2` adds `accel (t s + s² / 2)` over a step
                // `s`: the clearance stays positive while `accel s² / 2 + (rate + accel t) s
                // <= c`, up to the positive root (written without cancellation).
                let b = rate + accel * t;
                2.0 * c * ADVANCE_SHRINK / (b + (b * b + 2.0 * accel * c).sqrt())
            } else {
                c * per_rate
            };
            if t >= end {
                return (end, c_min);
            }
        }
        (t, c_min)
    }
}

/// One obstacle as the check predicts it ([`CheckSetup::turn`]).
struct Prediction {
    /// Centre of the obstacle's bounding sphere now.
    centre: Point3,
    /// Radius of that sphere.
    bound: Real,
    /// The velocity it is predicted to keep: `(1 - turn) v_hat`.
    velocity: Vector3,
    /// How fast (m/s) the prediction's error grows: `eps_v + turn |v_hat|`.
    eps_v: Real,
    /// The acceleration bound (m/s²) the prediction assumes: `accel_scale accel_bound`.
    accel: Real,
    /// Measured faster than [`STATIC_SPEED`], or with an acceleration bound.
    moving: bool,
    /// Distance kept beyond the obstacle's core on top of the capsule's radius: its radius, its
    /// safe distance and the margin (the filter's, or `static_margin` for static obstacles).
    clear_r: Real,
    /// The same for the bounding spheres (whose radius includes the obstacle's).
    sphere_r: Real,
}

impl Prediction {
    /// A bound on how fast the pair closes for the backup along `path`, which `switches` to
    /// its second leg before the horizon or not: the larger of the two legs' relative speeds
    /// bounds the rate over the whole backup (once a braking backup stands, the pair closes at
    /// the obstacle's own speed).
    fn closing(&self, path: &BasePath, switches: bool) -> Real {
        let rel = (self.velocity - path.first).norm();
        if switches {
            rel.max((self.velocity - path.then).norm())
        } else {
            rel
        }
    }

    /// How far (m) the obstacle may leave the constant-velocity prediction by accelerating,
    /// by time `t`: `accel t² / 2`.
    fn swerve(&self, t: Real) -> Real {
        0.5 * self.accel * t * t
    }

    /// The gap between `cap`'s bounding sphere and the obstacle's, shifted by `offset` (the
    /// obstacle's motion relative to the capsule's), beyond `sphere_r`: a lower bound on the
    /// pair's clearance before the uncertainty growth.
    fn sphere_gap(&self, cap: &CapsuleSnapshot, offset: &Vector3) -> Real {
        (cap.centre - self.centre - offset).norm() - cap.reach - self.bound - self.sphere_r
    }
}

/// The time (s from the path's start) the base at `base` following `path` takes to leave the
/// box `[x_min, x_max, y_min, y_max]` (`+inf` if it never does, 0 if it is outside already).
fn path_exit_time(base: &Point3, path: &BasePath, [x_min, x_max, y_min, y_max]: [Real; 4]) -> Real {
    let leg = |p: &Point3, v: &Vector3| {
        exit_time(p.x, v.x, x_min, x_max).min(exit_time(p.y, v.y, y_min, y_max))
    };
    let first = leg(base, &path.first);
    if first <= path.switch {
        return first;
    }
    // Inside at the switch (the box is convex and the first leg has not left it).
    let turn = base + path.displacement(path.switch);
    path.switch + leg(&turn, &path.then)
}

/// The time a point at `x` moving at `v` takes to leave `[lo, hi]` (`+inf` if it never does, 0
/// if it is outside already).
fn exit_time(x: Real, v: Real, lo: Real, hi: Real) -> Real {
    if x < lo || x > hi {
        return 0.0;
    }
    if v > 0.0 {
        (hi - x) / v
    } else if v < 0.0 {
        (lo - x) / v
    } else {
        Real::INFINITY
    }
}

/// The fastest base velocity along the unit direction `dir` (floor plane) whose command
/// `v - d_hat` stays inside the base's velocity bounds `[lo, hi]` (per axis): `s dir` with the
/// largest such `s >= 0`.
///
/// # Example
/// ```
/// use rdcbf::backup::escape_velocity;
/// use rdcbf::math::Vector3;
/// let v = escape_velocity(&Vector3::new(1.0, 0.0, 0.0), [-1.0, -1.0], [1.0, 1.0], [0.2, 0.0]);
/// assert!((v.x - 1.2).abs() < 1e-12); // the disturbance helps: 1.2 m/s for a 1 m/s command
/// let d = std::f64::consts::FRAC_1_SQRT_2;
/// let v = escape_velocity(&Vector3::new(d, d, 0.0), [-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]);
/// assert!((v.norm() - 2f64.sqrt()).abs() < 1e-12); // both axes at their bound
/// ```
pub fn escape_velocity(dir: &Vector3, lo: [Real; 2], hi: [Real; 2], d_hat: [Real; 2]) -> Vector3 {
    let mut s = Real::INFINITY;
    for k in 0..2 {
        let c = dir[k];
        if c > 0.0 {
            s = s.min((hi[k] + d_hat[k]) / c);
        } else if c < 0.0 {
            s = s.min((lo[k] + d_hat[k]) / c);
        }
    }
    if !s.is_finite() {
        return Vector3::zeros();
    }
    Vector3::new(dir.x, dir.y, 0.0) * s.max(0.0)
}

/// The `k`-th of the [`ESCAPE_DIRECTIONS`] unit directions.
pub fn escape_direction(k: usize) -> Vector3 {
    let angle = std::f64::consts::TAU * k as Real / ESCAPE_DIRECTIONS as Real;
    Vector3::new(angle.cos(), angle.sin(), 0.0)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A seeded stream of uniform numbers in [0, 1) (xorshift64), for the random scenes.
    pub(crate) fn uniform(seed: u64) -> impl FnMut() -> Real {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as Real / (1u64 << 53) as Real
        }
    }

    /// A leaning capsule of radius 0.2 (a stand-in for the robot in the random scenes)
    /// drifting at most at `drift` m/s.
    fn leaning(drift: Real) -> [CapsuleSnapshot; 1] {
        [CapsuleSnapshot::new(
            Point3::new(0.0, 0.0, 0.1),
            Point3::new(0.2, 0.1, 1.0),
            0.2,
            drift,
        )]
    }

    /// One of the escape directions at random, at a random speed up to `top` (m/s).
    fn random_escape(next: &mut impl FnMut() -> Real, top: Real) -> Vector3 {
        let dir = escape_direction((next() * ESCAPE_DIRECTIONS as Real) as usize);
        dir * (next() * top)
    }

    fn robot() -> Vec<CapsuleSnapshot> {
        // A vertical capsule at the origin (a stand-in for the robot).
        vec![CapsuleSnapshot::new(
            Point3::new(0.0, 0.0, 0.1),
            Point3::new(0.0, 0.0, 1.0),
            0.2,
            0.0,
        )]
    }

    /// The exact clearance of `cap` from `obs` moved by `off` (m), beyond the radii, the
    /// obstacle's safe distance and `margin`, less `growth`: the brute-force references' one
    /// formula.
    fn exact_clearance(
        cap: &CapsuleSnapshot,
        obs: &Obstacle,
        off: &Vector3,
        margin: Real,
        growth: Real,
    ) -> Real {
        let r = obs.closest_to_segment(&cap.a0, &cap.a1, off);
        r.d2.sqrt() - cap.radius - obs.radius() - obs.safe_distance - margin - growth
    }

    /// The margin `check` keeps from `obs`: the filter's for moving obstacles, `static_margin`
    /// for static ones.
    fn margin_of(s: &CheckSetup<'_>, obs: &Obstacle) -> Real {
        if obs.velocity.norm() > STATIC_SPEED || obs.accel_bound > 0.0 {
            s.margin
        } else {
            s.static_margin
        }
    }

    fn setup<'a>(
        caps: &'a [CapsuleSnapshot],
        obs: &'a [Obstacle],
        eps: &'a [Real],
    ) -> CheckSetup<'a> {
        CheckSetup {
            capsules: caps,
            obstacles: obs,
            eps_v: eps,
            t0: 0.0,
            horizon: 1.0,
            margin: 0.0,
            tolerance: 0.01,
            moving_buffer: 0.0,
            static_buffer: 0.0,
            static_margin: 0.0,
            tube_gain: 0.0,
            turn: 0.0,
            path_turn: 1.0,
            along: 0.0,
            pieces: 1,
            accel_scale: 1.0,
            workspace: None,
        }
    }

    /// The smallest clearance, at densely sampled times, to an obstacle that follows its
    /// measured velocity until `turn_at` (s) and `after` from then on (no uncertainty growth:
    /// this is one realised motion, not the bound).
    fn sampled_min_turning(
        s: &CheckSetup<'_>,
        v_b: &Vector3,
        obs: &Obstacle,
        (turn_at, after): (Real, Vector3),
    ) -> Real {
        let mut best = Real::INFINITY;
        for k in 0..=4_000 {
            let t = s.t0 + (s.horizon - s.t0) * k as Real / 4_000.0;
            let moved = obs.velocity * t.min(turn_at) + after * (t - turn_at).max(0.0);
            let off = moved - v_b * (t - s.t0);
            for cap in s.capsules {
                best = best.min(exact_clearance(
                    cap,
                    obs,
                    &off,
                    s.margin,
                    s.tube(cap.drift, t),
                ));
            }
        }
        best
    }

    /// Random scenes of one obstacle and one escape, each checked with `turn`; for every
    /// verified one, 8 motions that turn once (at a random time, into a random direction, at
    /// most at the measured speed plus `eps_v`). Returns (verified, touched by a turning motion).
    fn turning_scenes(turn: Real) -> (usize, usize) {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15u64);
        let (mut verified, mut touched) = (0, 0);
        for _ in 0..300 {
            let caps = leaning(0.2 * next());
            let p = Point3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.5);
            let v = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.9;
            let obs = [Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap()];
            let eps = [0.1 * next()];
            let s = CheckSetup {
                turn,
                tube_gain: if next() < 0.5 { 0.0 } else { 10.0 },
                ..setup(&caps, &obs, &eps)
            };
            let v_b = random_escape(&mut next, 1.2);
            if !s.verifies(&v_b) {
                continue;
            }
            verified += 1;
            let speed = v.norm() + eps[0];
            let hit = (0..8).any(|_| {
                let angle = std::f64::consts::TAU * next();
                let after = Vector3::new(angle.cos(), angle.sin(), 0.0) * speed * next().sqrt();
                sampled_min_turning(&s, &v_b, &obs[0], (next() * s.horizon, after)) < -1e-9
            });
            touched += usize::from(hit);
        }
        (verified, touched)
    }

    /// `scenes(1)` (the model on) verifies more than 40 backups and none is hit; `scenes(0)`
    /// (off) verifies more and some are hit: the model covers motions the prediction without
    /// it does not.
    fn assert_the_model_covers(scenes: impl Fn(Real) -> (usize, usize)) {
        let (verified, touched) = scenes(1.0);
        assert!(verified > 40, "only {verified} scenes verified");
        assert_eq!(
            touched, 0,
            "{touched} of {verified} verified backups were hit"
        );
        let (verified0, touched0) = scenes(0.0);
        assert!(
            verified0 > verified && touched0 > 0,
            "{verified0} / {touched0}"
        );
    }

    #[test]
    fn with_full_turn_verified_backups_survive_obstacles_that_turn() {
        // With turn = 0 the constant-velocity prediction does not cover obstacles that turn.
        assert_the_model_covers(turning_scenes);
    }

    #[test]
    fn an_obstacle_told_it_turns_is_predicted_with_its_own_share() {
        // The check with the filter's share `turn` on every obstacle and the one with the share
        // on the obstacle alone (times `path_turn`) are the same check, to the bit.
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        for _ in 0..300 {
            let caps = leaning(0.2 * next());
            let p = Point3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.5);
            let v = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.9;
            let plain = Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap();
            let share = next();
            let told = [plain.with_turn(share).unwrap()];
            let plain = [plain];
            let eps = [0.1 * next()];
            let v_b = random_escape(&mut next, 1.2);
            let base = setup(&caps, &plain, &eps);
            for (path_turn, expected) in [(1.0, share), (0.5, 0.5 * share), (0.0, 0.0)] {
                let by_filter = CheckSetup {
                    turn: expected,
                    ..base
                };
                let by_obstacle = CheckSetup {
                    obstacles: &told,
                    path_turn,
                    ..base
                };
                let (a, b) = (by_filter.check(&v_b, -1.0), by_obstacle.check(&v_b, -1.0));
                assert_eq!(a, b, "share {share}, path_turn {path_turn}");
            }
        }
        for bad in [-0.1, 1.1, Real::NAN] {
            let o = Obstacle::sphere(Point3::origin(), 0.1, Vector3::zeros()).unwrap();
            assert!(o.with_turn(bad).is_err(), "{bad}");
        }
    }

    /// Random scenes of one oscillating obstacle (`p(t) = p + A d (sin(w t + phi) - sin phi)`,
    /// measured exactly now, acceleration bound `A w²`) and one escape, each checked with the
    /// acceleration bound scaled by `accel_scale`. Returns (verified, touched by the motion).
    fn oscillating_scenes(accel_scale: Real) -> (usize, usize) {
        let mut next = uniform(0x6a09_e667_f3bc_c909u64);
        let (mut verified, mut touched) = (0, 0);
        for _ in 0..400 {
            let caps = leaning(0.0);
            let p = Point3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.5);
            let angle = std::f64::consts::TAU * next();
            let d = Vector3::new(angle.cos(), angle.sin(), 0.0);
            let (amplitude, omega) = (0.3 + 0.9 * next(), 0.5 + 2.5 * next());
            let phi = std::f64::consts::TAU * next();
            let v = d * (amplitude * omega * phi.cos());
            let obs = [Obstacle::sphere(p, 0.1 + 0.2 * next(), v)
                .unwrap()
                .with_accel_bound(amplitude * omega * omega)
                .unwrap()];
            let eps = [0.0];
            // The default turn share, which the check adds to the bound.
            let s = CheckSetup {
                accel_scale,
                turn: 0.25,
                ..setup(&caps, &obs, &eps)
            };
            let v_b = random_escape(&mut next, 1.2);
            if !s.verifies(&v_b) {
                continue;
            }
            verified += 1;
            let worst = (0..=4_000)
                .map(|k| {
                    let t = s.horizon * k as Real / 4_000.0;
                    let moved = d * (amplitude * ((omega * t + phi).sin() - phi.sin()));
                    exact_clearance(&caps[0], &obs[0], &(moved - v_b * t), s.margin, 0.0)
                })
                .fold(Real::INFINITY, Real::min);
            touched += usize::from(worst < -1e-9);
        }
        (verified, touched)
    }

    #[test]
    fn with_the_acceleration_bound_verified_backups_survive_oscillating_obstacles() {
        // Without the bound, predicting the measured velocity does not cover an oscillation.
        assert_the_model_covers(oscillating_scenes);
    }

    /// Random scenes of one obstacle measured at `v_hat` by a sensor with a speed-gain error
    /// (true velocity `v_hat (1 + delta)`, `|delta| <= e`, plus an error within `eps_abs` in
    /// any direction) and one escape. Each is checked twice: with the error along the measured
    /// velocity (`along = e`, split into `pieces`) and isotropically (`eps_v = eps_abs + e
    /// |v_hat|`). For every backup the first verifies, 8 true motions: constant velocities on
    /// the segment (its ends among them), or, when the scene's turn share is 1, ones that turn
    /// once into any direction at most at the true speed. Returns (verified along, verified
    /// isotropically, touched by a true motion); panics if a backup verified isotropically
    /// fails along.
    fn speed_gain_scenes(pieces: usize) -> (usize, usize, usize) {
        let mut next = uniform(0x3c6e_f372_fe94_f82bu64);
        let (mut along_ok, mut iso_ok, mut touched) = (0, 0, 0);
        for _ in 0..400 {
            let caps = leaning(0.2 * next());
            let p = Point3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.5);
            let v_hat = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.8;
            let obs = [Obstacle::sphere(p, 0.1 + 0.2 * next(), v_hat).unwrap()];
            let (e, eps_abs) = (0.7 * next(), 0.05 * next());
            let turn = if next() < 0.7 { 0.0 } else { 1.0 };
            let eps = [eps_abs];
            let eps_iso = [eps_abs + e * v_hat.norm()];
            let s = CheckSetup {
                turn,
                along: e,
                pieces,
                tube_gain: if next() < 0.5 { 0.0 } else { 10.0 },
                ..setup(&caps, &obs, &eps)
            };
            let iso = CheckSetup {
                along: 0.0,
                pieces: 1,
                eps_v: &eps_iso,
                ..s
            };
            let v_b = random_escape(&mut next, 1.2);
            let verified = s.verifies(&v_b);
            if iso.verifies(&v_b) {
                iso_ok += 1;
                assert!(
                    verified,
                    "verified isotropically, not along: {v_b:?} {obs:?}"
                );
            }
            if !verified {
                continue;
            }
            along_ok += 1;
            let hit = (0..8).any(|k| {
                let delta = match k {
                    0 => -e,
                    1 => e,
                    _ => e * (2.0 * next() - 1.0),
                };
                let angle = std::f64::consts::TAU * next();
                let w = Vector3::new(angle.cos(), angle.sin(), 0.0) * eps_abs * next().sqrt();
                let v_true = v_hat * (1.0 + delta) + w;
                let (turn_at, after) = if turn > 0.0 {
                    let a = std::f64::consts::TAU * next();
                    let speed = v_true.norm() * next().sqrt();
                    (
                        next() * s.horizon,
                        Vector3::new(a.cos(), a.sin(), 0.0) * speed,
                    )
                } else {
                    (s.horizon, v_true)
                };
                let moving = Obstacle::sphere(p, obs[0].radius(), v_true).unwrap();
                sampled_min_turning(&s, &v_b, &moving, (turn_at, after)) < -1e-9
            });
            touched += usize::from(hit);
        }
        (along_ok, iso_ok, touched)
    }

    #[test]
    fn an_error_along_the_measured_velocity_verifies_more_and_never_touches() {
        for pieces in [1, 4, 9] {
            let (along, iso, touched) = speed_gain_scenes(pieces);
            assert_eq!(
                touched, 0,
                "{pieces} pieces: {touched} of {along} verified were hit"
            );
            // The isotropic ball holds the segment: every piece count verifies what it does,
            // one piece exactly that, more pieces more.
            if pieces == 1 {
                assert_eq!(along, iso);
            } else {
                assert!(
                    along > iso && iso > 40,
                    "{pieces} pieces: {along} against {iso}"
                );
            }
        }
    }

    /// Brute force: the clearance at densely sampled times.
    fn sampled_min(s: &CheckSetup<'_>, v_b: &Vector3) -> Real {
        sampled_min_stopping(s, v_b, Real::INFINITY)
    }

    /// [`sampled_min`] for the backup that drives at `v_b` for `stop` s and then stands.
    fn sampled_min_stopping(s: &CheckSetup<'_>, v_b: &Vector3, stop: Real) -> Real {
        sampled_min_dogleg(s, v_b, stop, &Vector3::zeros())
    }

    #[test]
    fn a_head_on_sphere_fails_standing_still_and_passes_stepping_aside() {
        let caps = robot();
        let ball = Obstacle::sphere(
            Point3::new(1.0, 0.0, 0.5),
            0.2,
            Vector3::new(-0.8, 0.0, 0.0),
        )
        .unwrap();
        let obs = [ball];
        let eps = [0.05];
        let s = setup(&caps, &obs, &eps);
        // Standing still, the clearance 1.0 - 0.4 - 0.85 t falls below 0.01 at t = 0.694.
        let stand = s.check(&Vector3::zeros(), Real::NEG_INFINITY);
        assert!(!stand.verified);
        // (conservative advancement reports it where the clearance reaches 0 at the latest).
        assert!(
            stand.survival >= 0.59 / 0.85 - 1e-9 && stand.survival <= 0.6 / 0.85 + 1e-9,
            "{stand:?}"
        );
        let aside = s.check(&Vector3::new(0.0, 1.0, 0.0), Real::NEG_INFINITY);
        assert!(aside.verified, "{aside:?}");
        assert!(sampled_min(&s, &Vector3::new(0.0, 1.0, 0.0)) >= 0.0);
    }

    #[test]
    fn verified_backups_never_touch_under_dense_sampling() {
        // Random scenes: whenever the check verifies, the densely sampled clearance is >= 0.
        let mut next = uniform(0x2545_f491_4f6c_dd1du64);
        let (mut verified, mut rejected) = (0, 0);
        for _ in 0..400 {
            let caps = leaning(0.3 * next());
            let p = Point3::new(4.0 * next() - 2.0, 4.0 * next() - 2.0, 0.5);
            let v = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.9;
            let o = if next() < 0.5 {
                Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap()
            } else {
                Obstacle::capsule(p, p + Vector3::new(0.3, 0.2, 0.6), 0.1, v).unwrap()
            };
            // Half of them may accelerate (the quadratic growth and its advancement step).
            let accel = if next() < 0.5 { 0.0 } else { 3.0 * next() };
            let obs = [o.with_accel_bound(accel).unwrap()];
            let eps = [0.1 * next()];
            let s = CheckSetup {
                tube_gain: if next() < 0.5 { 0.0 } else { 10.0 },
                ..setup(&caps, &obs, &eps)
            };
            let dir = escape_direction((next() * ESCAPE_DIRECTIONS as Real) as usize);
            let v_b = dir * (next() * 1.4);
            let verdict = s.check(&v_b, Real::NEG_INFINITY);
            let truth = sampled_min(&s, &v_b);
            if verdict.verified {
                verified += 1;
                assert!(
                    truth >= -1e-9,
                    "verified but sampled clearance {truth}: {verdict:?}"
                );
            } else {
                rejected += 1;
            }
        }
        assert!(verified > 50 && rejected > 20, "{verified} / {rejected}");
    }

    #[test]
    fn verified_stopping_backups_never_touch_under_dense_sampling() {
        // As above, for backups that drive for a random time and then stand: whenever the
        // check verifies one, the densely sampled clearance of that motion is >= 0.
        let mut next = uniform(0x5851_f42d_4c95_7f2du64);
        let (mut verified, mut rejected) = (0, 0);
        for _ in 0..400 {
            // Half of them structures, the rest movers.
            let (caps, obs, eps, tube_gain) = random_scene(&mut next, 0.5);
            let v = obs[0].velocity;
            let s = CheckSetup {
                tube_gain,
                ..setup(&caps, &obs, &eps)
            };
            let dir = escape_direction((next() * ESCAPE_DIRECTIONS as Real) as usize);
            // A quarter of them flee at the mover's own velocity (its gap then closes only
            // once the base stands).
            let v_b = if v.norm() > 0.0 && next() < 0.25 {
                v
            } else {
                dir * (0.5 + next() * 0.9)
            };
            let stop = next() * 1.2;
            let verdict = s.check_stopping(&v_b, stop, Real::NEG_INFINITY);
            let truth = sampled_min_stopping(&s, &v_b, stop);
            if verdict.verified {
                verified += 1;
                assert!(
                    truth >= -1e-9,
                    "verified but sampled clearance {truth}: stop {stop}, {verdict:?}"
                );
            } else {
                rejected += 1;
            }
        }
        assert!(verified > 50 && rejected > 20, "{verified} / {rejected}");
    }

    /// The smallest clearance at densely sampled times along the base path that drives at
    /// `first` until `switch` (s after `t0`) and at `then` after it, each pair's uncertainty
    /// growth subtracted (the path written out here, not through [`BasePath`]).
    fn sampled_min_dogleg(
        s: &CheckSetup<'_>,
        first: &Vector3,
        switch: Real,
        then: &Vector3,
    ) -> Real {
        let mut best = Real::INFINITY;
        for k in 0..=20_000 {
            let t = s.t0 + (s.horizon - s.t0) * k as Real / 20_000.0;
            let a = t - s.t0;
            let moved = if a < switch {
                first * a
            } else {
                first * switch + then * (a - switch)
            };
            for (obs, &eps) in s.obstacles.iter().zip(s.eps_v) {
                for cap in s.capsules {
                    let off = obs.velocity * t - moved;
                    let swerve = 0.5 * s.accel_scale * obs.accel_bound * t * t;
                    let growth = eps * t + swerve + s.tube(cap.drift, t);
                    best = best.min(exact_clearance(cap, obs, &off, margin_of(s, obs), growth));
                }
            }
        }
        best
    }

    #[test]
    fn verified_doglegs_never_touch_under_dense_sampling() {
        // Backups that drive at one velocity for a random time and at another after it (or
        // stand, then leave): whenever the check verifies one, the densely sampled clearance
        // of that motion is >= 0.
        let mut next = uniform(0x2545_f491_4f6c_dd1du64);
        let (mut verified, mut rejected) = (0, 0);
        for _ in 0..400 {
            let (caps, obs, eps, tube_gain) = random_scene(&mut next, 0.3);
            let s = CheckSetup {
                tube_gain,
                t0: if next() < 0.5 { 0.0 } else { 0.02 },
                ..setup(&caps, &obs, &eps)
            };
            let first = if next() < 0.25 {
                Vector3::zeros()
            } else {
                random_escape(&mut next, 1.4)
            };
            let then = random_escape(&mut next, 1.4);
            let switch = next() * 1.2;
            let path = BasePath {
                first,
                switch,
                then,
            };
            let verdict = s.check_path(&path, Real::NEG_INFINITY);
            let truth = sampled_min_dogleg(&s, &first, switch, &then);
            if verdict.verified {
                verified += 1;
                assert!(
                    truth >= -1e-9,
                    "verified but sampled clearance {truth}: {path:?}, {verdict:?}"
                );
            } else {
                rejected += 1;
            }
        }
        assert!(verified > 50 && rejected > 20, "{verified} / {rejected}");
    }

    #[test]
    fn a_led_walk_verifies_what_the_plain_walk_does_and_names_the_blocker() {
        // Random scenes of three obstacles and random doglegs: walking any obstacle's pairs
        // first gives the same yes/no answer; the full walk's blocker is the obstacle whose
        // pairs, checked alone, fail soonest (at the verdict's survival).
        let mut next = uniform(0x9e37_79b9_7f4a_7c15u64);
        let (mut verified, mut failed) = (0, 0);
        for _ in 0..300 {
            let caps = leaning(0.2 * next());
            let obs: Vec<Obstacle> = (0..3)
                .map(|_| {
                    let p = Point3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.5);
                    let v = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.8;
                    Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap()
                })
                .collect();
            let eps = [0.05 * next(), 0.05 * next(), 0.05 * next()];
            let s = setup(&caps, &obs, &eps);
            let path = BasePath {
                first: random_escape(&mut next, 1.4),
                switch: next(),
                then: random_escape(&mut next, 1.4),
            };
            let plain = s.check_path(&path, s.horizon).verified;
            for lead in [None, Some(0), Some(1), Some(2), Some(7)] {
                assert_eq!(s.check_path_led(&path, s.horizon, lead).verified, plain);
            }
            let full = s.check_path(&path, Real::NEG_INFINITY);
            assert_eq!(full.verified, plain);
            match full.blocker {
                None => {
                    verified += 1;
                    assert!(full.verified);
                }
                Some(j) => {
                    failed += 1;
                    let alone = |k: usize| {
                        let one = CheckSetup {
                            obstacles: &obs[k..=k],
                            eps_v: &eps[k..=k],
                            ..s
                        };
                        one.check_path(&path, Real::NEG_INFINITY).survival
                    };
                    assert_eq!(alone(j), full.survival);
                    assert!((0..3).all(|k| alone(k) >= full.survival));
                }
            }
        }
        assert!(verified > 30 && failed > 30, "{verified} / {failed}");
    }

    /// The traffic of the lane scene: a sphere crossing the lane toward -y now (moving +x) and
    /// one coming head on from `head_on_x` along the x axis, both at 0.9 m/s.
    pub(crate) fn lane_traffic(head_on_x: Real) -> [Obstacle; 2] {
        let crosser = Obstacle::sphere(
            Point3::new(-0.45, -0.5, 0.5),
            0.15,
            Vector3::new(0.9, 0.0, 0.0),
        )
        .unwrap();
        let head_on = Obstacle::sphere(
            Point3::new(head_on_x, 0.0, 0.5),
            0.15,
            Vector3::new(-0.9, 0.0, 0.0),
        )
        .unwrap();
        [crosser, head_on]
    }

    /// One obstacle drawn for the dense-sampling tests (a sphere or a pillar within 2 m,
    /// standing with probability `static_share`, else moving at up to 0.9 m/s along each
    /// axis, sometimes with an acceleration bound), its `eps_v`, a leaning robot capsule and a
    /// tube gain (0 or 10).
    fn random_scene(
        next: &mut impl FnMut() -> Real,
        static_share: Real,
    ) -> ([CapsuleSnapshot; 1], [Obstacle; 1], [Real; 1], Real) {
        let caps = leaning(0.3 * next());
        let p = Point3::new(4.0 * next() - 2.0, 4.0 * next() - 2.0, 0.5);
        let v = if next() < static_share {
            Vector3::zeros()
        } else {
            Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0) * 0.9
        };
        let o = if next() < 0.5 {
            Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap()
        } else {
            pillar(p.x, p.y, [0.05 + 0.2 * next(), 0.05 + 0.2 * next()], v)
        };
        let accel = if next() < 0.7 { 0.0 } else { 3.0 * next() };
        let obs = [o.with_accel_bound(accel).unwrap()];
        let eps = [0.1 * next()];
        let gain = if next() < 0.5 { 0.0 } else { 10.0 };
        (caps, obs, eps, gain)
    }

    #[test]
    fn waiting_for_a_crosser_then_leaving_behind_it_verifies_where_no_straight_escape_does() {
        // The workspace leaves the robot only a lane toward -y (every other escape leaves it
        // within the horizon). A sphere crosses that lane now, moving +x; another comes head
        // on from +x. Standing still, the head-on one arrives; driving down the lane at once
        // meets the crosser. Waiting 0.7 s, then driving down the lane, passes behind it.
        let caps = robot();
        let obs = lane_traffic(1.2);
        let eps = [0.02, 0.02];
        let s = CheckSetup {
            workspace: Some((Point3::origin(), [-0.3, 0.3, -3.0, 0.3])),
            ..setup(&caps, &obs, &eps)
        };
        let lane = Vector3::new(0.0, -1.0, 0.0);
        assert!(!s.verifies(&Vector3::zeros()));
        for k in 0..ESCAPE_DIRECTIONS {
            assert!(!s.verifies(&escape_direction(k)), "direction {k}");
        }
        let wait = BasePath {
            first: Vector3::zeros(),
            switch: 0.7,
            then: lane,
        };
        assert!(s.check_path(&wait, s.horizon).verified);
        assert!(sampled_min_dogleg(&s, &Vector3::zeros(), 0.7, &lane) >= 0.0);
        // Leaving too early meets the crosser.
        let early = BasePath {
            switch: 0.2,
            ..wait
        };
        assert!(!s.check_path(&early, s.horizon).verified);
    }

    #[test]
    fn a_path_switches_legs_at_its_switch_and_leaves_the_workspace_on_either_leg() {
        let path = BasePath {
            first: Vector3::new(1.0, 0.0, 0.0),
            switch: 0.3,
            then: Vector3::new(0.0, 1.0, 0.0),
        };
        assert!((path.displacement(0.2) - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-15);
        assert!((path.displacement(0.5) - Vector3::new(0.3, 0.2, 0.0)).norm() < 1e-15);
        let on = path.advanced(0.1);
        assert!((on.switch - 0.2).abs() < 1e-15 && on.first == path.first);
        assert_eq!(path.advanced(0.3), BasePath::straight(path.then));
        let box_ = [-1.0, 0.5, -1.0, 0.4];
        // The first leg ends at x = 0.3, inside; the second leaves through y = 0.4 at 0.7 s.
        assert!((path_exit_time(&Point3::origin(), &path, box_) - 0.7).abs() < 1e-12);
        // A longer first leg leaves through x = 0.5 first.
        let long = BasePath {
            switch: 0.8,
            ..path
        };
        assert!((path_exit_time(&Point3::origin(), &long, box_) - 0.5).abs() < 1e-12);
        assert_eq!(
            path_exit_time(
                &Point3::origin(),
                &BasePath::stopping(path.first, 0.3),
                box_
            ),
            Real::INFINITY
        );
    }

    #[test]
    fn stopping_short_of_a_pillar_verifies_where_driving_on_does_not() {
        // A pillar 10 cm square whose near face is 0.8 m ahead of the robot's axis (radius
        // 0.2): driving on at 1 m/s reaches it within the 1 s horizon, stopping before does not.
        let caps = robot();
        let obs = [pillar(0.85, 0.0, [0.05, 0.05], Vector3::zeros())];
        let eps = [0.0];
        let s = setup(&caps, &obs, &eps);
        let v = Vector3::new(1.0, 0.0, 0.0);
        assert!(!s.verifies(&v));
        let walls = s.check_structures(&v);
        // 0.8 - 0.2 (radius) - 0.01 (tolerance) = 0.59 m at 1 m/s, found within a tolerance.
        assert!(!walls.verified);
        assert!((walls.survival - 0.59).abs() < 0.011, "{walls:?}");
        assert!(
            s.check_stopping(&v, 0.9 * walls.survival, s.horizon)
                .verified
        );
        assert!(
            !s.check_stopping(&v, 1.1 * walls.survival, s.horizon)
                .verified
        );
        // Sideways the pillar is not in the way; standing still at once is verified too.
        assert!(s.check_structures(&Vector3::new(0.0, 1.0, 0.0)).verified);
        assert!(s.check_stopping(&v, 0.0, s.horizon).verified);
        // check_structures ignores what moves: a sphere coming head on ends the escape, not
        // its structure check.
        let mover = [Obstacle::sphere(Point3::new(1.5, 0.0, 0.5), 0.1, -v).unwrap()];
        let m = setup(&caps, &mover, &eps);
        assert!(!m.verifies(&v));
        assert!(m.check_structures(&v).verified);
        // Stopping does not save the backup from a mover that keeps coming.
        assert!(!m.check_stopping(&v, 0.2, m.horizon).verified);
        // A mover following at the escape's own velocity, 0.3 m behind: it never gains while
        // the base drives, and catches it once the base stands (the walk's rate must be the
        // closing speed after the stop, not the zero one before it).
        let follower = [Obstacle::sphere(Point3::new(-0.6, 0.0, 0.5), 0.1, v * 0.8).unwrap()];
        let f = setup(&caps, &follower, &eps);
        assert!(f.verifies(&(v * 0.8)));
        let stopping = f.check_stopping(&(v * 0.8), 0.1, f.horizon);
        assert!(!stopping.verified, "{stopping:?}");
        assert!(sampled_min_stopping(&f, &(v * 0.8), 0.1) < 0.0);
    }

    #[test]
    fn the_workspace_edge_ends_a_straight_escape_but_not_one_that_stops_before_it() {
        let caps = robot();
        let s = CheckSetup {
            workspace: Some((Point3::origin(), [-1.0, 0.5, -1.0, 1.0])),
            ..setup(&caps, &[], &[])
        };
        let v = Vector3::new(1.0, 0.0, 0.0);
        let walls = s.check_structures(&v);
        assert!(!walls.verified && (walls.survival - 0.5).abs() < 1e-12);
        assert!(s.check_stopping(&v, 0.45, s.horizon).verified);
        assert!(!s.check_stopping(&v, 0.55, s.horizon).verified);
    }

    #[test]
    fn ranking_with_a_floor_picks_what_full_walks_pick() {
        let mut next = uniform(0x1234_5678_9abc_def1u64);
        let mut stopped_early = 0;
        for _ in 0..200 {
            let caps = robot();
            let obs: Vec<Obstacle> = (0..4)
                .map(|_| {
                    let p = Point3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.5);
                    let v = Vector3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.0);
                    Obstacle::sphere(p, 0.1 + 0.2 * next(), v).unwrap()
                })
                .collect();
            let eps = [0.05, 0.1, 0.0, 0.2];
            let s = CheckSetup {
                turn: next(),
                ..setup(&caps, &obs, &eps)
            };
            let candidates: Vec<Vector3> = (0..ESCAPE_DIRECTIONS)
                .map(|k| escape_direction(k) * next())
                .collect();
            let rank = |floored: bool| {
                let mut best = (usize::MAX, Real::NEG_INFINITY, Real::NEG_INFINITY);
                for (k, v) in candidates.iter().enumerate() {
                    let floor = if floored { best.1 } else { Real::NEG_INFINITY };
                    let verdict = s.check(v, floor);
                    if (verdict.survival, verdict.clearance) > (best.1, best.2) {
                        best = (k, verdict.survival, verdict.clearance);
                    }
                }
                best
            };
            let (full, floored) = (rank(false), rank(true));
            assert_eq!(full, floored);
            stopped_early +=
                usize::from(candidates.iter().any(|v| {
                    s.check(v, full.1).survival > s.check(v, Real::NEG_INFINITY).survival
                }));
        }
        assert!(
            stopped_early > 20,
            "the floor never shortened a walk ({stopped_early})"
        );
    }

    #[test]
    fn the_workspace_ends_a_backup() {
        let caps = robot();
        let s = CheckSetup {
            workspace: Some((Point3::origin(), [-0.5, 0.5, -5.0, 5.0])),
            ..setup(&caps, &[], &[])
        };
        let v = s.check(&Vector3::new(1.0, 0.0, 0.0), Real::NEG_INFINITY);
        assert!(!v.verified && (v.survival - 0.5).abs() < 1e-12);
        assert!(
            s.check(&Vector3::new(0.0, 1.0, 0.0), Real::NEG_INFINITY)
                .verified
        );
    }

    #[test]
    fn escape_velocities_respect_the_bounds() {
        for k in 0..ESCAPE_DIRECTIONS {
            let dir = escape_direction(k);
            let d = [0.1, -0.2];
            let v = escape_velocity(&dir, [-1.0, -0.5], [1.0, 0.8], d);
            for a in 0..2 {
                let u = v[a] - d[a];
                assert!(u >= [-1.0, -0.5][a] - 1e-12 && u <= [1.0, 0.8][a] + 1e-12);
            }
            // Along the direction, and at a bound on some axis.
            assert!(v.normalize().dot(&dir) > 1.0 - 1e-12);
        }
    }

    /// Brute force for `penetration`: every pair's exact shortfall at the same sample times,
    /// no sphere bound.
    /// `(total, structures, movers)` of [`CheckSetup::penetration_parts`], from the exact
    /// shortfalls of every pair at every sample (no workspace in these setups).
    fn penetration_by_hand(s: &CheckSetup<'_>, v_b: &Vector3, samples: usize) -> [Real; 3] {
        let step = (s.horizon - s.t0) / (samples - 1) as Real;
        // Per time, the deepest shortfall of each pair; a structure's counts from then on.
        let shortfall = |k: usize, obs: &Obstacle, eps: Real, cap: &CapsuleSnapshot| {
            let t = s.t0 + step * k as Real;
            let speed = obs.velocity.norm();
            let off = obs.velocity * (1.0 - s.turn) * t - v_b * (t - s.t0);
            let growth = (eps + s.turn * speed) * t + s.tube(cap.drift, t);
            -exact_clearance(cap, obs, &off, margin_of(s, obs), growth)
        };
        let mut sums = [0.0; 3];
        for k in 0..samples {
            let (mut fixed, mut moving): (Real, Real) = (0.0, 0.0);
            for (obs, &eps) in s.obstacles.iter().zip(s.eps_v) {
                let structure = obs.velocity.norm() <= STATIC_SPEED;
                for cap in s.capsules {
                    if structure {
                        for j in 0..=k {
                            fixed = fixed.max(shortfall(j, obs, eps, cap));
                        }
                    } else {
                        moving = moving.max(shortfall(k, obs, eps, cap));
                    }
                }
            }
            sums[0] += fixed.max(moving);
            sums[1] += fixed;
            sums[2] += moving;
        }
        sums.map(|x| x * step)
    }

    #[test]
    fn penetration_matches_the_exact_shortfalls_and_is_zero_when_clear() {
        let mut next = uniform(0x51ed_2701_f00d_cafe);
        let (mut positive, mut both) = (0, 0);
        for _ in 0..300 {
            let caps = [CapsuleSnapshot::new(
                Point3::new(0.0, 0.0, 0.1),
                Point3::new(0.3 * next(), 0.2, 1.0),
                0.2,
                0.2 * next(),
            )];
            let obs: Vec<Obstacle> = (0..3)
                .map(|_| {
                    let p = Point3::new(2.0 * next() - 1.0, 2.0 * next() - 1.0, 0.5);
                    let v = Vector3::new(3.0 * next() - 1.5, 3.0 * next() - 1.5, 0.0);
                    let v = if next() < 0.3 { Vector3::zeros() } else { v };
                    Obstacle::sphere(p, 0.05 + 0.3 * next(), v).unwrap()
                })
                .collect();
            let eps = [0.1 * next(), 0.1 * next(), 0.0];
            let s = CheckSetup {
                turn: 0.5 * next(),
                margin: 0.03,
                tube_gain: 10.0,
                ..setup(&caps, &obs, &eps)
            };
            let v_b = escape_direction((next() * 16.0) as usize) * next();
            let got = s.penetration(&v_b, 13);
            let [want, structures, movers] = penetration_by_hand(&s, &v_b, 13);
            assert!((got - want).abs() < 1e-12, "{got} against {want}");
            let parts = s.penetration_parts(&v_b, 13);
            assert_eq!(parts.total, got);
            assert!(
                (parts.structures - structures).abs() < 1e-12,
                "{parts:?} {structures}"
            );
            assert!((parts.movers - movers).abs() < 1e-12, "{parts:?} {movers}");
            both += usize::from(structures > 0.0 && movers > 0.0);
            positive += usize::from(got > 0.0);
            if got == 0.0 {
                // no shortfall at any sample: every sampled clearance is kept
                assert!(want <= 0.0);
            }
        }
        assert!(
            positive > 50 && positive < 290 && both > 10,
            "{positive} scenes with a shortfall, {both} from both parts"
        );
    }

    #[test]
    fn a_structure_holds_a_backup_that_runs_into_it() {
        // A thin wall (2 cm) touching the robot at +x. Driving into it at 1 m/s, the rigid
        // translation alone would come out on the far side within the horizon (shortfall back
        // to 0, as a mover passing through would); a structure keeps the deepest one instead.
        let caps = robot(); // radius 0.2 at the origin
        let wall = |v: Vector3| pillar(0.21, 0.0, [0.01, 1.0], v);
        let eps = [0.0];
        let into = Vector3::new(1.0, 0.0, 0.0);
        let penetration = |obs: &Obstacle| {
            let s = setup(&caps, std::slice::from_ref(obs), &eps);
            s.penetration(&into, 41)
        };
        // The same wall moving at twice the static threshold along its face: no hold.
        let held = penetration(&wall(Vector3::zeros()));
        let through = penetration(&wall(Vector3::new(0.0, 2.0 * STATIC_SPEED, 0.0)));
        // Through: the shortfall rises to about the capsule's radius and falls back to 0 once
        // the capsule is past (0.42 s); held: it rises the same way and stays at its deepest.
        assert!(
            through > 0.03 && held > 3.0 * through,
            "held {held}, through {through}"
        );
        let still = [wall(Vector3::zeros())];
        let s = setup(&caps, &still, &eps);
        assert!(s.penetration(&Vector3::new(-1.0, 0.0, 0.0), 41) < 1e-12);
    }

    #[test]
    fn penetration_prefers_leaving_the_path_of_a_faster_obstacle() {
        // A ball at 1.5 m/s touching the robot from behind (-x): running ahead at 1 m/s keeps
        // the shortfall growing, standing still lets it pass through the robot (as predicted),
        // a sidestep at 1 m/s ends it soonest.
        let caps = robot();
        let obs = [Obstacle::sphere(
            Point3::new(-0.35, 0.0, 0.5),
            0.2,
            Vector3::new(1.5, 0.0, 0.0),
        )
        .unwrap()];
        let eps = [0.0];
        let s = CheckSetup {
            horizon: 0.6,
            ..setup(&caps, &obs, &eps)
        };
        let ahead = s.penetration(&Vector3::new(1.0, 0.0, 0.0), 13);
        let aside = s.penetration(&Vector3::new(0.0, 1.0, 0.0), 13);
        let still = s.penetration(&Vector3::zeros(), 13);
        assert!(aside < ahead && aside < still, "{aside} {ahead} {still}");
        // Every escape fails at once here, so the survival time cannot tell them apart.
        for v in [Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0)] {
            assert_eq!(s.check(&v, Real::NEG_INFINITY).survival, 0.0);
        }
        // A workspace wall ahead counts too.
        let walled = CheckSetup {
            workspace: Some((Point3::origin(), [-5.0, 0.1, -5.0, 5.0])),
            ..s
        };
        assert!(walled.penetration(&Vector3::new(1.0, 0.0, 0.0), 13) > ahead);
        assert_eq!(walled.penetration(&Vector3::new(0.0, 1.0, 0.0), 13), aside);
    }

    /// A static upright box (a pillar or a table leg) of half extents `h` centred at `(x, y)`.
    fn pillar(x: Real, y: Real, h: [Real; 2], velocity: Vector3) -> Obstacle {
        Obstacle::cuboid(
            Point3::new(x, y, 0.6),
            crate::math::Matrix3::identity(),
            Vector3::new(h[0], h[1], 0.6),
            crate::obstacle::CuboidModel::Exact,
            velocity,
        )
        .unwrap()
    }
}
