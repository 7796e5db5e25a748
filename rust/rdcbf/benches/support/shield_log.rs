//! Reads the shield logs `python -m training.shield_log` writes (format `rdcbf-shield-log/1`):
//! the filter's configuration as the Python shield built it from the MJCF (robot model, limits,
//! self-collision pairs, parameters by name), each episode's obstacle shapes, and per step what
//! the native filter received (`q`, `qdot`, `u_nom`, `dt`, the obstacles' measured positions and
//! velocities). A bench replays them through the same path the shield drives.
//!
//! Errors panic with the key that is wrong: this is bench input, read once before timing.

use std::path::Path;

use nalgebra::Quaternion;
use rdcbf::filter::{Filter, Limits};
use rdcbf::kinematics::{BodySpec, CapsuleSpec, JointKind, JointSpec, RobotModel};
use rdcbf::math::{Matrix3, Point3, Real, UnitQuaternion, Vector3, VectorN, NDOF};
use rdcbf::obstacle::{CuboidModel, Obstacle};
use rdcbf::params::{FilterParams, ParamValue};
use serde_json::Value;

/// The format tag the writer puts in the file.
pub const FORMAT: &str = "rdcbf-shield-log/1";

/// One logged control step.
pub struct LoggedStep {
    pub q: VectorN,
    pub qdot: VectorN,
    pub u_nom: VectorN,
    pub dt: Real,
    pub positions: Vec<Point3>,
    pub velocities: Vec<Vector3>,
    /// The safe command the filter answered in the logged run.
    pub u_safe: VectorN,
}

/// One episode: the obstacles handed to `set_obstacles`, then its steps.
pub struct LoggedEpisode {
    pub obstacles: Vec<Obstacle>,
    pub steps: Vec<LoggedStep>,
}

/// A whole log.
pub struct ShieldLog {
    pub env_id: String,
    pub filter: Filter,
    pub episodes: Vec<LoggedEpisode>,
    /// The shield's step seen from Python in the run that was logged (µs, p50).
    pub python_us_p50: Real,
    /// The same, mean over the steps (µs): what a criterion sample averages.
    pub python_us_mean: Real,
}

fn at<'a>(v: &'a Value, key: &str, what: &str) -> &'a Value {
    v.get(key)
        .unwrap_or_else(|| panic!("{what} is missing the key `{key}`"))
}

fn real(v: &Value, what: &str) -> Real {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} must be a number, got {v}"))
}

/// A number where JSON's `null` stands for an infinite bound (`inf` with the given sign).
fn bound(v: &Value, sign: Real, what: &str) -> Real {
    if v.is_null() {
        sign * Real::INFINITY
    } else {
        real(v, what)
    }
}

fn list<'a>(v: &'a Value, what: &str) -> &'a [Value] {
    v.as_array()
        .unwrap_or_else(|| panic!("{what} must be a list, got {v}"))
}

fn reals<const N: usize>(v: &Value, what: &str) -> [Real; N] {
    let xs = list(v, what);
    assert_eq!(xs.len(), N, "{what} must have {N} numbers");
    std::array::from_fn(|i| real(&xs[i], what))
}

fn vector_n(v: &Value, what: &str) -> VectorN {
    VectorN::from(reals::<NDOF>(v, what))
}

fn index(v: &Value, what: &str) -> usize {
    v.as_u64()
        .unwrap_or_else(|| panic!("{what} must be an index >= 0, got {v}")) as usize
}

fn text<'a>(v: &'a Value, what: &str) -> &'a str {
    v.as_str()
        .unwrap_or_else(|| panic!("{what} must be a string, got {v}"))
}

fn model(v: &Value) -> RobotModel {
    let bodies = list(at(v, "bodies", "model"), "model.bodies")
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let what = format!("bodies[{i}]");
            let joints = list(at(b, "joints", &what), &what)
                .iter()
                .map(|j| JointSpec {
                    kind: match text(at(j, "kind", &what), &what) {
                        "slide" => JointKind::Slide,
                        "hinge" => JointKind::Hinge,
                        other => panic!("{what}: unknown joint kind {other:?}"),
                    },
                    axis: Vector3::from(reals::<3>(at(j, "axis", &what), &what)),
                    anchor: Vector3::from(reals::<3>(at(j, "anchor", &what), &what)),
                    qpos0: real(at(j, "qpos0", &what), &what),
                    dof: index(at(j, "dof", &what), &what),
                })
                .collect();
            let q = reals::<4>(at(b, "quat", &what), &what);
            let parent = at(b, "parent", &what).as_i64().expect("parent index");
            BodySpec {
                name: text(at(b, "name", &what), &what).to_owned(),
                parent: usize::try_from(parent).ok(),
                pos: Vector3::from(reals::<3>(at(b, "pos", &what), &what)),
                quat: UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3])),
                joints,
            }
        })
        .collect();
    let capsules = list(at(v, "capsules", "model"), "model.capsules")
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let what = format!("capsules[{i}]");
            CapsuleSpec {
                name: text(at(c, "name", &what), &what).to_owned(),
                body: index(at(c, "body", &what), &what),
                p0: Point3::from(reals::<3>(at(c, "p0", &what), &what)),
                p1: Point3::from(reals::<3>(at(c, "p1", &what), &what)),
                radius: real(at(c, "radius", &what), &what),
            }
        })
        .collect();
    RobotModel::new(bodies, capsules).expect("a valid robot model")
}

fn limits(v: &Value) -> Limits {
    let mut limits = Limits::velocity(
        vector_n(at(v, "velocity_lo", "log"), "velocity_lo"),
        vector_n(at(v, "velocity_hi", "log"), "velocity_hi"),
    );
    let position = at(v, "position_limits", "log");
    if !position.is_null() {
        let rows = list(position, "position_limits");
        assert_eq!(rows.len(), NDOF, "position_limits must have {NDOF} rows");
        for (k, row) in rows.iter().enumerate() {
            let r = list(row, "position_limits row");
            let (lo, hi) = (
                bound(&r[0], -1.0, "position_limits"),
                bound(&r[1], 1.0, "position_limits"),
            );
            limits.position[k] = (lo.is_finite() && hi.is_finite()).then_some((lo, hi));
        }
    }
    let workspace = at(v, "workspace", "log");
    limits.workspace = (!workspace.is_null()).then(|| reals::<4>(workspace, "workspace"));
    limits
}

fn params(v: &Value) -> FilterParams {
    let mut p = FilterParams::default();
    let map = v.as_object().expect("params must be a dict");
    for (key, value) in map {
        let value = match value {
            Value::Bool(b) => ParamValue::Bool(*b),
            Value::String(s) => ParamValue::Name(s),
            other => ParamValue::Real(real(other, key)),
        };
        p.set(key, value)
            .unwrap_or_else(|e| panic!("params.{key}: {e}"));
    }
    p
}

fn obstacle(v: &Value, what: &str) -> Obstacle {
    let kind = text(at(v, "kind", what), what);
    let a = list(at(v, "args", what), what);
    let p3 = |i: usize| Point3::from(reals::<3>(&a[i], what));
    let v3 = |i: usize| Vector3::from(reals::<3>(&a[i], what));
    // Each constructor's arguments end with the safe distance (at index `sd`), then the
    // acceleration bound (absent from logs written before it).
    let (o, sd) = match kind {
        "sphere" => (Obstacle::sphere(p3(0), real(&a[1], what), v3(2)), 3),
        "capsule" => (Obstacle::capsule(p3(0), p3(1), real(&a[2], what), v3(3)), 4),
        "cuboid" => {
            let rows = list(&a[1], what);
            let r: Vec<[Real; 3]> = rows.iter().map(|row| reals::<3>(row, what)).collect();
            let rotation = Matrix3::from_fn(|i, j| r[i][j]);
            let model = if a[4].as_bool().expect("cuboid exact flag") {
                CuboidModel::Exact
            } else {
                CuboidModel::BoundingBox
            };
            (Obstacle::cuboid(p3(0), rotation, v3(2), model, v3(3)), 5)
        }
        "plate" => {
            let axes = list(&a[1], what);
            let axes = [
                Vector3::from(reals::<3>(&axes[0], what)),
                Vector3::from(reals::<3>(&axes[1], what)),
            ];
            (
                Obstacle::plate(p3(0), axes, reals::<2>(&a[2], what), v3(3)),
                4,
            )
        }
        other => panic!("{what}: unknown obstacle kind {other:?}"),
    };
    let accel = a.get(sd + 1).map_or(0.0, |x| real(x, what));
    o.and_then(|o| o.with_safe_distance(real(&a[sd], what)))
        .and_then(|o| o.with_accel_bound(accel))
        .unwrap_or_else(|e| panic!("{what}: {e}"))
}

fn points(v: &Value, what: &str) -> Vec<[Real; 3]> {
    list(v, what).iter().map(|p| reals::<3>(p, what)).collect()
}

/// Reads a log.
///
/// # Panics
/// On an unreadable file, another format, or a key missing or of the wrong type (named).
pub fn load(path: &Path) -> ShieldLog {
    let text_in = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read the shield log {}: {e}", path.display()));
    let v: Value = serde_json::from_str(&text_in)
        .unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()));
    let format = text(at(&v, "format", "log"), "format");
    assert_eq!(format, FORMAT, "{} is not a shield log", path.display());
    let pairs = list(at(&v, "self_pairs", "log"), "self_pairs")
        .iter()
        .map(|p| {
            let ij = list(p, "self_pairs");
            (index(&ij[0], "self_pairs"), index(&ij[1], "self_pairs"))
        })
        .collect();
    let filter = Filter::with_self_pairs(
        model(at(&v, "model", "log")),
        limits(&v),
        params(at(&v, "params", "log")),
        pairs,
    )
    .expect("a valid filter");
    let episodes = list(at(&v, "episodes", "log"), "episodes")
        .iter()
        .enumerate()
        .map(|(e, ep)| {
            let what = format!("episodes[{e}]");
            let obstacles = list(at(ep, "obstacles", &what), &what)
                .iter()
                .enumerate()
                .map(|(k, o)| obstacle(o, &format!("{what}.obstacles[{k}]")))
                .collect::<Vec<_>>();
            let steps = list(at(ep, "steps", &what), &what)
                .iter()
                .map(|s| {
                    let positions = points(at(s, "positions", &what), "positions");
                    let velocities = points(at(s, "velocities", &what), "velocities");
                    assert_eq!(
                        positions.len(),
                        obstacles.len(),
                        "{what}: one position each"
                    );
                    LoggedStep {
                        q: vector_n(at(s, "q", &what), "q"),
                        qdot: vector_n(at(s, "qdot", &what), "qdot"),
                        u_nom: vector_n(at(s, "u_nom", &what), "u_nom"),
                        dt: real(at(s, "dt", &what), "dt"),
                        positions: positions.into_iter().map(Point3::from).collect(),
                        velocities: velocities.into_iter().map(Vector3::from).collect(),
                        u_safe: vector_n(at(s, "u_safe", &what), "u_safe"),
                    }
                })
                .collect();
            LoggedEpisode { obstacles, steps }
        })
        .collect();
    let python = at(&v, "python", "log");
    ShieldLog {
        env_id: text(at(&v, "env_id", "log"), "env_id").to_owned(),
        filter,
        episodes,
        python_us_p50: real(
            at(python, "filter_us_p50", "python"),
            "python.filter_us_p50",
        ),
        python_us_mean: real(
            at(python, "filter_us_mean", "python"),
            "python.filter_us_mean",
        ),
    }
}
