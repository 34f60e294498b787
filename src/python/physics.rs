//! Bindings of the plant: dynamics, energy, linearisation and the one-shot simulation.

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::arrays::{matrix_out, rows4_out, vector, vector_out, ArrayArg};
use super::params::{params_or_default, PyKrangParams};
use crate::integrate::{Impulse, Stepper, DEFAULT_CONTROL_PERIOD, DEFAULT_MAX_SUBSTEP};
use crate::simulate::{simulate as simulate_core, SimulationSpec};
use nalgebra::DMatrix;

fn finite(name: &str, value: f64) -> PyResult<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(PyValueError::new_err(format!("{name} must be finite, got {value}")))
    }
}

/// `(force_N, start_s, duration_s)` → [`Impulse`].
pub fn impulse_from_tuple(value: Option<(f64, f64, f64)>) -> PyResult<Option<Impulse>> {
    value
        .map(|(force, start, duration)| {
            let impulse = Impulse { force, start, duration };
            impulse.validate().map(|_| impulse).map_err(PyErr::from)
        })
        .transpose()
}

#[pyfunction]
#[pyo3(signature = (state, current, force=0.0, params=None))]
fn dynamics<'py>(
    py: Python<'py>,
    state: ArrayArg<'py>,
    current: f64,
    force: f64,
    params: Option<PyRef<'py, PyKrangParams>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let state = vector::<4>("state", &state)?;
    let current = finite("current", current)?;
    let force = finite("force", force)?;
    let params = params_or_default(params.as_deref());
    Ok(vector_out(py, crate::dynamics::derivative(&params, &state, current, force).to_vec()))
}

#[pyfunction]
#[pyo3(signature = (state, params=None))]
fn energy<'py>(state: ArrayArg<'py>, params: Option<PyRef<'py, PyKrangParams>>) -> PyResult<f64> {
    let state = vector::<4>("state", &state)?;
    Ok(crate::dynamics::energy(&params_or_default(params.as_deref()), &state))
}

#[pyfunction]
#[pyo3(signature = (params=None))]
fn linearize<'py>(
    py: Python<'py>,
    params: Option<PyRef<'py, PyKrangParams>>,
) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
    let model = crate::linearize::linearize(&params_or_default(params.as_deref()));
    let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
    let b = DMatrix::from_fn(4, 1, |i, _| model.b_current[i]);
    (matrix_out(py, &a), matrix_out(py, &b))
}

/// A closed-loop trajectory (see `krang_env.simulate`).
#[pyclass(name = "Simulation", module = "krang_env._core", frozen)]
pub struct PySimulation {
    /// Times, s, shape (n + 1,).
    #[pyo3(get)]
    t: Py<PyArray1<f64>>,
    /// States `[phi, phidot, x, xdot]`, shape (n + 1, 4).
    #[pyo3(get)]
    states: Py<PyArray2<f64>>,
    /// Applied current per period, A, shape (n,).
    #[pyo3(get)]
    currents: Py<PyArray1<f64>>,
    /// Mean external force per period, N, shape (n,).
    #[pyo3(get)]
    forces: Py<PyArray1<f64>>,
    /// Whether the state stopped being finite (the arrays end before it did).
    #[pyo3(get)]
    diverged: bool,
}

#[pymethods]
impl PySimulation {
    fn __repr__(&self, py: Python<'_>) -> String {
        let n = self.currents.bind(py).len().unwrap_or(0);
        format!("Simulation(steps={n}, diverged={})", if self.diverged { "True" } else { "False" })
    }
}

/// Gains given as (4,) or (1, 4).
pub fn gains_arg(gains: Option<ArrayArg<'_>>) -> PyResult<Option<[f64; 4]>> {
    gains.map(|g| vector::<4>("gains", &g)).transpose()
}

#[pyfunction]
#[pyo3(signature = (initial_state, duration, *, gains=None, control_period=DEFAULT_CONTROL_PERIOD, max_current=Some(50.0), impulse=None, params=None, max_substep=DEFAULT_MAX_SUBSTEP))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    initial_state: ArrayArg<'py>,
    duration: f64,
    gains: Option<ArrayArg<'py>>,
    control_period: f64,
    max_current: Option<f64>,
    impulse: Option<(f64, f64, f64)>,
    params: Option<PyRef<'py, PyKrangParams>>,
    max_substep: f64,
) -> PyResult<PySimulation> {
    let initial_state = vector::<4>("initial_state", &initial_state)?;
    let spec = SimulationSpec {
        params: params_or_default(params.as_deref()),
        stepper: Stepper::new(control_period, max_substep)?,
        max_current,
        gains: gains_arg(gains)?,
        impulse: impulse_from_tuple(impulse)?,
    };
    let trajectory = py.detach(|| simulate_core(&initial_state, duration, &spec))?;
    let flat_states: Vec<f64> = trajectory.states.iter().flatten().copied().collect();
    Ok(PySimulation {
        t: vector_out(py, trajectory.times).unbind(),
        states: rows4_out(py, flat_states)?.unbind(),
        currents: vector_out(py, trajectory.currents).unbind(),
        forces: vector_out(py, trajectory.forces).unbind(),
        diverged: trajectory.diverged,
    })
}

/// Adds this file's classes and functions to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySimulation>()?;
    m.add_function(wrap_pyfunction!(dynamics, m)?)?;
    m.add_function(wrap_pyfunction!(energy, m)?)?;
    m.add_function(wrap_pyfunction!(linearize, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    Ok(())
}
