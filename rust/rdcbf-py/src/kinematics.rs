//! `RobotModel`: the kinematic tree and collision capsules, built from plain Python data (the
//! description `safe_env.robot_model.extract_robot` reads off the MJCF).

use nalgebra::Quaternion;
use numpy::ndarray::{Array2, Array3};
use numpy::{AllowTypeChange, IntoPyArray, PyArray2, PyArray3, PyArrayLike1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use rdcbf::kinematics::{BodySpec, CapsuleSpec, FkState, JointKind, JointSpec, RobotModel};
use rdcbf::math::{Jacobian, Point3, UnitQuaternion, Vector3, NDOF};

use crate::convert::q_vector;
use crate::errors::{invalid, run};

fn get<'py, T: FromPyObjectOwned<'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
    what: &str,
) -> PyResult<T> {
    let item = d
        .get_item(key)?
        .ok_or_else(|| invalid(format!("{what} is missing the key `{key}`")))?;
    item.extract::<T>().map_err(|e| {
        let err: PyErr = e.into();
        invalid(format!("{what}.{key} has the wrong type: {err}"))
    })
}

fn joint_from_dict(d: &Bound<'_, PyDict>, what: &str) -> PyResult<JointSpec> {
    let kind: String = get(d, "kind", what)?;
    let kind = match kind.as_str() {
        "slide" => JointKind::Slide,
        "hinge" => JointKind::Hinge,
        other => {
            return Err(invalid(format!(
                "{what}.kind must be 'slide' or 'hinge', got {other:?}"
            )))
        }
    };
    let axis: [f64; 3] = get(d, "axis", what)?;
    let anchor: [f64; 3] = get(d, "anchor", what)?;
    let dof: i64 = get(d, "dof", what)?;
    if !(0..NDOF as i64).contains(&dof) {
        return Err(invalid(format!(
            "{what}.dof must be in 0..{NDOF}, got {dof} (drop frozen joints before building)"
        )));
    }
    Ok(JointSpec {
        kind,
        axis: Vector3::from(axis),
        anchor: Vector3::from(anchor),
        qpos0: get(d, "qpos0", what)?,
        dof: dof as usize,
    })
}

fn body_from_dict(d: &Bound<'_, PyDict>, i: usize) -> PyResult<BodySpec> {
    let what = format!("bodies[{i}]");
    let parent: i64 = get(d, "parent", &what)?;
    let quat: [f64; 4] = get(d, "quat", &what)?;
    let joints: Vec<Bound<'_, PyDict>> = get(d, "joints", &what)?;
    let joints = joints
        .iter()
        .enumerate()
        .map(|(k, j)| joint_from_dict(j, &format!("{what}.joints[{k}]")))
        .collect::<PyResult<Vec<_>>>()?;
    let q = Quaternion::new(quat[0], quat[1], quat[2], quat[3]);
    Ok(BodySpec {
        name: get(d, "name", &what)?,
        parent: usize::try_from(parent).ok(),
        pos: Vector3::from(get::<[f64; 3]>(d, "pos", &what)?),
        // RobotModel::new checks the norm and renormalises.
        quat: UnitQuaternion::new_unchecked(q),
        joints,
    })
}

fn capsule_from_dict(d: &Bound<'_, PyDict>, i: usize) -> PyResult<CapsuleSpec> {
    let what = format!("capsules[{i}]");
    let body: i64 = get(d, "body", &what)?;
    Ok(CapsuleSpec {
        name: get(d, "name", &what)?,
        body: usize::try_from(body)
            .map_err(|_| invalid(format!("{what}.body must be >= 0, got {body}")))?,
        p0: Point3::from(get::<[f64; 3]>(d, "p0", &what)?),
        p1: Point3::from(get::<[f64; 3]>(d, "p1", &what)?),
        radius: get(d, "radius", &what)?,
    })
}

/// The robot's kinematic tree (MuJoCo semantics) and collision capsules.
///
/// Build it from lists of dicts: bodies `{name, parent (-1 = world), pos, quat (w, x, y, z),
/// joints: [{kind: 'slide'|'hinge', axis, anchor, qpos0, dof}]}` and capsules `{name, body,
/// p0, p1, radius}` (endpoints in the body frame). `safe_env.filter.robot_model` builds one from
/// the MJCF.
#[pyclass(module = "safe_env._rdcbf", name = "RobotModel", frozen)]
pub struct PyRobotModel {
    pub model: RobotModel,
}

#[pymethods]
impl PyRobotModel {
    #[new]
    fn new(bodies: &Bound<'_, PyList>, capsules: &Bound<'_, PyList>) -> PyResult<Self> {
        let mut b = Vec::with_capacity(bodies.len());
        for (i, item) in bodies.iter().enumerate() {
            let d = item
                .cast::<PyDict>()
                .map_err(|_| invalid(format!("bodies[{i}] must be a dict")))?;
            b.push(body_from_dict(d, i)?);
        }
        let mut c = Vec::with_capacity(capsules.len());
        for (i, item) in capsules.iter().enumerate() {
            let d = item
                .cast::<PyDict>()
                .map_err(|_| invalid(format!("capsules[{i}] must be a dict")))?;
            c.push(capsule_from_dict(d, i)?);
        }
        let py = bodies.py();
        let model = run(py, "RobotModel", move || RobotModel::new(b, c))?;
        Ok(Self { model })
    }

    /// The bundled reference robot (holonomic base + UR5e from DH), as the Rust tests use it.
    #[staticmethod]
    fn ur5e_on_holonomic_base() -> Self {
        Self {
            model: rdcbf::kinematics::ur5e_on_holonomic_base(),
        }
    }

    /// Number of bodies.
    #[getter]
    fn n_bodies(&self) -> usize {
        self.model.n_bodies()
    }

    /// Number of capsules.
    #[getter]
    fn n_capsules(&self) -> usize {
        self.model.n_capsules()
    }

    /// Body names, in index order.
    #[getter]
    fn body_names(&self) -> Vec<String> {
        self.model.bodies().iter().map(|b| b.name.clone()).collect()
    }

    /// Capsule names, in index order.
    #[getter]
    fn capsule_names(&self) -> Vec<String> {
        self.model
            .capsules()
            .iter()
            .map(|c| c.name.clone())
            .collect()
    }

    /// Capsule radii, in index order.
    #[getter]
    fn capsule_radii(&self) -> Vec<f64> {
        self.model.capsules().iter().map(|c| c.radius).collect()
    }

    /// Body index of each capsule.
    #[getter]
    fn capsule_bodies(&self) -> Vec<usize> {
        self.model.capsules().iter().map(|c| c.body).collect()
    }

    /// World body poses at `q`: `(positions (n_bodies, 3), quaternions (n_bodies, 4) w, x, y, z)`.
    #[allow(clippy::type_complexity)]
    fn forward<'py>(
        &self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let q = q_vector("q", &q)?;
        let model = &self.model;
        let poses = run(py, "RobotModel.forward", || {
            let mut fk = FkState::new(model);
            model.forward(&q, &mut fk)?;
            Ok(fk.body_poses().to_vec())
        })?;
        let n = poses.len();
        let (mut pos, mut quat) = (Array2::<f64>::zeros((n, 3)), Array2::<f64>::zeros((n, 4)));
        for (i, p) in poses.iter().enumerate() {
            for k in 0..3 {
                pos[[i, k]] = p.translation.vector[k];
            }
            let r = p.rotation.quaternion();
            for (k, v) in [r.w, r.i, r.j, r.k].into_iter().enumerate() {
                quat[[i, k]] = v;
            }
        }
        Ok((pos.into_pyarray(py), quat.into_pyarray(py)))
    }

    /// World capsule endpoints at `q`: `(n_capsules, 2, 3)`.
    fn capsule_segments<'py>(
        &self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = q_vector("q", &q)?;
        let model = &self.model;
        let segs = run(py, "RobotModel.capsule_segments", || {
            let mut fk = FkState::new(model);
            model.forward(&q, &mut fk)?;
            Ok(fk.capsule_segments().to_vec())
        })?;
        let mut out = Array3::<f64>::zeros((segs.len(), 2, 3));
        for (i, s) in segs.iter().enumerate() {
            for (e, p) in s.iter().enumerate() {
                for k in 0..3 {
                    out[[i, e, k]] = p[k];
                }
            }
        }
        Ok(out.into_pyarray(py))
    }

    /// The 3 x 8 translational Jacobian at `q` of the world point `point` attached to `body`.
    fn point_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        body: usize,
        point: [f64; 3],
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = q_vector("q", &q)?;
        let model = &self.model;
        let jac = run(py, "RobotModel.point_jacobian", || {
            let mut fk = FkState::new(model);
            model.forward(&q, &mut fk)?;
            let mut jac = Jacobian::zeros();
            model.point_jacobian(&fk, body, &Point3::from(point), &mut jac)?;
            Ok(jac)
        })?;
        let mut out = Array2::<f64>::zeros((3, NDOF));
        for r in 0..3 {
            for c in 0..NDOF {
                out[[r, c]] = jac[(r, c)];
            }
        }
        Ok(out.into_pyarray(py))
    }

    /// Capsule pairs whose bodies are more than `exclude_within` tree links apart.
    #[pyo3(signature = (exclude_within = 2))]
    fn self_collision_pairs(&self, exclude_within: usize) -> Vec<(usize, usize)> {
        self.model.self_collision_pairs(exclude_within)
    }

    /// The model as the plain data it was built from (the constructor's arguments).
    fn to_spec<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyList>, Bound<'py, PyList>)> {
        let bodies = PyList::empty(py);
        let mut joints_flat = self.model.joints().iter();
        for b in self.model.bodies() {
            let joints = PyList::empty(py);
            for j in joints_flat.by_ref().take(b.joints.len()) {
                let d = PyDict::new(py);
                let kind = match j.kind {
                    JointKind::Slide => "slide",
                    JointKind::Hinge => "hinge",
                };
                d.set_item("kind", kind)?;
                d.set_item("axis", j.axis.as_slice().to_vec())?;
                d.set_item("anchor", j.anchor.as_slice().to_vec())?;
                d.set_item("qpos0", j.qpos0)?;
                d.set_item("dof", j.dof)?;
                joints.append(d)?;
            }
            let d = PyDict::new(py);
            d.set_item("name", &b.name)?;
            d.set_item("parent", b.parent.map_or(-1, |p| p as i64))?;
            d.set_item("pos", b.pos.as_slice().to_vec())?;
            let q = b.quat.quaternion();
            d.set_item("quat", vec![q.w, q.i, q.j, q.k])?;
            d.set_item("joints", joints)?;
            bodies.append(d)?;
        }
        let capsules = PyList::empty(py);
        for c in self.model.capsules() {
            let d = PyDict::new(py);
            d.set_item("name", &c.name)?;
            d.set_item("body", c.body)?;
            d.set_item("p0", c.p0.coords.as_slice().to_vec())?;
            d.set_item("p1", c.p1.coords.as_slice().to_vec())?;
            d.set_item("radius", c.radius)?;
            capsules.append(d)?;
        }
        Ok((bodies, capsules))
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let (b, c) = slf.get().to_spec(py)?;
        Ok((
            slf.get_type().into_any(),
            PyTuple::new(py, [b.into_any(), c.into_any()])?,
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "RobotModel(n_bodies={}, n_capsules={})",
            self.model.n_bodies(),
            self.model.n_capsules()
        )
    }
}
