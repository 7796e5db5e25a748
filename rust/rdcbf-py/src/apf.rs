//! `Apf`: the artificial-potential-field baseline for Python.

use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use rdcbf::apf::{Apf, ApfParams, ApfReport};
use rdcbf::obstacle::Obstacle;

use crate::convert::{point, q_vector, rows, vec3};
use crate::errors::{invalid, run};
use crate::kinematics::PyRobotModel;
use crate::obstacles::PyObstacle;

fn params_dict<'py>(py: Python<'py>, p: &ApfParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("influence", p.influence)?;
    d.set_item("gain", p.gain)?;
    d.set_item("min_distance", p.min_distance)?;
    d.set_item("cell_size", p.cell_size)?;
    Ok(d)
}

fn report_dict<'py>(py: Python<'py>, r: &ApfReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("min_distance", r.min_distance)?;
    d.set_item("n_active", r.n_active)?;
    d.set_item("n_pairs", r.n_pairs)?;
    d.set_item("repulsion", r.repulsion)?;
    d.set_item("scale", r.scale)?;
    Ok(d)
}

/// The artificial-potential-field baseline: obstacles enclosed in spheres, the caller's
/// attractive command plus the repulsion of every sphere within `influence` of a robot capsule
/// (`gain (1/d - 1/influence) / d^2`, `d` clamped at `min_distance`) mapped to joint space by
/// the point Jacobians, scaled into the velocity limits (base and arm each uniformly).
///
/// `Apf(model, velocity_lo, velocity_hi, *, influence=None, gain=None, min_distance=None,
/// cell_size=None)`; a parameter left at None takes the core's default (`params` shows them).
/// `set_obstacles(obstacles)` encloses them in spheres, `update_obstacles(positions,
/// velocities)` moves them, `command(q, u_attractive) -> (u, report)` with `report` a dict
/// (`min_distance`, `n_active`, `n_pairs`, `repulsion`, `scale`). The GIL is released while
/// computing.
#[pyclass(module = "safe_env._rdcbf", name = "Apf")]
pub struct PyApf {
    apf: Apf,
}

#[pymethods]
impl PyApf {
    #[new]
    #[pyo3(signature = (model, velocity_lo, velocity_hi, *, influence = None, gain = None, min_distance = None, cell_size = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Py<PyRobotModel>,
        velocity_lo: PyArrayLike1<'_, f64, AllowTypeChange>,
        velocity_hi: PyArrayLike1<'_, f64, AllowTypeChange>,
        influence: Option<f64>,
        gain: Option<f64>,
        min_distance: Option<f64>,
        cell_size: Option<f64>,
    ) -> PyResult<Self> {
        let (lo, hi) = (
            q_vector("velocity_lo", &velocity_lo)?,
            q_vector("velocity_hi", &velocity_hi)?,
        );
        let d = ApfParams::default();
        let params = ApfParams {
            influence: influence.unwrap_or(d.influence),
            gain: gain.unwrap_or(d.gain),
            min_distance: min_distance.unwrap_or(d.min_distance),
            cell_size: cell_size.unwrap_or(d.cell_size),
        };
        let model = model.bind(py).get().model.clone();
        let apf = run(py, "Apf", move || Apf::new(model, lo, hi, params))?;
        Ok(Self { apf })
    }

    /// Replaces the obstacles (a list of `Obstacle`), enclosing each in spheres.
    fn set_obstacles(&mut self, py: Python<'_>, obstacles: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut list: Vec<Obstacle> = Vec::new();
        for (i, item) in obstacles.try_iter()?.enumerate() {
            let item = item?;
            let o = item.cast::<PyObstacle>().map_err(|_| {
                invalid(format!(
                    "argument `obstacles` must hold safe_env._rdcbf.Obstacle objects, item {i} is {}",
                    item.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                ))
            })?;
            list.push(o.get().inner);
        }
        let apf = &mut self.apf;
        run(py, "Apf.set_obstacles", move || apf.set_obstacles(&list))
    }

    /// Moves the obstacles: `positions` and `velocities` are `(n, 3)` for the `n` stored
    /// obstacles, in the same order (the position is the centre of a sphere, capsule axis,
    /// cuboid or plate; orientations are kept). Velocities are checked, not used.
    fn update_obstacles(
        &mut self,
        py: Python<'_>,
        positions: PyArrayLike2<'_, f64, AllowTypeChange>,
        velocities: PyArrayLike2<'_, f64, AllowTypeChange>,
    ) -> PyResult<()> {
        let n = Some(self.apf.n_obstacles());
        let p: Vec<_> = rows::<3>("positions", &positions, n)?
            .iter()
            .map(point)
            .collect();
        let v: Vec<_> = rows::<3>("velocities", &velocities, n)?
            .iter()
            .map(vec3)
            .collect();
        let apf = &mut self.apf;
        run(py, "Apf.update_obstacles", move || {
            apf.update_obstacles(&p, &v)
        })
    }

    /// The APF command `(u (8,), report)` at configuration `q` for the attractive command
    /// `u_attractive`.
    fn command<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        u_attractive: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyDict>)> {
        let (q, u_att) = (q_vector("q", &q)?, q_vector("u_attractive", &u_attractive)?);
        let apf = &mut self.apf;
        let (u, report) = run(py, "Apf.command", move || apf.command(&q, &u_att))?;
        Ok((
            PyArray1::from_slice(py, u.as_slice()),
            report_dict(py, &report)?,
        ))
    }

    /// Number of stored obstacles.
    #[getter]
    fn n_obstacles(&self) -> usize {
        self.apf.n_obstacles()
    }

    /// Number of spheres enclosing them.
    #[getter]
    fn n_spheres(&self) -> usize {
        self.apf.spheres().len()
    }

    /// The enclosing spheres at the obstacles' last positions: `(centers (m, 3), radii (m,))`.
    fn spheres<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>) {
        let s = self.apf.spheres();
        let mut centers = Array2::<f64>::zeros((s.len(), 3));
        for (k, sphere) in s.iter().enumerate() {
            for j in 0..3 {
                centers[[k, j]] = sphere.center[j];
            }
        }
        let radii: Vec<f64> = s.iter().map(|sphere| sphere.radius).collect();
        (centers.into_pyarray(py), PyArray1::from_vec(py, radii))
    }

    /// The obstacle index of each sphere, in the order of `spheres()`.
    #[getter]
    fn sphere_obstacles(&self) -> Vec<usize> {
        self.apf.spheres().iter().map(|s| s.obstacle).collect()
    }

    /// The parameters as a dict (`influence`, `gain`, `min_distance`, `cell_size`).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        params_dict(py, self.apf.params())
    }

    /// The default parameters (the core's `ApfParams::default()`).
    #[staticmethod]
    fn default_params(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        params_dict(py, &ApfParams::default())
    }

    fn __repr__(&self) -> String {
        let p = self.apf.params();
        format!(
            "Apf(n_obstacles={}, n_spheres={}, influence={}, gain={}, min_distance={}, cell_size={})",
            self.apf.n_obstacles(),
            self.apf.spheres().len(),
            p.influence,
            p.gain,
            p.min_distance,
            p.cell_size
        )
    }
}
