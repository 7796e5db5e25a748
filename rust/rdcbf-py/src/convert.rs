//! numpy <-> core conversions shared by every binding module. Inputs are copied into owned Rust
//! values while the GIL is held (so the computation can run without it).

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rdcbf::math::{Matrix3, Point3, Vector3, VectorN, NDOF};

use crate::errors::invalid;

fn shape_str(shape: &[usize]) -> String {
    let inner: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    if inner.len() == 1 {
        format!("({},)", inner[0])
    } else {
        format!("({})", inner.join(", "))
    }
}

/// Copies an `(n, k)` array into rows, checking the shape and finiteness; `name` is the
/// argument's name in messages.
pub fn rows<const K: usize>(
    name: &str,
    array: &PyReadonlyArray2<'_, f64>,
    n: Option<usize>,
) -> PyResult<Vec<[f64; K]>> {
    let shape = array.shape();
    if shape[1] != K || n.is_some_and(|n| n != shape[0]) {
        let expected = match n {
            Some(n) => format!("({n}, {K})"),
            None => format!("(N, {K})"),
        };
        return Err(invalid(format!(
            "argument `{name}` has shape {}, expected {expected}",
            shape_str(shape)
        )));
    }
    let view = array.as_array();
    let mut out = Vec::with_capacity(shape[0]);
    for (i, row) in view.outer_iter().enumerate() {
        let mut r = [0.0; K];
        for (k, v) in row.iter().enumerate() {
            if !v.is_finite() {
                return Err(invalid(format!(
                    "argument `{name}` must be finite, got {v} at index [{i}, {k}]"
                )));
            }
            r[k] = *v;
        }
        out.push(r);
    }
    Ok(out)
}

/// Copies an `(n, r, c)` array into matrices (row-major `[[f64; C]; R]`).
pub fn mats<const R: usize, const C: usize>(
    name: &str,
    array: &PyReadonlyArray3<'_, f64>,
    n: usize,
) -> PyResult<Vec<[[f64; C]; R]>> {
    let shape = array.shape();
    if shape != [n, R, C] {
        return Err(invalid(format!(
            "argument `{name}` has shape {}, expected ({n}, {R}, {C})",
            shape_str(shape)
        )));
    }
    let view = array.as_array();
    let mut out = Vec::with_capacity(n);
    for (i, m) in view.outer_iter().enumerate() {
        let mut r = [[0.0; C]; R];
        for ((a, b), v) in m.indexed_iter() {
            if !v.is_finite() {
                return Err(invalid(format!(
                    "argument `{name}` must be finite, got {v} at index [{i}, {a}, {b}]"
                )));
            }
            r[a][b] = *v;
        }
        out.push(r);
    }
    Ok(out)
}

/// Copies a 1-D array of length `n` (or any length when `n` is None), checking finiteness.
pub fn vector(
    name: &str,
    array: &PyReadonlyArray1<'_, f64>,
    n: Option<usize>,
) -> PyResult<Vec<f64>> {
    let shape = array.shape();
    if n.is_some_and(|n| n != shape[0]) {
        return Err(invalid(format!(
            "argument `{name}` has shape {}, expected ({},)",
            shape_str(shape),
            n.unwrap_or(0)
        )));
    }
    let view = array.as_array();
    let mut out = Vec::with_capacity(shape[0]);
    for (i, v) in view.iter().enumerate() {
        if !v.is_finite() {
            return Err(invalid(format!(
                "argument `{name}` must be finite, got {v} at index {i}"
            )));
        }
        out.push(*v);
    }
    Ok(out)
}

/// `[x, y, z]` as a point.
pub fn point(r: &[f64; 3]) -> Point3 {
    Point3::new(r[0], r[1], r[2])
}

/// `[x, y, z]` as a vector.
pub fn vec3(r: &[f64; 3]) -> Vector3 {
    Vector3::new(r[0], r[1], r[2])
}

/// A row-major 3x3 as a matrix.
pub fn mat3(m: &[[f64; 3]; 3]) -> Matrix3 {
    Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    )
}

/// A joint-space vector (length NDOF) from Python, checked for shape and finiteness.
pub fn q_vector(name: &str, array: &PyReadonlyArray1<'_, f64>) -> PyResult<VectorN> {
    let v = vector(name, array, Some(NDOF))?;
    Ok(VectorN::from_column_slice(&v))
}
