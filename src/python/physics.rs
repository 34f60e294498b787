//! Bindings of the plant: dynamics, energy, linearisation and the one-shot simulation.

use numpy::{PyArray1, PyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use super::args::Arg;
use super::arrays::{matrix_out, rows4_out, vector, vector_out, ArrayArg};
use super::interrupt::interruptible;
use super::params::{params_or_default, PyKrangParams};
use crate::plant::dynamics::check_state;
use crate::plant::impulse::Impulse;
use crate::sim::integrate::{Stepper, DEFAULT_CONTROL_PERIOD, DEFAULT_MAX_SUBSTEP};
use crate::sim::simulate::{simulate_interruptible, SimulationSpec};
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

/// Time derivative of the state (eq. 19 with the friction torque of section 3.2.1).
///
/// Args:
///     state: ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s), shape (4,) or (1, 4), within
///         ``|phi| <= 1e5``, ``|phidot| <= 100``, ``|x| <= 1e6``, ``|xdot| <= 100``.
///     current: motor current ``u``, A, finite; applied as given (no saturation here).
///     force: external force ``F``, N, at the centre of mass along the body's normal, finite.
///     params: the plant; ``None`` for the defaults.
///
/// Returns:
///     ``[phidot, phiddot, xdot, xddot]`` (rad/s, rad/s^2, m/s, m/s^2), shape (4,).
///
/// The listing's ``m*I^2`` in ``del`` is read as ``m*l^2``. The friction torque is
/// ``tau_f = b xdot`` plus, when ``coulomb_kinetic`` or ``coulomb_static`` is non-zero, the
/// Coulomb term of eq. 23 (the wheel counts as stuck for ``|xdot| <= 1e-4`` m/s).
///
/// Raises:
///     ValueError: ``state`` of the wrong shape or beyond its limits, non-finite ``current``
///         or ``force``.
#[pyfunction]
#[pyo3(signature = (state, current, force=Arg::of(0.0), params=None))]
fn dynamics<'py>(
    py: Python<'py>,
    state: ArrayArg<'py>,
    current: Arg<f64>,
    force: Arg<f64>,
    params: Option<PyRef<'py, PyKrangParams>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let state = vector::<4>("state", &state)?;
    check_state("state", &state)?;
    let current = finite("current", current.get("current")?)?;
    let force = finite("force", force.get("force")?)?;
    let params = params_or_default(params.as_deref());
    Ok(vector_out(py, crate::plant::dynamics::derivative(&params, &state, current, force).to_vec()))
}

/// Total mechanical energy, J, of ``state = [phi, phidot, x, xdot]`` (shape (4,) or (1, 4)):
///
/// ``1/2 (M + m) xdot^2 + m l xdot phidot cos(phi) + 1/2 (m l^2 + I) phidot^2
/// + 1/2 I_w (xdot / r)^2 + 1/2 eta^2 I_m (xdot / r - phidot)^2 + m g l cos(phi)``.
///
/// Conserved by ``dynamics`` when ``b``, ``mu_k``, ``mu_s``, the current and the force are all 0.
///
/// Raises:
///     ValueError: ``state`` of the wrong shape, non-finite or beyond the state limits
///         (``|phi| <= 1e5`` rad, ``|phidot| <= 100`` rad/s, ``|x| <= 1e6`` m,
///         ``|xdot| <= 100`` m/s).
#[pyfunction]
#[pyo3(signature = (state, params=None))]
fn energy<'py>(state: ArrayArg<'py>, params: Option<PyRef<'py, PyKrangParams>>) -> PyResult<f64> {
    let state = vector::<4>("state", &state)?;
    check_state("state", &state)?;
    Ok(crate::plant::dynamics::energy(&params_or_default(params.as_deref()), &state))
}

/// The linearisation ``sdot = A s + B u`` of ``dynamics`` about the upright rest state
/// ``s = 0, u = 0, F = 0`` (section 3.3), ``u`` the motor current in A.
///
/// Returns:
///     ``(A, B)``: ``A`` of shape (4, 4) (entries in 1/s and 1/s^2), ``B`` of shape (4, 1)
///     (per A). With the report's ``A_ = m l^2 + I + eta^2 I_m``, ``B_ = m l - eta^2 I_m / r``,
///     ``C_ = m r l - eta^2 I_m``, ``D_ = (m + M) r + I_w / r + eta^2 I_m / r`` and
///     ``E = A_ D_ - B_ C_``::
///
///         A = [[0,               1, 0, 0],
///              [D_ m g l / E,    0, 0,  (B_ + D_) b / E],
///              [0,               0, 0, 1],
///              [-C_ m g l / E,   0, 0, -(A_ + C_) b / E]]
///         B = [[0], [-(B_ + D_) K_f / E], [0], [(A_ + C_) K_f / E]]
///
///     i.e. the section-3.3 matrix divided by ``E`` once (the report prints a second
///     ``1/(AD - BC)``). Coulomb friction is left out. ``lqr(*linearize(), np.eye(4), 1)``
///     gives the report's gain ``K = [-225.8715, -70.5301, -1.0000, -7.8310]``.
#[pyfunction]
#[pyo3(signature = (params=None))]
fn linearize<'py>(
    py: Python<'py>,
    params: Option<PyRef<'py, PyKrangParams>>,
) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>) {
    let model = crate::plant::linearize::linearize(&params_or_default(params.as_deref()));
    let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
    let b = DMatrix::from_fn(4, 1, |i, _| model.b_current[i]);
    (matrix_out(py, &a), matrix_out(py, &b))
}

/// A closed-loop trajectory over ``n`` control periods, returned by :func:`simulate` (not
/// constructible from Python).
#[pyclass(name = "Simulation", module = "krang_env._core", frozen)]
pub struct PySimulation {
    /// Times of the states, s: ``0, T_s, ..., n T_s``; shape (n + 1,).
    #[pyo3(get)]
    t: Py<PyArray1<f64>>,
    /// States ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s) at those times; shape
    /// (n + 1, 4).
    #[pyo3(get)]
    states: Py<PyArray2<f64>>,
    /// Applied (saturated) motor current held over each period, A; shape (n,).
    #[pyo3(get)]
    currents: Py<PyArray1<f64>>,
    /// Mean external force over each period, N; shape (n,). A period the impulse window
    /// covers only partly shows the covered fraction of the force.
    #[pyo3(get)]
    forces: Py<PyArray1<f64>>,
    /// Whether the state stopped being finite (in practice only without saturation); the
    /// arrays then end at the last finite state.
    #[pyo3(get)]
    diverged: bool,
}

#[pymethods]
impl PySimulation {
    fn __repr__(&self, py: Python<'_>) -> String {
        let n = self.currents.bind(py).len();
        format!("Simulation(steps={n}, diverged={})", if self.diverged { "True" } else { "False" })
    }

    /// Pickles as its arrays, rebuilt by ``_simulation_from_parts``.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let rebuild = py.import("krang_env._core")?.getattr("_simulation_from_parts")?;
        let parts = (&self.t, &self.states, &self.currents, &self.forces, self.diverged).into_pyobject(py)?;
        Ok((rebuild, parts))
    }
}

/// A :class:`Simulation` from the parts its ``__reduce__`` gives (for unpickling): ``t``
/// (n + 1,), ``states`` (n + 1, 4), ``currents`` and ``forces`` (n,), float64.
#[pyfunction]
fn _simulation_from_parts(
    py: Python<'_>,
    t: Py<PyArray1<f64>>,
    states: Py<PyArray2<f64>>,
    currents: Py<PyArray1<f64>>,
    forces: Py<PyArray1<f64>>,
    diverged: bool,
) -> PyResult<PySimulation> {
    let records = t.bind(py).len();
    let steps = records.saturating_sub(1);
    let fits = records >= 1
        && states.bind(py).shape() == [records, 4]
        && currents.bind(py).len() == steps
        && forces.bind(py).len() == steps;
    if !fits {
        return Err(PyValueError::new_err("the parts of a Simulation do not fit together (shapes differ)"));
    }
    Ok(PySimulation { t, states, currents, forces, diverged })
}

/// Gains given as (4,) or (1, 4).
pub fn gains_arg(gains: Option<ArrayArg<'_>>) -> PyResult<Option<[f64; 4]>> {
    gains.map(|g| vector::<4>("gains", &g)).transpose()
}

/// Simulates the report's closed loop (section 4): ``u = -K s`` on the true state,
/// computed at the start of each control period and held over it (zero-order hold), clipped
/// to ``[-max_current, max_current]``, integrated by fixed-step RK4.
///
/// Args:
///     initial_state: ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s), shape (4,) or (1, 4),
///         within ``|phi| <= 1e5``, ``|phidot| <= 100``, ``|x| <= 1e6``, ``|xdot| <= 100``.
///     duration: simulated time, s, finite and >= 0; rounded up to whole control periods
///         (``n = ceil(duration / control_period)``).
///     gains: ``K``, shape (4,) or (1, 4) (as returned by :func:`lqr`), finite; ``None``:
///         ``u = 0`` (the uncontrolled body of section 4.1).
///     control_period: ``T_s``, s, in (0, :data:`MAX_CONTROL_PERIOD`]; default
///         :data:`DEFAULT_CONTROL_PERIOD`.
///     max_current: current limit, A, finite and > 0; ``None``: no saturation; default
///         :data:`DEFAULT_MAX_CURRENT`.
///     impulse: ``(force_N, start_s, duration_s)``: a force at the centre of mass over
///         ``[start, start + duration)``, all finite, ``|force| <= 1e5`` N, duration >= 0.
///         Periods are split at the window's edges, so a window off the control grid is
///         applied exactly.
///     params: the plant; ``None`` for the defaults.
///     max_substep: longest RK4 substep, s, in (0, 0.01], at least
///         ``control_period / 1e6``. Each period (or piece of one) is split into equal
///         substeps no longer than this.
///
/// Returns:
///     The trajectory. The simulation never stops on a fall: the uncontrolled body swings
///     through full turns. It ends early only if the state stops being finite
///     (``diverged``).
///
/// Raises:
///     ValueError: an argument out of range or of the wrong shape (the message names it), or
///         ``impulse`` a tuple of the wrong length.
///     MemoryError: the trajectory's arrays could not be allocated.
///     KeyboardInterrupt: Ctrl-C during the call (it stops within milliseconds).
///     TypeError: an argument of the wrong type (e.g. ``impulse`` not a tuple of numbers,
///         ``params`` not a :class:`KrangParams`).
#[pyfunction]
#[pyo3(signature = (initial_state, duration, *, gains=None, control_period=Arg::of(DEFAULT_CONTROL_PERIOD), max_current=Some(Arg::of(50.0)), impulse=None, params=None, max_substep=Arg::of(DEFAULT_MAX_SUBSTEP)))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    initial_state: ArrayArg<'py>,
    duration: Arg<f64>,
    gains: Option<ArrayArg<'py>>,
    control_period: Arg<f64>,
    max_current: Option<Arg<f64>>,
    impulse: Option<Arg<(f64, f64, f64)>>,
    params: Option<PyRef<'py, PyKrangParams>>,
    max_substep: Arg<f64>,
) -> PyResult<PySimulation> {
    let initial_state = vector::<4>("initial_state", &initial_state)?;
    let duration = duration.get("duration")?;
    let (control_period, max_substep) = (control_period.get("control_period")?, max_substep.get("max_substep")?);
    let max_current = max_current.map(|m| m.get("max_current")).transpose()?;
    let impulse = impulse.map(|i| i.get("impulse")).transpose()?;
    let spec = SimulationSpec {
        params: params_or_default(params.as_deref()),
        stepper: Stepper::new(control_period, max_substep)?,
        max_current,
        gains: gains_arg(gains)?,
        impulse: impulse_from_tuple(impulse)?,
    };
    let periods = if duration.is_finite() { (duration / control_period).min(u64::MAX as f64) as u64 } else { 0 };
    let work = periods.saturating_mul(spec.stepper.substeps_per_period());
    let trajectory = interruptible(py, work, |stop| simulate_interruptible(&initial_state, duration, &spec, stop))?;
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
    m.add_function(wrap_pyfunction!(_simulation_from_parts, m)?)?;
    Ok(())
}
