//! `Filter`, `Report`, `FilterBatch` and `DisturbanceObserver`: the safety filter for Python.

use numpy::ndarray::Array2;
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use std::sync::Arc;
use std::time::Instant;

use rdcbf::error::ensure_positive;
use rdcbf::filter::{BackupUse, Filter, Limits, Outcome, Report};
use rdcbf::kinematics::RobotModel;
use rdcbf::math::{Real, VectorN, NDOF};
use rdcbf::observer::DisturbanceObserver;
use rdcbf::obstacle::Obstacle;

use crate::convert::q_vector;
use crate::errors::{invalid, run, to_py};
use crate::kinematics::PyRobotModel;
use crate::obstacles::PyObstacle;
use crate::params::PyFilterParams;

fn outcome_name(o: Outcome) -> &'static str {
    match o {
        Outcome::Solved => "solved",
        Outcome::SolvedByFallback => "fallback",
        Outcome::Relaxed => "relaxed",
        Outcome::Braking => "braking",
    }
}

/// What one filter step did.
#[pyclass(module = "safe_env._rdcbf", name = "Report", frozen)]
pub struct PyReport {
    inner: Report,
    core_seconds: f64,
}

#[pymethods]
impl PyReport {
    /// What answered: `'solved'` (fast QP), `'fallback'` (clarabel), `'relaxed'` (slack QP),
    /// `'braking'`, or `'backup'` (an escape of the feasibility-preserving shield replaced the
    /// QP's answer).
    #[getter]
    fn status(&self) -> &'static str {
        if self.inner.backup.escaped() {
            "backup"
        } else {
            outcome_name(self.inner.outcome)
        }
    }
    /// How the QP itself ended, whatever answered: `'solved'`, `'fallback'`, `'relaxed'` or
    /// `'braking'`.
    #[getter]
    fn qp_status(&self) -> &'static str {
        outcome_name(self.inner.outcome)
    }
    /// Whether the CBF-QP was infeasible this step.
    #[getter]
    fn qp_infeasible(&self) -> bool {
        self.inner.qp_infeasible()
    }
    /// What the backup check did: `'not_checked'`, `'qp_verified'`, `'qp_unverified'`,
    /// `'escape'`, `'dogleg'` or `'escape_unverified'`.
    #[getter]
    fn backup(&self) -> &'static str {
        self.inner.backup.name()
    }
    /// How long (s) the verified or applied backup stays clear (NaN when not checked).
    #[getter]
    fn backup_survival(&self) -> f64 {
        self.inner.backup_survival
    }
    /// Whether the safe command differs from the nominal one.
    #[getter]
    fn intervened(&self) -> bool {
        self.inner.intervened
    }
    /// `|u_safe - u_nom|`.
    #[getter]
    fn correction(&self) -> f64 {
        self.inner.correction
    }
    /// (capsule, obstacle) pairs considered.
    #[getter]
    fn n_candidates(&self) -> usize {
        self.inner.n_candidates
    }
    /// Pairs whose distance was computed.
    #[getter]
    fn n_evaluated(&self) -> usize {
        self.inner.n_evaluated
    }
    /// Rows in the QP.
    #[getter]
    fn n_constraints(&self) -> usize {
        self.inner.n_constraints
    }
    /// Constraints active at the solution.
    #[getter]
    fn n_active(&self) -> usize {
        self.inner.n_active
    }
    /// The smallest obstacle barrier value among the evaluated pairs (inf if none).
    #[getter]
    fn h_min(&self) -> f64 {
        self.inner.h_min
    }
    /// Slack of the relaxed QP (0 unless relaxed).
    #[getter]
    fn slack(&self) -> f64 {
        self.inner.slack
    }
    /// Solver iterations.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    /// The largest constraint violation of the returned command.
    #[getter]
    fn max_violation(&self) -> f64 {
        self.inner.max_violation
    }
    /// Wall-clock time (s) of the core `Filter::step` alone, measured inside the binding (no
    /// argument conversion, GIL release or report): what a caller's own timing of the call is
    /// compared with. Not in `to_dict`, which holds the step's results only.
    #[getter]
    fn core_seconds(&self) -> f64 {
        self.core_seconds
    }

    /// Every field as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("status", self.status())?;
        d.set_item("qp_status", self.qp_status())?;
        d.set_item("qp_infeasible", self.qp_infeasible())?;
        d.set_item("backup", self.backup())?;
        d.set_item("backup_survival", self.inner.backup_survival)?;
        d.set_item("intervened", self.inner.intervened)?;
        d.set_item("correction", self.inner.correction)?;
        d.set_item("n_candidates", self.inner.n_candidates)?;
        d.set_item("n_evaluated", self.inner.n_evaluated)?;
        d.set_item("n_constraints", self.inner.n_constraints)?;
        d.set_item("n_active", self.inner.n_active)?;
        d.set_item("h_min", self.inner.h_min)?;
        d.set_item("slack", self.inner.slack)?;
        d.set_item("iterations", self.inner.iterations)?;
        d.set_item("max_violation", self.inner.max_violation)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Report(status={:?}, backup={:?}, intervened={}, n_constraints={}, n_active={}, h_min={:.4e}, slack={:.2e})",
            self.status(),
            self.backup(),
            self.inner.intervened,
            self.inner.n_constraints,
            self.inner.n_active,
            self.inner.h_min,
            self.inner.slack
        )
    }
}

/// Everything that defines a filter, kept so that it can be pickled and copied.
#[derive(Clone)]
struct Config {
    model: Arc<RobotModel>,
    limits: Limits,
    params: PyFilterParams,
    self_pairs: Vec<(usize, usize)>,
}

fn limits_from_py(
    velocity_lo: &PyArrayLike1<'_, f64, AllowTypeChange>,
    velocity_hi: &PyArrayLike1<'_, f64, AllowTypeChange>,
    position_limits: Option<&PyArrayLike2<'_, f64, AllowTypeChange>>,
    workspace: Option<[f64; 4]>,
) -> PyResult<Limits> {
    let mut limits = Limits::velocity(
        q_vector("velocity_lo", velocity_lo)?,
        q_vector("velocity_hi", velocity_hi)?,
    );
    if let Some(p) = position_limits {
        let a = p.as_array();
        if a.shape() != [NDOF, 2] {
            return Err(invalid(format!(
                "argument `position_limits` has shape {:?}, expected ({NDOF}, 2) (use +-inf for unlimited joints)",
                a.shape()
            )));
        }
        for k in 0..NDOF {
            let (lo, hi) = (a[[k, 0]], a[[k, 1]]);
            if lo.is_nan() || hi.is_nan() {
                return Err(invalid(format!(
                    "argument `position_limits` must not be NaN, got ({lo}, {hi}) at dof {k}"
                )));
            }
            limits.position[k] = (lo.is_finite() && hi.is_finite()).then_some((lo, hi));
        }
    }
    limits.workspace = workspace;
    Ok(limits)
}

fn build(py: Python<'_>, config: &Config) -> PyResult<Filter> {
    let model = (*config.model).clone();
    let (limits, params, pairs) = (
        config.limits,
        config.params.inner,
        config.self_pairs.clone(),
    );
    run(py, "Filter", move || {
        Filter::with_self_pairs(model, limits, params, pairs)
    })
}

/// The `Obstacle` objects of a Python sequence into `out` (cleared first); an error names the
/// item that is not one.
pub(crate) fn obstacles_from_list(
    list: &Bound<'_, PyAny>,
    out: &mut Vec<Obstacle>,
) -> PyResult<()> {
    out.clear();
    for (i, item) in list.try_iter()?.enumerate() {
        let item = item?;
        let o =
            item.cast::<PyObstacle>().map_err(|_| {
                invalid(format!(
                "argument `obstacles` must hold safe_env._rdcbf.Obstacle objects, item {i} is {}",
                item.get_type().name().map(|n| n.to_string()).unwrap_or_default()
            ))
            })?;
        out.push(o.get().inner);
    }
    Ok(())
}

/// The core's check of a step's period (finite and > 0), made before anything is converted or
/// replaced, so a bad `dt` leaves the filter's obstacles as they were.
fn check_dt(dt: f64) -> PyResult<()> {
    ensure_positive("dt", dt).map_err(to_py)
}

/// The RDCBF safety filter.
///
/// `Filter(model, velocity_lo, velocity_hi, params=None, position_limits=None, workspace=None,
/// self_pairs=None)`; `position_limits` is (8, 2) with +-inf for unlimited joints, `workspace`
/// is `(x_min, x_max, y_min, y_max)` for the base, `self_pairs` the capsule pairs checked for
/// self-collision (default: capsules more than two links apart).
///
/// `step(q, qdot, u_nom, dt, obstacles=None) -> (u_safe, Report)`; obstacles passed to a step
/// (or set with `set_obstacles`) stay until replaced. The GIL is released while stepping.
/// Pickling rebuilds a fresh filter with the same configuration (no observer state).
#[pyclass(module = "safe_env._rdcbf", name = "Filter")]
pub struct PyFilter {
    config: Config,
    filter: Filter,
    obstacles: Vec<Obstacle>,
}

impl PyFilter {
    fn step_inner(
        &mut self,
        py: Python<'_>,
        q: VectorN,
        qdot: VectorN,
        u_nom: VectorN,
        dt: Real,
    ) -> PyResult<(VectorN, Report, f64)> {
        let (filter, obstacles) = (&mut self.filter, &self.obstacles);
        run(py, "Filter.step", move || {
            let start = Instant::now();
            let (u, report) = filter.step(&q, &qdot, &u_nom, obstacles, dt)?;
            Ok((u, report, start.elapsed().as_secs_f64()))
        })
    }
}

#[pymethods]
impl PyFilter {
    #[new]
    #[pyo3(signature = (model, velocity_lo, velocity_hi, params = None, position_limits = None, workspace = None, self_pairs = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Py<PyRobotModel>,
        velocity_lo: PyArrayLike1<'_, f64, AllowTypeChange>,
        velocity_hi: PyArrayLike1<'_, f64, AllowTypeChange>,
        params: Option<PyFilterParams>,
        position_limits: Option<PyArrayLike2<'_, f64, AllowTypeChange>>,
        workspace: Option<[f64; 4]>,
        self_pairs: Option<Vec<(usize, usize)>>,
    ) -> PyResult<Self> {
        let limits = limits_from_py(
            &velocity_lo,
            &velocity_hi,
            position_limits.as_ref(),
            workspace,
        )?;
        let params = params.unwrap_or_else(|| PyFilterParams {
            inner: Default::default(),
        });
        let model = Arc::new(model.bind(py).get().model.clone());
        let self_pairs = self_pairs.unwrap_or_else(|| model.self_collision_pairs(2));
        let config = Config {
            model,
            limits,
            params,
            self_pairs,
        };
        let filter = build(py, &config)?;
        Ok(Self {
            config,
            filter,
            obstacles: Vec::new(),
        })
    }

    /// Replaces the stored obstacles (a list of `Obstacle`).
    fn set_obstacles(&mut self, obstacles: &Bound<'_, PyAny>) -> PyResult<()> {
        obstacles_from_list(obstacles, &mut self.obstacles)
    }

    /// Moves the stored obstacles: `positions` and `velocities` are `(n, 3)` for the `n`
    /// stored obstacles, in the same order (each obstacle keeps its shape and orientation; the
    /// position is the centre of a sphere, capsule axis, cuboid or plate). The fast way to feed
    /// a moving scene: set the obstacles once, then update them every step.
    fn update_obstacles(
        &mut self,
        positions: PyArrayLike2<'_, f64, AllowTypeChange>,
        velocities: PyArrayLike2<'_, f64, AllowTypeChange>,
    ) -> PyResult<()> {
        let n = self.obstacles.len();
        let (p, v) = (positions.as_array(), velocities.as_array());
        for (name, shape) in [("positions", p.shape()), ("velocities", v.shape())] {
            if shape != [n, 3] {
                return Err(invalid(format!(
                    "argument `{name}` has shape {shape:?}, expected ({n}, 3) for the {n} stored obstacles"
                )));
            }
        }
        for k in 0..n {
            let pos = rdcbf::math::Point3::new(p[[k, 0]], p[[k, 1]], p[[k, 2]]);
            let vel = rdcbf::math::Vector3::new(v[[k, 0]], v[[k, 1]], v[[k, 2]]);
            self.obstacles[k] = self.obstacles[k]
                .moved_to(&pos, &vel)
                .map_err(|e| invalid(format!("{e} (obstacle {k})")))?;
        }
        Ok(())
    }

    /// Number of stored obstacles.
    #[getter]
    fn n_obstacles(&self) -> usize {
        self.obstacles.len()
    }

    /// One filter step: `(u_safe, report)`.
    #[pyo3(signature = (q, qdot, u_nom, dt, obstacles = None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        qdot: PyArrayLike1<'py, f64, AllowTypeChange>,
        u_nom: PyArrayLike1<'py, f64, AllowTypeChange>,
        dt: f64,
        obstacles: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, PyReport)> {
        let (q, qdot, u_nom) = (
            q_vector("q", &q)?,
            q_vector("qdot", &qdot)?,
            q_vector("u_nom", &u_nom)?,
        );
        check_dt(dt)?;
        if let Some(list) = obstacles {
            obstacles_from_list(list, &mut self.obstacles)?;
        }
        let (u, report, core_seconds) = self.step_inner(py, q, qdot, u_nom, dt)?;
        Ok((
            PyArray1::from_slice(py, u.as_slice()),
            PyReport {
                inner: report,
                core_seconds,
            },
        ))
    }

    /// Every escape the gatekeeper's search from now would check if `step` were called next
    /// with these arguments, in its order, without changing the filter: a list of dicts with
    /// `velocity` (the base's (vx, vy), m/s), `committed` (the committed escape's slot),
    /// `verified` (straight, over the horizon), `survival` (s), `clearance` (m), `blocker` (the
    /// index of the obstacle that ends it first, or None) and `stop` (when the straight escape
    /// fails but stopping short of a structure verifies: the drive time in s, else None), and
    /// `penetration` (m s: how deep and how long it stays inside the required clearance, what
    /// ranks the escapes when every one fails at once) with its parts
    /// `penetration_structures` (the structures and the workspace) and `penetration_movers`,
    /// and `graded_share` (for an unverified escape, the largest share of the obstacles'
    /// uncertainty, of 1/2, 1/4 and 1/8, under which it verifies, else None), and
    /// `keeps_reserve` (whether it, or stopping short, also verifies for `backup_horizon +
    /// backup_reserve`, what the search from now prefers). For diagnostics.
    #[pyo3(signature = (q, u_nom, dt, obstacles = None))]
    fn explain_escapes<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        u_nom: PyArrayLike1<'py, f64, AllowTypeChange>,
        dt: f64,
        obstacles: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyList>> {
        let (q, u_nom) = (q_vector("q", &q)?, q_vector("u_nom", &u_nom)?);
        check_dt(dt)?;
        if let Some(list) = obstacles {
            obstacles_from_list(list, &mut self.obstacles)?;
        }
        let (filter, obstacles) = (&self.filter, &self.obstacles);
        let escapes = run(py, "Filter.explain_escapes", move || {
            filter.explain_escapes(&q, &u_nom, obstacles, dt)
        })?;
        let out = PyList::empty(py);
        for e in escapes {
            let d = PyDict::new(py);
            d.set_item("velocity", (e.velocity.x, e.velocity.y))?;
            d.set_item("committed", e.committed)?;
            d.set_item("verified", e.verdict.verified)?;
            d.set_item("survival", e.verdict.survival)?;
            d.set_item("clearance", e.verdict.clearance)?;
            d.set_item("blocker", e.blocker)?;
            d.set_item("stop", e.stop)?;
            d.set_item("penetration", e.penetration.total)?;
            d.set_item("penetration_structures", e.penetration.structures)?;
            d.set_item("penetration_movers", e.penetration.movers)?;
            d.set_item("graded_share", e.graded_share)?;
            d.set_item("keeps_reserve", e.keeps_reserve)?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// Forgets the observer estimate and the warm start (call at episode start).
    fn reset(&mut self) {
        self.filter.reset();
    }

    /// The observer's current disturbance estimate `d_hat`.
    #[getter]
    fn disturbance_estimate<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.filter.disturbance_estimate().as_slice())
    }

    /// The parameters (a copy).
    #[getter]
    fn params(&self) -> PyFilterParams {
        self.config.params.clone()
    }

    /// The robot model.
    #[getter]
    fn model(&self) -> PyRobotModel {
        PyRobotModel {
            model: (*self.config.model).clone(),
        }
    }

    /// The self-collision capsule pairs enforced.
    #[getter]
    fn self_pairs(&self) -> Vec<(usize, usize)> {
        self.config.self_pairs.clone()
    }

    /// The QP rows of the last step as `(A, b, tags)` with `A u >= b`.
    #[allow(clippy::type_complexity)]
    fn last_constraints<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Vec<u64>,
    ) {
        let c = self.filter.constraints();
        let mut a = Array2::<f64>::zeros((c.len(), NDOF));
        for (k, row) in c.normals().iter().enumerate() {
            for j in 0..NDOF {
                a[[k, j]] = row[j];
            }
        }
        (
            a.into_pyarray(py),
            PyArray1::from_slice(py, c.rhs()),
            c.tags().to_vec(),
        )
    }

    /// A fresh filter with the same configuration.
    fn copy(&self, py: Python<'_>) -> PyResult<Self> {
        Ok(Self {
            filter: build(py, &self.config)?,
            config: self.config.clone(),
            obstacles: self.obstacles.clone(),
        })
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let me = slf.borrow();
        let c = &me.config;
        let lo = PyArray1::from_slice(py, c.limits.velocity_lo.as_slice());
        let hi = PyArray1::from_slice(py, c.limits.velocity_hi.as_slice());
        let mut pos = Array2::<f64>::zeros((NDOF, 2));
        for k in 0..NDOF {
            let (l, h) = c.limits.position[k].unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
            pos[[k, 0]] = l;
            pos[[k, 1]] = h;
        }
        let args = PyTuple::new(
            py,
            [
                Py::new(py, me.model())?.into_bound(py).into_any(),
                lo.into_any(),
                hi.into_any(),
                Py::new(py, c.params.clone())?.into_bound(py).into_any(),
                pos.into_pyarray(py).into_any(),
                c.limits.workspace.into_pyobject(py)?.into_any(),
                PyList::new(py, c.self_pairs.iter())?.into_any(),
            ],
        )?;
        Ok((slf.get_type().into_any(), args))
    }

    fn __repr__(&self) -> String {
        format!(
            "Filter(variant={:?}, n_capsules={}, n_obstacles={}, n_self_pairs={})",
            self.config.params.inner.variant.name(),
            self.filter.model().n_capsules(),
            self.obstacles.len(),
            self.config.self_pairs.len()
        )
    }
}

/// Steps N filters (one per environment) in one call with the GIL released once.
///
/// `FilterBatch(filters)` takes copies of the given filters (their configuration and stored
/// obstacles); `set_obstacles(i, obstacles)` replaces those of filter `i`;
/// `step(q, qdot, u_nom, dt)` takes `(N, 8)` arrays and returns `(u_safe (N, 8), reports)`.
#[pyclass(module = "safe_env._rdcbf", name = "FilterBatch")]
pub struct PyFilterBatch {
    filters: Vec<PyFilter>,
}

fn rows8(
    name: &str,
    a: &PyArrayLike2<'_, f64, AllowTypeChange>,
    n: usize,
) -> PyResult<Vec<VectorN>> {
    let shape = a.shape();
    if shape != [n, NDOF] {
        return Err(invalid(format!(
            "argument `{name}` has shape {shape:?}, expected ({n}, {NDOF})"
        )));
    }
    let v = a.as_array();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let row = VectorN::from_fn(|k, _| v[[i, k]]);
        if let Some(bad) = row.iter().find(|x| !x.is_finite()) {
            return Err(invalid(format!(
                "argument `{name}` must be finite, got {bad} in row {i}"
            )));
        }
        out.push(row);
    }
    Ok(out)
}

#[pymethods]
impl PyFilterBatch {
    #[new]
    fn new(py: Python<'_>, filters: Vec<PyRef<'_, PyFilter>>) -> PyResult<Self> {
        if filters.is_empty() {
            return Err(invalid("argument `filters` must not be empty"));
        }
        let filters = filters
            .iter()
            .map(|f| f.copy(py))
            .collect::<PyResult<_>>()?;
        Ok(Self { filters })
    }

    fn __len__(&self) -> usize {
        self.filters.len()
    }

    /// Replaces the obstacles of filter `index`.
    fn set_obstacles(&mut self, index: usize, obstacles: &Bound<'_, PyAny>) -> PyResult<()> {
        let n = self.filters.len();
        let f = self
            .filters
            .get_mut(index)
            .ok_or_else(|| invalid(format!("argument `index` must be < {n}, got {index}")))?;
        f.set_obstacles(obstacles)
    }

    /// Resets filter `index`, or every filter when `index` is None.
    #[pyo3(signature = (index = None))]
    fn reset(&mut self, index: Option<usize>) -> PyResult<()> {
        match index {
            None => self.filters.iter_mut().for_each(|f| f.reset()),
            Some(i) => {
                let n = self.filters.len();
                self.filters
                    .get_mut(i)
                    .ok_or_else(|| invalid(format!("argument `index` must be < {n}, got {i}")))?
                    .reset()
            }
        }
        Ok(())
    }

    /// Steps every filter: `(u_safe (N, 8), [Report] * N)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike2<'py, f64, AllowTypeChange>,
        qdot: PyArrayLike2<'py, f64, AllowTypeChange>,
        u_nom: PyArrayLike2<'py, f64, AllowTypeChange>,
        dt: f64,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Vec<PyReport>)> {
        let n = self.filters.len();
        let (q, qdot, u_nom) = (
            rows8("q", &q, n)?,
            rows8("qdot", &qdot, n)?,
            rows8("u_nom", &u_nom, n)?,
        );
        check_dt(dt)?;
        let filters = &mut self.filters;
        let results = run(py, "FilterBatch.step", move || {
            filters
                .iter_mut()
                .enumerate()
                .map(|(i, f)| {
                    let start = Instant::now();
                    let (u, r) = f
                        .filter
                        .step(&q[i], &qdot[i], &u_nom[i], &f.obstacles, dt)?;
                    Ok((u, r, start.elapsed().as_secs_f64()))
                })
                .collect::<rdcbf::Result<Vec<_>>>()
        })?;
        let mut u = Array2::<f64>::zeros((n, NDOF));
        let mut reports = Vec::with_capacity(n);
        for (i, (ui, r, core_seconds)) in results.into_iter().enumerate() {
            for k in 0..NDOF {
                u[[i, k]] = ui[k];
            }
            reports.push(PyReport {
                inner: r,
                core_seconds,
            });
        }
        Ok((u.into_pyarray(py), reports))
    }
}

/// The paper's disturbance observer (lambda = I, W = x), updated exactly over each period.
#[pyclass(module = "safe_env._rdcbf", name = "DisturbanceObserver")]
pub struct PyObserver {
    inner: DisturbanceObserver,
}

#[pymethods]
impl PyObserver {
    #[new]
    fn new(alpha: f64) -> PyResult<Self> {
        Ok(Self {
            inner: DisturbanceObserver::new(alpha).map_err(to_py)?,
        })
    }

    /// Updates the estimate from `x_prev`, the command held over `dt` and `x_now`; returns it.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        x_prev: PyArrayLike1<'py, f64, AllowTypeChange>,
        u_applied: PyArrayLike1<'py, f64, AllowTypeChange>,
        x_now: PyArrayLike1<'py, f64, AllowTypeChange>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (a, u, b) = (
            q_vector("x_prev", &x_prev)?,
            q_vector("u_applied", &u_applied)?,
            q_vector("x_now", &x_now)?,
        );
        let d = *self.inner.update(&a, &u, &b, dt).map_err(to_py)?;
        Ok(PyArray1::from_slice(py, d.as_slice()))
    }

    /// The current estimate.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, self.inner.estimate().as_slice())
    }

    /// The gain alpha.
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.alpha()
    }

    /// Resets the estimate to zero.
    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// Registers the filter classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The names `Report.backup` takes, defined once (in the core).
    let uses = PyTuple::new(m.py(), BackupUse::ALL.map(BackupUse::name))?;
    m.add("BACKUP_USES", uses)?;
    m.add_class::<PyReport>()?;
    m.add_class::<PyFilter>()?;
    m.add_class::<PyFilterBatch>()?;
    m.add_class::<PyObserver>()?;
    Ok(())
}
