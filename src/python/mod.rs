//! The binding layer: the only module that knows about Python. Each function converts its
//! arguments, calls the pure core and converts the result; core errors become Python
//! exceptions through the one mapping below.

use pyo3::create_exception;
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::runtime::error::KrangError;

mod args;
mod arrays;
mod batch;
mod control;
mod interrupt;
mod mpc;
mod params;
mod physics;
mod rollout;
mod task;

create_exception!(
    krang_env._core,
    NumericalError,
    PyValueError,
    "A numerical procedure of the core (a Riccati solve, a matrix inverse or exponential)\n\
     failed on the problem given. A ValueError: the problem posed was one the core cannot\n\
     solve."
);

/// The one mapping of core errors: a bad value (out of range, wrong shape) is a `ValueError`
/// naming the argument, a numerical failure a [`NumericalError`], a resource the core could
/// not get (threads) or a state an interrupted call left behind a `RuntimeError`, memory it
/// could not get a `MemoryError`, a call stopped by Ctrl-C a `KeyboardInterrupt`. Wrong types
/// never reach the core: the argument conversions raise `TypeError` first.
impl From<KrangError> for PyErr {
    fn from(err: KrangError) -> PyErr {
        match err {
            KrangError::InvalidArgument { .. } | KrangError::Shape { .. } => PyValueError::new_err(err.to_string()),
            KrangError::Numerical(_) => NumericalError::new_err(err.to_string()),
            KrangError::Resource(_) | KrangError::NeedsReset(_) => PyRuntimeError::new_err(err.to_string()),
            KrangError::OutOfMemory(_) => PyMemoryError::new_err(err.to_string()),
            KrangError::Interrupted => PyKeyboardInterrupt::new_err(err.to_string()),
        }
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NumericalError", m.py().get_type::<NumericalError>())?;
    m.add_class::<params::PyKrangParams>()?;
    physics::register(m)?;
    control::register(m)?;
    mpc::register(m)?;
    task::register(m)?;
    batch::register(m)?;
    rollout::register(m)?;
    // The crate's version is the package's one version: maturin takes it from Cargo.toml too.
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    m.add("DEFAULT_CONTROL_PERIOD", crate::sim::integrate::DEFAULT_CONTROL_PERIOD)?;
    m.add("DEFAULT_MAX_SUBSTEP", crate::sim::integrate::DEFAULT_MAX_SUBSTEP)?;
    m.add("DEFAULT_MAX_CURRENT", crate::plant::saturation::DEFAULT_MAX_CURRENT)?;
    m.add("DEFAULT_PHI_LIMIT", crate::env::config::DEFAULT_PHI_LIMIT)?;
    m.add("DEFAULT_INITIAL_TILT", crate::env::config::DEFAULT_INITIAL_TILT)?;
    m.add("MAX_NUM_ENVS", crate::env::config::MAX_NUM_ENVS)?;
    m.add("MAX_NUM_THREADS", crate::runtime::pool::MAX_NUM_THREADS)?;
    m.add("MAX_CONTROL_PERIOD", crate::sim::integrate::MAX_CONTROL_PERIOD)?;
    m.add("UNSATURATED_ACTION_LIMIT", crate::env::config::UNSATURATED_ACTION_LIMIT)?;
    m.add("MAX_ACTION_DELAY", crate::plant::actuation::MAX_ACTION_DELAY)?;
    m.add("ASSUMED_SUPPLY_VOLTAGE", crate::plant::actuation::ASSUMED_SUPPLY_VOLTAGE)?;
    m.add("DEFAULT_WINDING_RESISTANCE", crate::plant::actuation::DEFAULT_WINDING_RESISTANCE)?;
    m.add("ASSUMED_CURRENT_TIME_CONSTANT", crate::plant::actuation::ASSUMED_CURRENT_TIME_CONSTANT)?;
    m.add("MAX_BACKLASH", crate::sim::backlash::MAX_BACKLASH)?;
    Ok(())
}
