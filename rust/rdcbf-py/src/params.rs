//! `FilterParams`: every tunable of the filter, defaults from the core (defined there once).

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rdcbf::params::{FilterParams, ParamValue};

use crate::errors::{invalid, to_py};

/// The filter's parameters. Construct with keyword arguments (any subset; the rest keep the
/// core's defaults): `FilterParams(variant="rdcbf", gamma=5.0, ...)`. `validate()` checks the
/// RDCBF theorem's conditions; `Filter` calls it too.
#[pyclass(module = "safe_env._rdcbf", name = "FilterParams", from_py_object)]
#[derive(Clone)]
pub struct PyFilterParams {
    pub inner: FilterParams,
}

impl PyFilterParams {
    /// Sets `key` from a Python value of the parameter's kind (the names and kinds are the
    /// core's, `FilterParams::get`).
    fn set(&mut self, key: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let Some(current) = self.inner.get(key) else {
            return Err(invalid(format!(
                "unknown filter parameter `{key}`; known: {}",
                FilterParams::names().join(", ")
            )));
        };
        let name: String;
        let v =
            match current {
                ParamValue::Real(_) => ParamValue::Real(value.extract::<f64>().map_err(|_| {
                    invalid(format!("parameter `{key}` must be a number, got {value}"))
                })?),
                ParamValue::Bool(_) => ParamValue::Bool(value.extract::<bool>().map_err(|_| {
                    invalid(format!("parameter `{key}` must be a bool, got {value}"))
                })?),
                ParamValue::Name(_) => {
                    name = value.extract().map_err(|_| {
                        invalid(format!("parameter `{key}` must be a str, got {value}"))
                    })?;
                    ParamValue::Name(&name)
                }
            };
        self.inner.set(key, v).map_err(to_py)
    }
}

#[pymethods]
impl PyFilterParams {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut p = Self {
            inner: FilterParams::default(),
        };
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k
                    .extract()
                    .map_err(|_| PyTypeError::new_err("parameter names must be strings"))?;
                p.set(&key, &v)?;
            }
        }
        Ok(p)
    }

    /// The names of every parameter.
    #[staticmethod]
    fn field_names() -> Vec<&'static str> {
        FilterParams::names()
    }

    /// Checks domains and the RDCBF theorem's conditions; raises ParameterError or
    /// InvalidInputError naming the parameter.
    fn validate(&self) -> PyResult<()> {
        self.inner.validate().map_err(to_py)
    }

    /// The parameters as a dict (the keyword arguments that rebuild them).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for key in FilterParams::names() {
            match self.inner.get(key) {
                Some(ParamValue::Real(v)) => d.set_item(key, v)?,
                Some(ParamValue::Bool(v)) => d.set_item(key, v)?,
                Some(ParamValue::Name(v)) => d.set_item(key, v)?,
                None => {} // every listed name has a value
            }
        }
        Ok(d)
    }

    /// A copy with some parameters replaced: `params.replace(gamma=2.0)`.
    #[pyo3(signature = (**kwargs))]
    fn replace(&self, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut p = self.clone();
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k.extract()?;
                p.set(&key, &v)?;
            }
        }
        Ok(p)
    }

    /// `4 alpha - 2 mu - 2 gamma`.
    #[getter]
    fn chi_denominator(&self) -> f64 {
        self.inner.chi_denominator()
    }

    fn __getattr__(&self, py: Python<'_>, name: &str) -> PyResult<Py<PyAny>> {
        let d = self.to_dict(py)?;
        match d.get_item(name)? {
            Some(v) => Ok(v.unbind()),
            None => Err(pyo3::exceptions::PyAttributeError::new_err(format!(
                "FilterParams has no parameter `{name}`"
            ))),
        }
    }

    fn __setattr__(&mut self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        self.set(name, value)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        let py = slf.py();
        let state = slf.borrow().to_dict(py)?;
        Ok((slf.get_type().into_any(), PyTuple::empty(py), state))
    }

    fn __setstate__(&mut self, state: &Bound<'_, PyDict>) -> PyResult<()> {
        for (k, v) in state.iter() {
            let key: String = k.extract()?;
            self.set(&key, &v)?;
        }
        Ok(())
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let d = self.to_dict(py)?;
        let items: Vec<String> = d
            .iter()
            .map(|(k, v)| {
                format!(
                    "{}={}",
                    k,
                    v.repr().map(|r| r.to_string()).unwrap_or_default()
                )
            })
            .collect();
        Ok(format!("FilterParams({})", items.join(", ")))
    }
}
