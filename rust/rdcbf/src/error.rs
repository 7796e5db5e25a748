//! The one error type of the core. The binding maps each variant to a named Python exception,
//! so callers can tell bad input from an infeasible problem.

use thiserror::Error;

/// Everything that can go wrong in the core.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RdcbfError {
    /// An input was NaN or infinite.
    #[error("argument `{name}` must be finite, got {value}")]
    NonFinite {
        /// The argument's name as the caller knows it.
        name: &'static str,
        /// The offending value, formatted.
        value: String,
    },
    /// An input had a value outside its domain (negative radius, non-orthonormal axes, ...).
    #[error("invalid argument `{name}`: {reason}")]
    InvalidArgument {
        /// The argument's name as the caller knows it.
        name: &'static str,
        /// What is wrong with it, including the value.
        reason: String,
    },
    /// An input had the wrong length or shape.
    #[error("argument `{name}` has shape {got}, expected {expected}")]
    Shape {
        /// The argument's name as the caller knows it.
        name: &'static str,
        /// The expected shape, e.g. `(8,)`.
        expected: String,
        /// The received shape.
        got: String,
    },
    /// Filter parameters that break the conditions of the RDCBF theorem.
    #[error("parameters break the RDCBF theorem: {0}")]
    Parameters(String),
    /// A kinematic model that cannot be built (bad parent index, unknown body, ...).
    #[error("invalid kinematic model: {0}")]
    Model(String),
    /// The QP has no solution (certified by the solver).
    #[error("the QP is infeasible: {0}")]
    Infeasible(String),
    /// The route planner found no route to the goal in the static map.
    #[error("no route: {0}")]
    NoRoute(String),
    /// A solver failed for a reason other than infeasibility.
    #[error("solver failure: {0}")]
    Solver(String),
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, RdcbfError>;

/// Returns `Err(NonFinite)` when `value` is NaN or infinite.
pub fn ensure_finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RdcbfError::NonFinite {
            name,
            value: value.to_string(),
        })
    }
}

/// Returns `Err(NonFinite)` when `value` is NaN or infinite, `Err(InvalidArgument)` naming it
/// when it is `<= 0`.
pub fn ensure_positive(name: &'static str, value: f64) -> Result<()> {
    ensure_finite(name, value)?;
    if value <= 0.0 {
        return Err(RdcbfError::InvalidArgument {
            name,
            reason: format!("must be > 0, got {value}"),
        });
    }
    Ok(())
}

/// Returns `Err(NonFinite)` naming the first non-finite entry of `values`.
pub fn ensure_all_finite<'a>(
    name: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<()> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(RdcbfError::NonFinite {
                name,
                value: format!("{v} at index {i}"),
            });
        }
    }
    Ok(())
}
