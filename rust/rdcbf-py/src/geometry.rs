//! Batched distance queries. Every function takes stacked `(N, ...)` float64 arrays (the
//! Python wrapper `safe_env.geometry` broadcasts single inputs, converts dtypes and unpacks
//! scalars) and returns one array per output.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use rdcbf::geometry::{
    closest_points_point_segment, closest_points_segment_cuboid,
    closest_points_segment_cuboid_bounding, closest_points_segment_rectangle,
    closest_points_segment_segment, cuboid_bounding_box, Cuboid, Rectangle, SegmentShape,
};
use rdcbf::math::Point3;
use rdcbf::RdcbfError;

use crate::convert::{mat3, mats, point, rows, vec3};
use crate::errors::run;

type Arr1<'py> = Bound<'py, PyArray1<f64>>;
type Arr2<'py> = Bound<'py, PyArray2<f64>>;

fn points_array<'py>(py: Python<'py>, pts: &[Point3]) -> Arr2<'py> {
    let mut a = Array2::<f64>::zeros((pts.len(), 3));
    for (i, p) in pts.iter().enumerate() {
        for k in 0..3 {
            a[[i, k]] = p[k];
        }
    }
    a.into_pyarray(py)
}

/// Adds the row index to a core error so that a bad entry of a stack can be found.
fn at_row(i: usize, err: RdcbfError) -> RdcbfError {
    match err {
        RdcbfError::InvalidArgument { name, reason } => RdcbfError::InvalidArgument {
            name,
            reason: format!("{reason} (row {i})"),
        },
        other => other,
    }
}

/// Outputs of a segment-versus-shape batch, unpacked to arrays.
struct ShapeBatch {
    d2: Vec<f64>,
    xi: Vec<f64>,
    on_segment: Vec<Point3>,
    on_shape: Vec<Point3>,
}

impl ShapeBatch {
    fn from_results(results: Vec<SegmentShape>) -> Self {
        Self {
            d2: results.iter().map(|r| r.d2).collect(),
            xi: results.iter().map(|r| r.xi).collect(),
            on_segment: results.iter().map(|r| r.point_on_segment).collect(),
            on_shape: results.iter().map(|r| r.point_on_shape).collect(),
        }
    }

    fn into_py(self, py: Python<'_>) -> (Arr1<'_>, Arr1<'_>, Arr2<'_>, Arr2<'_>) {
        (
            PyArray1::from_vec(py, self.d2),
            PyArray1::from_vec(py, self.xi),
            points_array(py, &self.on_segment),
            points_array(py, &self.on_shape),
        )
    }
}

/// Point-segment: `(d2, xi, point_on_segment)` for each row.
#[pyfunction]
pub fn point_segment_batch<'py>(
    py: Python<'py>,
    p: PyReadonlyArray2<'py, f64>,
    a0: PyReadonlyArray2<'py, f64>,
    a1: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr2<'py>)> {
    let p = rows::<3>("p", &p, None)?;
    let n = p.len();
    let (a0, a1) = (
        rows::<3>("a0", &a0, Some(n))?,
        rows::<3>("a1", &a1, Some(n))?,
    );
    let res = run(py, "point_segment", || {
        Ok((0..n)
            .map(|i| closest_points_point_segment(&point(&p[i]), &point(&a0[i]), &point(&a1[i])))
            .collect::<Vec<_>>())
    })?;
    Ok((
        PyArray1::from_vec(py, res.iter().map(|r| r.d2).collect()),
        PyArray1::from_vec(py, res.iter().map(|r| r.xi).collect()),
        points_array(
            py,
            &res.iter().map(|r| r.point_on_segment).collect::<Vec<_>>(),
        ),
    ))
}

/// Segment-segment: `(d2, xi, tau, point_a, point_b)` for each row.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn segment_segment_batch<'py>(
    py: Python<'py>,
    a0: PyReadonlyArray2<'py, f64>,
    a1: PyReadonlyArray2<'py, f64>,
    b0: PyReadonlyArray2<'py, f64>,
    b1: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr1<'py>, Arr2<'py>, Arr2<'py>)> {
    let a0 = rows::<3>("a0", &a0, None)?;
    let n = a0.len();
    let a1 = rows::<3>("a1", &a1, Some(n))?;
    let b0 = rows::<3>("b0", &b0, Some(n))?;
    let b1 = rows::<3>("b1", &b1, Some(n))?;
    let res = run(py, "segment_segment", || {
        Ok((0..n)
            .map(|i| {
                closest_points_segment_segment(
                    &point(&a0[i]),
                    &point(&a1[i]),
                    &point(&b0[i]),
                    &point(&b1[i]),
                )
            })
            .collect::<Vec<_>>())
    })?;
    Ok((
        PyArray1::from_vec(py, res.iter().map(|r| r.d2).collect()),
        PyArray1::from_vec(py, res.iter().map(|r| r.xi).collect()),
        PyArray1::from_vec(py, res.iter().map(|r| r.tau).collect()),
        points_array(py, &res.iter().map(|r| r.point_a).collect::<Vec<_>>()),
        points_array(py, &res.iter().map(|r| r.point_b).collect::<Vec<_>>()),
    ))
}

/// Segment-rectangle: `(d2, xi, point_on_segment, point_on_rectangle)` for each row.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn segment_rectangle_batch<'py>(
    py: Python<'py>,
    p0: PyReadonlyArray2<'py, f64>,
    p1: PyReadonlyArray2<'py, f64>,
    center: PyReadonlyArray2<'py, f64>,
    axes: PyReadonlyArray3<'py, f64>,
    half_sizes: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr2<'py>, Arr2<'py>)> {
    let p0 = rows::<3>("p0", &p0, None)?;
    let n = p0.len();
    let p1 = rows::<3>("p1", &p1, Some(n))?;
    let center = rows::<3>("center", &center, Some(n))?;
    let axes = mats::<2, 3>("axes", &axes, n)?;
    let half_sizes = rows::<2>("half_sizes", &half_sizes, Some(n))?;
    let res = run(py, "segment_rectangle", || {
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let rect = Rectangle::new(
                point(&center[i]),
                [vec3(&axes[i][0]), vec3(&axes[i][1])],
                half_sizes[i],
            )
            .map_err(|e| at_row(i, e))?;
            out.push(closest_points_segment_rectangle(
                &point(&p0[i]),
                &point(&p1[i]),
                &rect,
            ));
        }
        Ok(ShapeBatch::from_results(out))
    })?;
    Ok(res.into_py(py))
}

/// Segment-cuboid: `(d2, xi, point_on_segment, point_on_cuboid)` for each row; `exact = false`
/// measures to the paper's bounding shape instead of the box.
#[pyfunction]
#[pyo3(signature = (p0, p1, center, rotation, half_extents, exact = true))]
#[allow(clippy::type_complexity)]
pub fn segment_cuboid_batch<'py>(
    py: Python<'py>,
    p0: PyReadonlyArray2<'py, f64>,
    p1: PyReadonlyArray2<'py, f64>,
    center: PyReadonlyArray2<'py, f64>,
    rotation: PyReadonlyArray3<'py, f64>,
    half_extents: PyReadonlyArray2<'py, f64>,
    exact: bool,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr2<'py>, Arr2<'py>)> {
    let p0 = rows::<3>("p0", &p0, None)?;
    let n = p0.len();
    let p1 = rows::<3>("p1", &p1, Some(n))?;
    let center = rows::<3>("center", &center, Some(n))?;
    let rotation = mats::<3, 3>("rotation", &rotation, n)?;
    let half_extents = rows::<3>("half_extents", &half_extents, Some(n))?;
    let res = run(py, "segment_cuboid", || {
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let cuboid = Cuboid::new(
                point(&center[i]),
                mat3(&rotation[i]),
                vec3(&half_extents[i]),
            )
            .map_err(|e| at_row(i, e))?;
            let (a, b) = (point(&p0[i]), point(&p1[i]));
            out.push(if exact {
                closest_points_segment_cuboid(&a, &b, &cuboid)
            } else {
                let bbox = cuboid_bounding_box(&cuboid.half_extents);
                closest_points_segment_cuboid_bounding(&a, &b, &cuboid, &bbox)
            });
        }
        Ok(ShapeBatch::from_results(out))
    })?;
    Ok(res.into_py(py))
}

/// The paper's cuboid bounding box: `(d_re, r_e, volume)` for each row of half extents.
#[pyfunction]
pub fn cuboid_bounding_box_batch<'py>(
    py: Python<'py>,
    half_extents: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Arr1<'py>, Arr1<'py>, Arr1<'py>)> {
    let he = rows::<3>("half_extents", &half_extents, None)?;
    if let Some((i, h)) = he
        .iter()
        .enumerate()
        .find(|(_, h)| h.iter().any(|&v| v < 0.0))
    {
        return Err(crate::errors::invalid(format!(
            "argument `half_extents` must be >= 0, got {h:?} at row {i}"
        )));
    }
    let res = run(py, "cuboid_bounding_box", || {
        Ok(he
            .iter()
            .map(|h| cuboid_bounding_box(&vec3(h)))
            .collect::<Vec<_>>())
    })?;
    Ok((
        PyArray1::from_vec(py, res.iter().map(|b| b.d_re).collect()),
        PyArray1::from_vec(py, res.iter().map(|b| b.r_e).collect()),
        PyArray1::from_vec(py, res.iter().map(|b| b.volume).collect()),
    ))
}

/// Registers the geometry functions on the native module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(point_segment_batch, m)?)?;
    m.add_function(wrap_pyfunction!(segment_segment_batch, m)?)?;
    m.add_function(wrap_pyfunction!(segment_rectangle_batch, m)?)?;
    m.add_function(wrap_pyfunction!(segment_cuboid_batch, m)?)?;
    m.add_function(wrap_pyfunction!(cuboid_bounding_box_batch, m)?)?;
    Ok(())
}
