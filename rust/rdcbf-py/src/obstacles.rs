//! `Obstacle`: one primitive as the filter sees it (pose, measured velocity, safe distance).

use numpy::{AllowTypeChange, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rdcbf::math::{Matrix3, Point3, Vector3};
use rdcbf::obstacle::{CuboidModel, Obstacle, Shape};

use crate::errors::{invalid, to_py};

fn finite3(name: &str, v: [f64; 3]) -> PyResult<[f64; 3]> {
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(invalid(format!(
            "argument `{name}` must be finite, got {bad} in {v:?}"
        )));
    }
    Ok(v)
}

fn matrix3(name: &str, m: &PyArrayLike2<'_, f64, AllowTypeChange>) -> PyResult<Matrix3> {
    let a = m.as_array();
    if a.shape() != [3, 3] {
        return Err(invalid(format!(
            "argument `{name}` has shape {:?}, expected (3, 3)",
            a.shape()
        )));
    }
    Ok(Matrix3::from_fn(|r, c| a[[r, c]]))
}

/// An obstacle for the filter: a sphere, a capsule (also used for cylinders), a cuboid
/// (measured exactly or through the paper's bounding box) or a flat plate, with its measured
/// velocity, an extra safe distance and the bound on its acceleration that the backup check
/// assumes. Build with the static constructors.
#[pyclass(module = "safe_env._rdcbf", name = "Obstacle", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyObstacle {
    pub inner: Obstacle,
}

#[pymethods]
impl PyObstacle {
    /// A sphere.
    #[staticmethod]
    #[pyo3(signature = (center, radius, velocity = [0.0; 3], safe_distance = 0.0, accel_bound = 0.0, turn = 0.0))]
    fn sphere(
        center: [f64; 3],
        radius: f64,
        velocity: [f64; 3],
        safe_distance: f64,
        accel_bound: f64,
        turn: f64,
    ) -> PyResult<Self> {
        let o = Obstacle::sphere(
            Point3::from(finite3("center", center)?),
            radius,
            Vector3::from(velocity),
        )
        .and_then(|o| o.with_safe_distance(safe_distance))
        .and_then(|o| o.with_accel_bound(accel_bound))
        .and_then(|o| o.with_turn(turn))
        .map_err(to_py)?;
        Ok(Self { inner: o })
    }

    /// A capsule with axis `a`-`b` (a cylinder is handed over as the capsule containing it).
    #[staticmethod]
    #[pyo3(signature = (a, b, radius, velocity = [0.0; 3], safe_distance = 0.0, accel_bound = 0.0, turn = 0.0))]
    fn capsule(
        a: [f64; 3],
        b: [f64; 3],
        radius: f64,
        velocity: [f64; 3],
        safe_distance: f64,
        accel_bound: f64,
        turn: f64,
    ) -> PyResult<Self> {
        let o = Obstacle::capsule(
            Point3::from(finite3("a", a)?),
            Point3::from(finite3("b", b)?),
            radius,
            Vector3::from(velocity),
        )
        .and_then(|o| o.with_safe_distance(safe_distance))
        .and_then(|o| o.with_accel_bound(accel_bound))
        .and_then(|o| o.with_turn(turn))
        .map_err(to_py)?;
        Ok(Self { inner: o })
    }

    /// A solid box: `world = center + rotation @ local`, `|local| <= half_extents`;
    /// `exact=False` measures through the paper's bounding box.
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (center, rotation, half_extents, velocity = [0.0; 3], exact = false, safe_distance = 0.0, accel_bound = 0.0, turn = 0.0))]
    fn cuboid(
        center: [f64; 3],
        rotation: PyArrayLike2<'_, f64, AllowTypeChange>,
        half_extents: [f64; 3],
        velocity: [f64; 3],
        exact: bool,
        safe_distance: f64,
        accel_bound: f64,
        turn: f64,
    ) -> PyResult<Self> {
        let model = if exact {
            CuboidModel::Exact
        } else {
            CuboidModel::BoundingBox
        };
        let o = Obstacle::cuboid(
            Point3::from(center),
            matrix3("rotation", &rotation)?,
            Vector3::from(half_extents),
            model,
            Vector3::from(velocity),
        )
        .and_then(|o| o.with_safe_distance(safe_distance))
        .and_then(|o| o.with_accel_bound(accel_bound))
        .and_then(|o| o.with_turn(turn))
        .map_err(to_py)?;
        Ok(Self { inner: o })
    }

    /// A flat plate: the rectangle `center + s axes[0] + t axes[1]`, `|s|, |t| <= half_sizes`.
    #[staticmethod]
    #[pyo3(signature = (center, axes, half_sizes, velocity = [0.0; 3], safe_distance = 0.0, accel_bound = 0.0, turn = 0.0))]
    fn plate(
        center: [f64; 3],
        axes: [[f64; 3]; 2],
        half_sizes: [f64; 2],
        velocity: [f64; 3],
        safe_distance: f64,
        accel_bound: f64,
        turn: f64,
    ) -> PyResult<Self> {
        let o = Obstacle::plate(
            Point3::from(center),
            [Vector3::from(axes[0]), Vector3::from(axes[1])],
            half_sizes,
            Vector3::from(velocity),
        )
        .and_then(|o| o.with_safe_distance(safe_distance))
        .and_then(|o| o.with_accel_bound(accel_bound))
        .and_then(|o| o.with_turn(turn))
        .map_err(to_py)?;
        Ok(Self { inner: o })
    }

    /// `'sphere'`, `'capsule'`, `'cuboid'` or `'plate'`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.inner.shape {
            Shape::Sphere { .. } => "sphere",
            Shape::Capsule { .. } => "capsule",
            Shape::Cuboid { .. } => "cuboid",
            Shape::Plate { .. } => "plate",
        }
    }

    /// The measured velocity the filter uses.
    #[getter]
    fn velocity(&self) -> [f64; 3] {
        self.inner.velocity.into()
    }

    /// The extra safe distance.
    #[getter]
    fn safe_distance(&self) -> f64 {
        self.inner.safe_distance
    }

    /// The bound (m/s²) on how fast the obstacle's true velocity may change, which the backup
    /// check assumes (0: it keeps its velocity, within the velocity error).
    #[getter]
    fn accel_bound(&self) -> f64 {
        self.inner.accel_bound
    }

    /// How much of its speed the obstacle may turn with at any time (1: a path's corners), which
    /// the backup check assumes on top of `backup_turn`.
    #[getter]
    fn turn(&self) -> f64 {
        self.inner.turn
    }

    /// The radius added to the core distance (r_e for a bounding-box cuboid).
    #[getter]
    fn radius(&self) -> f64 {
        self.inner.radius()
    }

    /// `(centre, radius)` of a sphere containing the obstacle.
    #[getter]
    fn bounding_sphere(&self) -> ([f64; 3], f64) {
        let (c, r) = self.inner.bounding_sphere();
        (c.coords.into(), r)
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let o = &slf.get().inner;
        let cls = slf.get_type();
        let v: [f64; 3] = o.velocity.into();
        let sd = o.safe_distance;
        let acc = o.accel_bound;
        let turn = o.turn;
        let (ctor, args) = match o.shape {
            Shape::Sphere { center, radius } => (
                "sphere",
                PyTuple::new(
                    py,
                    [
                        <[f64; 3]>::from(center.coords)
                            .into_pyobject(py)?
                            .into_any(),
                        radius.into_pyobject(py)?.into_any(),
                        v.into_pyobject(py)?.into_any(),
                        sd.into_pyobject(py)?.into_any(),
                        acc.into_pyobject(py)?.into_any(),
                        turn.into_pyobject(py)?.into_any(),
                    ],
                )?,
            ),
            Shape::Capsule { a, b, radius } => (
                "capsule",
                PyTuple::new(
                    py,
                    [
                        <[f64; 3]>::from(a.coords).into_pyobject(py)?.into_any(),
                        <[f64; 3]>::from(b.coords).into_pyobject(py)?.into_any(),
                        radius.into_pyobject(py)?.into_any(),
                        v.into_pyobject(py)?.into_any(),
                        sd.into_pyobject(py)?.into_any(),
                        acc.into_pyobject(py)?.into_any(),
                        turn.into_pyobject(py)?.into_any(),
                    ],
                )?,
            ),
            Shape::Cuboid { cuboid, model, .. } => {
                let m = cuboid.rotation.matrix();
                let rows: Vec<Vec<f64>> = (0..3)
                    .map(|r| (0..3).map(|c| m[(r, c)]).collect())
                    .collect();
                (
                    "cuboid",
                    PyTuple::new(
                        py,
                        [
                            <[f64; 3]>::from(cuboid.center.coords)
                                .into_pyobject(py)?
                                .into_any(),
                            numpy::PyArray2::from_vec2(py, &rows)
                                .map_err(|e| invalid(e.to_string()))?
                                .into_any(),
                            <[f64; 3]>::from(cuboid.half_extents)
                                .into_pyobject(py)?
                                .into_any(),
                            v.into_pyobject(py)?.into_any(),
                            (model == CuboidModel::Exact)
                                .into_pyobject(py)?
                                .to_owned()
                                .into_any(),
                            sd.into_pyobject(py)?.into_any(),
                            acc.into_pyobject(py)?.into_any(),
                            turn.into_pyobject(py)?.into_any(),
                        ],
                    )?,
                )
            }
            Shape::Plate { rect } => (
                "plate",
                PyTuple::new(
                    py,
                    [
                        <[f64; 3]>::from(rect.center.coords)
                            .into_pyobject(py)?
                            .into_any(),
                        [
                            <[f64; 3]>::from(rect.axes[0]),
                            <[f64; 3]>::from(rect.axes[1]),
                        ]
                        .into_pyobject(py)?
                        .into_any(),
                        rect.half_sizes.into_pyobject(py)?.into_any(),
                        v.into_pyobject(py)?.into_any(),
                        sd.into_pyobject(py)?.into_any(),
                        acc.into_pyobject(py)?.into_any(),
                        turn.into_pyobject(py)?.into_any(),
                    ],
                )?,
            ),
        };
        Ok((cls.getattr(ctor)?, args))
    }

    fn __repr__(&self) -> String {
        let (c, r) = self.inner.bounding_sphere();
        format!(
            "Obstacle.{}(centre={:?}, bounding_radius={r:.4}, velocity={:?})",
            self.kind(),
            <[f64; 3]>::from(c.coords),
            self.velocity()
        )
    }
}
