//! Binding of the batch rollout engine.

use nalgebra::Matrix2;
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::{PyAny, PyTuple};

use super::args::{count, seed_arg, Arg, Strict};
use super::arrays::{cube_out, finite_array, rows4, vector_out, ArrayArg, PyUntypedArrayMethods};
use super::interrupt::interruptible;
use super::params::PyKrangParams;
use super::physics::impulse_from_tuple;
use super::task::PyTaskConfig;
use crate::control::kalman::{DEFAULT_MEASUREMENT_NOISE, DEFAULT_PROCESS_NOISE};
use crate::env::rollout::{add_period_costs, rollout_interruptible, KalmanSettings, RolloutSpec};
use pyo3::exceptions::{PyTypeError, PyValueError};

/// Results of :func:`rollout` for ``N`` envs and ``R = steps / record_every`` records (not
/// constructible from Python).
#[pyclass(name = "RolloutResult", module = "krang_env._core", frozen)]
pub struct PyRolloutResult {
    /// True states at steps ``0, every, ..., steps``, (N, R + 1, 4).
    #[pyo3(get)]
    states: Py<PyArray3<f64>>,
    /// Measured states the controller saw at steps ``0, every, ...``, (N, R, 4).
    #[pyo3(get)]
    measured: Py<PyArray3<f64>>,
    /// The controller's input (the Kalman estimate of ``[phi, phidot]`` where enabled, the
    /// measurement otherwise), (N, R, 4).
    #[pyo3(get)]
    estimated: Py<PyArray3<f64>>,
    /// Applied currents at the recorded steps, A, (N, R) (0 once an env has fallen).
    #[pyo3(get)]
    currents: Py<PyArray2<f64>>,
    /// Whether each env fell (``|phi| > phi_limit``, ``|x| > x_limit``, or diverged physics:
    /// a state component not finite or beyond 1e30), (N,). A fallen env is held where it
    /// fell (a diverged one at its last state within bounds).
    #[pyo3(get)]
    fell: Py<PyArray1<bool>>,
    /// The step at which each env fell, or -1, (N,).
    #[pyo3(get)]
    fall_step: Py<PyArray1<i64>>,
    /// ``integral (s^T Q s + R u^2) dt`` per env until the end or the fall, with the config's
    /// reward weights, (N,); a diverged period adds nothing, so the cost is always finite.
    #[pyo3(get)]
    cost: Py<PyArray1<f64>>,
    /// Seconds between records: ``control_period * record_every``.
    #[pyo3(get)]
    record_period: f64,
}

#[pymethods]
impl PyRolloutResult {
    /// Times of the state records, s, (R + 1,).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let records = self.states.bind(py).shape()[1];
        Ok(vector_out(py, (0..records).map(|r| r as f64 * self.record_period).collect()))
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = self.states.bind(py).shape().to_vec();
        format!("RolloutResult(num_envs={}, records={})", shape[0], shape[1] - 1)
    }

    /// Pickles as its arrays, rebuilt by ``_rollout_result_from_parts``.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let rebuild = py.import("krang_env._core")?.getattr("_rollout_result_from_parts")?;
        let parts = (
            &self.states,
            &self.measured,
            &self.estimated,
            &self.currents,
            &self.fell,
            &self.fall_step,
            &self.cost,
            self.record_period,
        )
            .into_pyobject(py)?;
        Ok((rebuild, parts))
    }
}

/// A :class:`RolloutResult` from the parts its ``__reduce__`` gives (for unpickling).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn _rollout_result_from_parts(
    py: Python<'_>,
    states: Py<PyArray3<f64>>,
    measured: Py<PyArray3<f64>>,
    estimated: Py<PyArray3<f64>>,
    currents: Py<PyArray2<f64>>,
    fell: Py<PyArray1<bool>>,
    fall_step: Py<PyArray1<i64>>,
    cost: Py<PyArray1<f64>>,
    record_period: f64,
) -> PyResult<PyRolloutResult> {
    let shape = states.bind(py).shape().to_vec();
    let fits = shape.len() == 3 && shape[1] >= 1 && shape[2] == 4 && {
        let (n, r) = (shape[0], shape[1] - 1);
        measured.bind(py).shape() == [n, r, 4]
            && estimated.bind(py).shape() == [n, r, 4]
            && currents.bind(py).shape() == [n, r]
            && [fell.bind(py).len(), fall_step.bind(py).len(), cost.bind(py).len()] == [n, n, n]
    };
    if !(fits && record_period.is_finite() && record_period > 0.0) {
        return Err(pyo3::exceptions::PyValueError::new_err(
            "the parts of a RolloutResult do not fit together (shapes differ or record_period <= 0)",
        ));
    }
    Ok(PyRolloutResult { states, measured, estimated, currents, fell, fall_step, cost, record_period })
}

/// One `KrangParams` for all envs or a sequence of one per env.
fn params_list(params: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<crate::plant::params::KrangParams>> {
    let Some(params) = params else { return Ok(Vec::new()) };
    if let Ok(one) = params.cast::<PyKrangParams>() {
        return Ok(vec![one.get().inner]);
    }
    let many: Vec<PyKrangParams> = params.extract()?;
    Ok(many.into_iter().map(|p| p.inner).collect())
}

/// One `(force, start, duration)` for all envs, or a sequence of one (or None) per env.
fn impulse_list(impulse: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<Option<crate::plant::impulse::Impulse>>> {
    let Some(impulse) = impulse else { return Ok(Vec::new()) };
    if let Ok(one) = <(f64, f64, f64)>::parse(impulse) {
        return Ok(vec![impulse_from_tuple(Some(one))?]);
    }
    let not_kicks = || {
        PyTypeError::new_err(format!(
            "impulse must be (force_N, start_s, duration_s) or a sequence of one (or None) per env, got {impulse}"
        ))
    };
    let items: Vec<Bound<'_, PyAny>> = impulse.try_iter().and_then(|it| it.collect()).map_err(|_| not_kicks())?;
    items
        .iter()
        .enumerate()
        .map(|(i, item)| {
            if item.is_none() {
                return Ok(None);
            }
            let kick =
                <(f64, f64, f64)>::parse(item).map_err(|why| PyTypeError::new_err(format!("impulse[{i}] {why}")))?;
            impulse_from_tuple(Some(kick))
        })
        .collect()
}

/// Closed-loop rollouts of ``u = -K s_hat`` for N envs x ``steps`` control periods, in Rust.
///
/// Each env is stepped exactly as a :class:`Batch` env (saturation, noise, bias, kicks, falls
/// from ``config``), so a rollout and an env driven by the same gains agree.
///
/// Args:
///     gains: ``K``, shape (4,) for all envs or (N, 4), one per env.
///     initial_states: starting states, (4,) (N = 1) or (N, 4); this fixes N.
///     steps: control periods, >= 1.
///     config: the task.
///     params: true plant, one for all envs or one per env; ``None``: drawn from ``config``.
///     impulse: kick ``(force_N, start_s, duration_s)`` for all envs, or one (or ``None``) per
///         env; ``None``: drawn from ``config`` (no kick unless it has a ``kick``).
///     kalman: filter the measured ``[phi, phidot]`` with a :class:`KalmanFilter`
///         (``T_s = control_period``, ``Q = 1e-3 I``, ``R = I``) initialised at the first
///         measurement.
///     seed: env ``i``'s generator is seeded with ``seed + i``, an integer with
///         ``0 <= seed`` and ``seed + N - 1 < 2**64``; ``None``: 0.
///     record_every: keep every ``record_every``-th step (default 1); must divide ``steps``.
///     num_threads: threads, 1 to :data:`MAX_NUM_THREADS` (default 1); results do not depend on it.
///
/// Raises:
///     ValueError: an invalid argument (the message names it), e.g. more than
///         :data:`MAX_NUM_ENVS` envs or more than 50,000,000 steps.
///     MemoryError: the recorded arrays could not be allocated.
///     KeyboardInterrupt: Ctrl-C during the call (it stops within milliseconds).
#[pyfunction]
#[pyo3(signature = (gains, initial_states, steps, config, *, params=None, impulse=None, kalman=false, seed=None, record_every=Arg::of(1), num_threads=Arg::of(1)))]
#[allow(clippy::too_many_arguments)]
fn rollout<'py>(
    py: Python<'py>,
    gains: ArrayArg<'py>,
    initial_states: ArrayArg<'py>,
    steps: Arg<i64>,
    config: PyRef<'py, PyTaskConfig>,
    params: Option<&Bound<'py, PyAny>>,
    impulse: Option<&Bound<'py, PyAny>>,
    kalman: bool,
    seed: Option<&Bound<'py, PyAny>>,
    record_every: Arg<i64>,
    num_threads: Arg<i64>,
) -> PyResult<PyRolloutResult> {
    let steps = count("steps", steps)?;
    let record_every = count("record_every", record_every)?;
    let num_threads = count("num_threads", num_threads)?;
    let initial_states = rows4("initial_states", &initial_states)?;
    let seed = seed.map(|s| seed_arg("seed", s, initial_states.len())).transpose()?.unwrap_or(0);
    let spec = RolloutSpec {
        config: config.inner.clone(),
        gains: rows4("gains", &gains)?,
        initial_states,
        plant_params: params_list(params)?,
        impulses: impulse_list(impulse)?,
        steps,
        kalman: kalman.then(|| KalmanSettings {
            process_noise: Matrix2::identity() * DEFAULT_PROCESS_NOISE,
            measurement_noise: Matrix2::identity() * DEFAULT_MEASUREMENT_NOISE,
        }),
        seed,
        record_every,
    };
    let work = (spec.initial_states.len() as u64)
        .saturating_mul(steps as u64)
        .saturating_mul(spec.config.stepper.substeps_per_period());
    let result = interruptible(py, work, |stop| rollout_interruptible(&spec, num_threads, stop))?;
    let (n, r) = (result.num_envs, result.records);
    Ok(PyRolloutResult {
        states: cube_out(py, result.states, n, r + 1, 4)?.unbind(),
        measured: cube_out(py, result.measured, n, r, 4)?.unbind(),
        estimated: cube_out(py, result.estimated, n, r, 4)?.unbind(),
        currents: numpy::ndarray::Array2::from_shape_vec((n, r), result.currents)
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?
            .into_pyarray(py)
            .unbind(),
        fell: Array1::from_vec(result.fell).into_pyarray(py).unbind(),
        fall_step: Array1::from_vec(result.fall_step).into_pyarray(py).unbind(),
        cost: Array1::from_vec(result.cost).into_pyarray(py).unbind(),
        record_period: spec.config.stepper.control_period * record_every as f64,
    })
}

/// The episode costs of N envs after K more control periods: to each env's cost so far, the
/// ``T_s (s^T Q s + R u^2)`` of each of its counted periods, with ``config``'s reward weights,
/// added in time order as :func:`rollout` adds them, so that an episode costed chunk by chunk
/// has the cost a rollout of it reports, bit for bit.
///
/// Args:
///     config: the task (its control period and reward weights).
///     states: the true states at the periods' ends, (K, N, 4).
///     currents: the currents applied over the periods, A, (K, N).
///     counted: which periods cost, (K, N) bools: those during which the env's episode ran
///         and its physics did not diverge.
///     cost: the episodes' costs so far, (N,); ``None``: zeros.
///
/// Returns:
///     The costs, a new (N,) array.
///
/// Raises:
///     ValueError: arrays of shapes that do not fit together, or a value that is not finite.
#[pyfunction]
#[pyo3(signature = (config, states, currents, counted, cost=None))]
fn episode_cost<'py>(
    py: Python<'py>,
    config: PyRef<'py, PyTaskConfig>,
    states: ArrayArg<'py>,
    currents: ArrayArg<'py>,
    counted: ArrayArg<'py>,
    cost: Option<ArrayArg<'py>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (shape, states) = finite_array("states", &states)?;
    let [periods, n, 4] = shape[..] else {
        return Err(PyValueError::new_err(format!("states must have shape (K, N, 4), got {shape:?}")));
    };
    let (currents_shape, currents) = finite_array("currents", &currents)?;
    let (counted_shape, counted) = finite_array("counted", &counted)?;
    for (name, got) in [("currents", &currents_shape), ("counted", &counted_shape)] {
        if got[..] != [periods, n] {
            return Err(PyValueError::new_err(format!(
                "{name} must have shape (K, N) = ({periods}, {n}) as states, got {got:?}"
            )));
        }
    }
    let mut costs = match cost {
        None => vec![0.0; n],
        Some(cost) => {
            let (cost_shape, cost) = finite_array("cost", &cost)?;
            if cost_shape[..] != [n] {
                return Err(PyValueError::new_err(format!("cost must have shape (N,) = ({n},), got {cost_shape:?}")));
            }
            cost
        }
    };
    let states: Vec<[f64; 4]> = states.chunks_exact(4).map(|s| [s[0], s[1], s[2], s[3]]).collect();
    let counted: Vec<bool> = counted.iter().map(|&c| c != 0.0).collect();
    let config = config.inner.clone();
    py.detach(|| add_period_costs(&config, &mut costs, &states, &currents, &counted));
    Ok(vector_out(py, costs))
}

/// Adds this file's classes and functions to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRolloutResult>()?;
    m.add_function(wrap_pyfunction!(rollout, m)?)?;
    m.add_function(wrap_pyfunction!(episode_cost, m)?)?;
    m.add_function(wrap_pyfunction!(_rollout_result_from_parts, m)?)?;
    Ok(())
}
