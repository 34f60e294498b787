//! The binding layer: the only module that knows about Python. Each function converts its
//! arguments, calls the pure core and converts the result; core errors become `ValueError`.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::error::KrangError;

mod args;
mod arrays;
mod control;
mod env;
mod params;
mod physics;
mod rollout;

/// Every core error is a bad argument or an unsolvable problem posed by the caller.
pub fn to_py_err(err: KrangError) -> PyErr {
    PyValueError::new_err(err.to_string())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<params::PyKrangParams>()?;
    physics::register(m)?;
    control::register(m)?;
    env::register(m)?;
    rollout::register(m)?;
    m.add("DEFAULT_CONTROL_PERIOD", crate::integrate::DEFAULT_CONTROL_PERIOD)?;
    m.add("DEFAULT_MAX_SUBSTEP", crate::integrate::DEFAULT_MAX_SUBSTEP)?;
    m.add("DEFAULT_MAX_CURRENT", crate::integrate::DEFAULT_MAX_CURRENT)?;
    m.add("DEFAULT_PHI_LIMIT", crate::env::config::DEFAULT_PHI_LIMIT)?;
    m.add("DEFAULT_INITIAL_TILT", crate::env::config::DEFAULT_INITIAL_TILT)?;
    Ok(())
}
