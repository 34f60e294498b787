//! Bindings of the batch of envs behind the single env, the Gymnasium vector env and the SB3
//! VecEnv: one call steps, resets or snapshots all of them.

// Why one long file: most of it is the Python-facing doc comments of Batch, the one source of
// the stub's docstrings.

use std::mem::MaybeUninit;
use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use super::args::{count, type_name, Arg};
use super::arrays::{flat, rows4_out, vector_out, ArrayArg, PyUntypedArrayMethods};
use super::interrupt::interruptible;
use super::params::PyKrangParams;
use super::task::{reset_overrides, PyTaskConfig};
use crate::env::batch::{check_reset, AutoresetMode, Batch, EnvView, StepArrays, StepOutputs};
use crate::env::config::UNSATURATED_ACTION_LIMIT;
use crate::env::slot::StepInfo;
use crate::plant::dynamics::State;
use crate::sim::backlash::Contact;
fn autoreset_name(mode: AutoresetMode) -> &'static str {
    match mode {
        AutoresetMode::NextStep => "NextStep",
        AutoresetMode::SameStep => "SameStep",
        AutoresetMode::Disabled => "Disabled",
    }
}

fn autoreset_mode(name: &str) -> PyResult<AutoresetMode> {
    match name {
        "NextStep" => Ok(AutoresetMode::NextStep),
        "SameStep" => Ok(AutoresetMode::SameStep),
        "Disabled" => Ok(AutoresetMode::Disabled),
        _ => Err(PyValueError::new_err(format!(
            "autoreset must be 'NextStep', 'SameStep' or 'Disabled' (Gymnasium's AutoresetMode values), got {name:?}"
        ))),
    }
}

/// ``num_envs`` environments under one :class:`TaskConfig`, stepped by one call.
///
/// Env ``i``'s generator starts seeded with ``i`` (reseed with :meth:`seed`); results do not
/// depend on ``num_threads``. Call :meth:`reset` before the first :meth:`step`.
///
/// Args:
///     config: the shared task.
///     num_envs: number of envs, 1 to :data:`MAX_NUM_ENVS`.
///     autoreset: what happens to an env whose episode ended, by the names of Gymnasium's
///         ``AutoresetMode`` values: ``"NextStep"`` (the following step resets it and returns
///         its first observation, reward 0), ``"SameStep"`` (the ending step also resets it;
///         the ending observation and info come back in ``final``), ``"Disabled"`` (reset it
///         yourself with a mask).
///     num_threads: threads a step may use, 1 to :data:`MAX_NUM_THREADS` (default 1). A process
///         forked after a threaded step starts its own threads at its first step.
///
/// A batch runs one call at a time: a call made while another thread's call runs (a
/// :meth:`step` releases the GIL) raises ``RuntimeError``. A long :meth:`step` answers
/// Ctrl-C with ``KeyboardInterrupt``; it leaves the envs part-way through the step, so the
/// next :meth:`step` raises ``RuntimeError`` until every env is reset (or a snapshot restored).
///
/// Raises:
///     ValueError: an invalid argument (the message names it).
///     MemoryError: the envs could not be allocated.
#[pyclass(name = "Batch", module = "krang_env._core", frozen)]
pub struct PyBatch {
    /// Taken by every call: two threads' calls would otherwise meet in the envs (one stepping
    /// with the GIL released while the other resets), and the second is refused at once
    /// rather than blocked, so that a thread holding the GIL never waits for one that needs it.
    state: Mutex<BatchState>,
    /// What never changes, readable while another thread's call runs.
    num_envs: usize,
    num_threads: usize,
}

struct BatchState {
    inner: Batch,
    /// The arrays that `step(copy=False)` writes into and returns, made on its first call.
    buffers: Option<StepArraysPy>,
}

/// The refusal of a call made while another thread's call on the same batch runs.
const IN_USE: &str = "this Batch is in use by another thread; a Batch runs one call at a time, so give each \
                      thread its own Batch (or hold a lock around every call)";

/// Steps below this many RK4 substeps (over all envs) run on the calling thread: they end
/// within about a hundredth of a second, before Ctrl-C would be missed, and a helper thread
/// would cost more than a short step.
const STEP_INLINE_WORK: u64 = 1 << 20;

/// The NumPy arrays one step writes: `(obs, reward, terminated, truncated, (state, current,
/// force, time, diverged))`.
struct StepArraysPy {
    observation: Py<PyArray2<f32>>,
    reward: Py<PyArray1<f64>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    state: Py<PyArray2<f64>>,
    current: Py<PyArray1<f64>>,
    force: Py<PyArray1<f64>>,
    time: Py<PyArray1<f64>>,
    diverged: Py<PyArray1<bool>>,
}

/// The buffer of a contiguous NumPy array as possibly-uninitialised values.
///
/// # Safety
/// `array` must be C-contiguous and nothing else may access its buffer while the slice lives.
// The mutable slice is of the NumPy buffer, not of the Python object borrowed: its exclusivity
// is the caller's contract above, as for `PyArray::as_slice_mut`.
#[allow(clippy::mut_from_ref)]
unsafe fn uninit_slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    array: &'a Bound<'_, numpy::PyArray<T, D>>,
) -> &'a mut [MaybeUninit<T>] {
    // SAFETY: the caller guarantees contiguity and exclusive access; `MaybeUninit<T>` admits
    // any bytes, so an uninitialised buffer is fine.
    unsafe { std::slice::from_raw_parts_mut(array.data().cast::<MaybeUninit<T>>(), array.len()) }
}

impl StepArraysPy {
    /// Fresh, uninitialised arrays for `n` envs: the step writes every entry.
    fn empty(py: Python<'_>, n: usize) -> Self {
        // SAFETY: `PyArray::new` makes C-contiguous arrays whose (uninitialised) entries are
        // written by the step before anyone can read them.
        unsafe {
            StepArraysPy {
                observation: PyArray2::new(py, [n, 4], false).unbind(),
                reward: PyArray1::new(py, [n], false).unbind(),
                terminated: PyArray1::new(py, [n], false).unbind(),
                truncated: PyArray1::new(py, [n], false).unbind(),
                state: PyArray2::new(py, [n, 4], false).unbind(),
                current: PyArray1::new(py, [n], false).unbind(),
                force: PyArray1::new(py, [n], false).unbind(),
                time: PyArray1::new(py, [n], false).unbind(),
                diverged: PyArray1::new(py, [n], false).unbind(),
            }
        }
    }

    fn clone_ref(&self, py: Python<'_>) -> Self {
        StepArraysPy {
            observation: self.observation.clone_ref(py),
            reward: self.reward.clone_ref(py),
            terminated: self.terminated.clone_ref(py),
            truncated: self.truncated.clone_ref(py),
            state: self.state.clone_ref(py),
            current: self.current.clone_ref(py),
            force: self.force.clone_ref(py),
            time: self.time.clone_ref(py),
            diverged: self.diverged.clone_ref(py),
        }
    }
}

fn observation_f32(observations: impl Iterator<Item = State>) -> Vec<f32> {
    // The plant runs in float64; observations are float32 by the Gymnasium convention.
    observations.flat_map(|o| o.map(|v| v as f32)).collect()
}

/// `(mask, final_obs, final_info_arrays)` of a same-step autoreset.
type FinalArrays<'py> = (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray2<f32>>, InfoArrays<'py>);

type InfoArrays<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
);

fn info_arrays<'py>(py: Python<'py>, infos: &[StepInfo]) -> PyResult<InfoArrays<'py>> {
    Ok((
        rows4_out(py, infos.iter().flat_map(|i| i.state).collect())?,
        vector_out(py, infos.iter().map(|i| i.current).collect()),
        vector_out(py, infos.iter().map(|i| i.force).collect()),
        vector_out(py, infos.iter().map(|i| i.time).collect()),
        bool_out(py, infos.iter().map(|i| i.diverged).collect()),
    ))
}

fn info_dict<'py>(py: Python<'py>, info: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("state", vector_out(py, info.state.to_vec()))?;
    dict.set_item("current", info.current)?;
    dict.set_item("force", info.force)?;
    dict.set_item("time", info.time)?;
    dict.set_item("diverged", info.diverged)?;
    Ok(dict)
}

fn bool_out<'py>(py: Python<'py>, values: Vec<bool>) -> Bound<'py, PyArray1<bool>> {
    Array1::from_vec(values).into_pyarray(py)
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (config, num_envs, autoreset="NextStep", num_threads=Arg::of(1)))]
    fn new(
        config: PyRef<'_, PyTaskConfig>,
        num_envs: Arg<i64>,
        autoreset: &str,
        num_threads: Arg<i64>,
    ) -> PyResult<Self> {
        let (num_envs, num_threads) = (count("num_envs", num_envs)?, count("num_threads", num_threads)?);
        let batch = Batch::new(config.inner.clone(), num_envs, autoreset_mode(autoreset)?, num_threads)?;
        let (num_envs, num_threads) = (batch.num_envs(), batch.num_threads());
        Ok(PyBatch { state: Mutex::new(BatchState { inner: batch, buffers: None }), num_envs, num_threads })
    }

    /// Number of envs ``N``.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Threads a step may use.
    #[getter]
    fn num_threads(&self) -> usize {
        self.num_threads
    }

    /// The shared task.
    #[getter]
    fn config(&self) -> PyResult<PyTaskConfig> {
        Ok(PyTaskConfig { inner: self.lock()?.inner.config().clone() })
    }

    /// Reseeds env ``index``'s generator with ``seed`` for each ``(index, seed)`` pair (both
    /// >= 0); the next reset of that env draws from the new stream. Indices are checked
    /// before any env changes: ``ValueError`` naming ``seed`` for one out of range.
    fn seed(&self, seeds: Vec<(usize, u64)>) -> PyResult<()> {
        self.lock()?.inner.seed(&seeds).map_err(PyErr::from)
    }

    /// Reseeds env ``i`` (where ``mask`` is true; every env when ``None``) as
    /// ``KrangBalanceEnv.reset(seed=seeds[i])`` seeds its own: with the native seed that
    /// Gymnasium's ``np_random(seeds[i])`` draws (NumPy's ``SeedSequence`` and ``PCG64``,
    /// reproduced in Rust). ``seeds`` and ``mask`` hold one entry per env (``ValueError``
    /// naming them otherwise, before any change).
    #[pyo3(signature = (seeds, mask=None))]
    fn seed_gymnasium(
        &self,
        seeds: numpy::PyReadonlyArray1<'_, u64>,
        mask: Option<numpy::PyReadonlyArray1<'_, bool>>,
    ) -> PyResult<()> {
        let seeds = seeds.as_slice()?;
        let mask = match &mask {
            Some(m) => Some(m.as_slice()?),
            None => None,
        };
        self.lock()?.inner.seed_gymnasium(seeds, mask).map_err(PyErr::from)
    }

    /// Resets the envs where ``mask`` is true (all when ``None``; one entry per env).
    ///
    /// Args:
    ///     mask: which envs to reset.
    ///     initial_state: exact starting state(s): shape (4,) for all envs, or (N, 4), one per
    ///         env; ``None``: drawn from ``initial_state_range``.
    ///     impulse: ``(force_N, start_s, duration_s)`` kick, used only with
    ///         ``fix_impulse=True``.
    ///     fix_impulse: fix the kick to ``impulse`` (``None``: no kick) instead of drawing it.
    ///     params: exact true plant for the reset envs; ``None``: nominal times the drawn
    ///         randomisation factors.
    ///
    /// Returns:
    ///     ``(obs, info)`` for every env (the new ones where reset, the last ones elsewhere):
    ///     ``obs`` the measured states (N, 4) float32, ``info`` the ``_InfoArrays``.
    #[pyo3(signature = (mask=None, initial_state=None, impulse=None, fix_impulse=false, params=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        mask: Option<Vec<bool>>,
        initial_state: Option<&Bound<'py, PyAny>>,
        impulse: Option<&Bound<'py, PyAny>>,
        fix_impulse: bool,
        params: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, InfoArrays<'py>)> {
        let overrides = reset_overrides(initial_state, impulse, fix_impulse, params)?;
        let results = self.lock()?.inner.reset(mask.as_deref(), &overrides)?;
        let observations = observation_f32(results.iter().map(|(o, _)| *o));
        let infos: Vec<StepInfo> = results.iter().map(|(_, i)| *i).collect();
        Ok((rows4_out(py, observations)?, info_arrays(py, &infos)?))
    }

    /// Checks the arguments of :meth:`reset` for a batch of ``num_envs`` envs as it does,
    /// without a batch and without resetting anything (so that an env can refuse bad options
    /// before it reseeds).
    ///
    /// Raises:
    ///     ValueError: a value out of range or of the wrong shape (the message names it).
    ///     TypeError: an argument of the wrong type (the message names it).
    #[staticmethod]
    #[pyo3(signature = (num_envs, mask=None, initial_state=None, impulse=None, fix_impulse=false, params=None))]
    fn check_reset(
        num_envs: usize,
        mask: Option<Vec<bool>>,
        initial_state: Option<&Bound<'_, PyAny>>,
        impulse: Option<&Bound<'_, PyAny>>,
        fix_impulse: bool,
        params: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let overrides = reset_overrides(initial_state, impulse, fix_impulse, params)?;
        Ok(check_reset(num_envs, mask.as_deref(), &overrides)?)
    }

    /// Steps every env one control period under its commanded current.
    ///
    /// Args:
    ///     actions: commanded currents, A, shape (N,) or (N, 1), finite (saturated to
    ///         ``max_current`` inside).
    ///     copy: ``True``: new arrays. ``False``: the same arrays on every call, overwritten
    ///         by the next step (do not read them from another thread during a step).
    ///
    /// Returns:
    ///     ``(obs, rewards, terminated, truncated, info, final)``: ``obs`` (N, 4) float32,
    ///     ``rewards`` (N,), ``terminated`` and ``truncated`` (N,) bool, ``info`` the
    ///     ``_InfoArrays``, and ``final``: ``None`` unless an env was reset in this step
    ///     under ``"SameStep"`` autoreset, then ``(mask (N,), final_obs (N, 4) float32,
    ///     final_info)`` with the ending observation and info of those envs (zeros elsewhere).
    ///
    /// Raises:
    ///     ValueError: ``actions`` of the wrong shape or non-finite; no env moves then.
    ///     KeyboardInterrupt: Ctrl-C during a long step (many envs times many periods a
    ///         decision); the envs are left part-way, so reset them all before the next step.
    ///     RuntimeError: the last step was interrupted and the envs not reset since, or
    ///         another thread's call on this batch is running.
    #[pyo3(signature = (actions, copy=true))]
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>, copy: bool) -> PyResult<Bound<'py, PyTuple>> {
        let mut guard = self.lock()?;
        let state = &mut *guard;
        let n = state.inner.num_envs();
        let commands = commands(&state.inner, actions)?;
        let arrays = if copy {
            StepArraysPy::empty(py, n)
        } else {
            state.buffers.get_or_insert_with(|| StepArraysPy::empty(py, n)).clone_ref(py)
        };
        let b = (
            arrays.observation.bind(py),
            arrays.reward.bind(py),
            arrays.terminated.bind(py),
            arrays.truncated.bind(py),
            arrays.state.bind(py),
            arrays.current.bind(py),
            arrays.force.bind(py),
            arrays.time.bind(py),
            arrays.diverged.bind(py),
        );
        // SAFETY: the arrays are C-contiguous (made by `PyArray::new`) and nothing else reads
        // or writes them during the step: fresh ones are not shared yet, and the persistent
        // ones of `copy=False` are documented as overwritten by the step.
        let out = unsafe {
            StepOutputs::new((
                uninit_slice(b.0),
                uninit_slice(b.1),
                uninit_slice(b.2),
                uninit_slice(b.3),
                uninit_slice(b.4),
                uninit_slice(b.5),
                uninit_slice(b.6),
                uninit_slice(b.7),
                uninit_slice(b.8),
            ))
        };
        let inner = &mut state.inner;
        // A long step (many envs, many periods a decision) runs where Ctrl-C can stop it.
        let work = (n as u64)
            .saturating_mul(inner.config().action_repeat)
            .saturating_mul(inner.config().stepper.substeps_per_period());
        let work = if work < STEP_INLINE_WORK { 0 } else { work };
        let finals = interruptible(py, work, |stop| inner.step_interruptible(&commands, out, stop))?;
        let finals = if finals > 0 { Some(final_transitions(py, &state.inner)?) } else { None };
        let infos = (b.4, b.5, b.6, b.7, b.8);
        (b.0, b.1, b.2, b.3, infos, finals).into_pyobject(py)
    }

    /// Steps a batch of one like ``gymnasium.Env.step``: ``action`` is one finite current, A,
    /// shape (1,) (any array of one element, at most 2-D). Returns ``(obs (4,) float32,
    /// reward, terminated, truncated, info)`` with ``info = {"state": (4,) array, "current": A,
    /// "force": N, "time": s, "diverged": bool}``.
    ///
    /// Raises:
    ///     ValueError: the batch holds more than one env, or ``action`` is not one finite
    ///         number.
    fn step_single<'py>(&self, py: Python<'py>, action: ArrayArg<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let mut state = self.lock()?;
        if state.inner.num_envs() != 1 {
            return Err(PyValueError::new_err("step_single needs a batch of one env"));
        }
        let action = action.get("action")?;
        let shape = action.shape().to_vec();
        if shape.iter().product::<usize>() != 1 || shape.len() > 2 {
            return Err(PyValueError::new_err(format!(
                "action must be one current in A, shape (1,), got shape {shape:?}"
            )));
        }
        let mut command = flat("action", action)?;
        clip_to_action_space(&state.inner, &mut command);
        let mut out = StepArrays::zeros(1);
        state.inner.step(&command, out.outputs())?;
        let info = StepInfo {
            state: [out.state[0], out.state[1], out.state[2], out.state[3]],
            current: out.current[0],
            force: out.force[0],
            time: out.time[0],
            diverged: out.diverged[0],
        };
        let observation = Array1::from_vec(out.observation).into_pyarray(py);
        (observation, out.reward[0], out.terminated[0], out.truncated[0], info_dict(py, &info)?).into_pyobject(py)
    }

    /// Checks ``actions`` as :meth:`step` does (shape (N,) or (N, 1), numbers, finite)
    /// without stepping; returns them as float64 (N,).
    ///
    /// Raises:
    ///     ValueError: wrong shape, not numbers, or not finite.
    fn check_actions<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, commands(&self.lock()?.inner, actions)?))
    }

    /// True state ``[phi, phidot, x, xdot]`` of env ``index``, (4,). ``IndexError`` out of
    /// range.
    fn state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, env(&self.lock()?.inner, index)?.state().to_vec()))
    }

    /// True plant of env ``index``'s current episode. ``IndexError`` out of range.
    fn params(&self, index: usize) -> PyResult<PyKrangParams> {
        Ok(PyKrangParams { inner: *env(&self.lock()?.inner, index)?.params() })
    }

    /// Env ``index``'s kick ``(force_N, start_s, duration_s)``, or ``None``. ``IndexError``
    /// out of range.
    fn impulse(&self, index: usize) -> PyResult<Option<(f64, f64, f64)>> {
        Ok(env(&self.lock()?.inner, index)?.impulse().map(|k| (k.force, k.start, k.duration)))
    }

    /// Env ``index``'s noise std per component in its current episode, (4,): the task's
    /// ``noise_std``, or the one drawn from ``noise_std_range`` at its reset. ``IndexError``
    /// out of range.
    fn noise_std<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let state = self.lock()?;
        Ok(vector_out(py, env(&state.inner, index)?.noise_std(state.inner.config()).to_vec()))
    }

    /// Env ``index``'s bias on the measured phi in its current episode, rad: the task's
    /// ``phi_bias``, or the one drawn from ``phi_bias_range`` at its reset. ``IndexError``
    /// out of range.
    fn phi_bias(&self, index: usize) -> PyResult<f64> {
        let state = self.lock()?;
        Ok(env(&state.inner, index)?.phi_bias(state.inner.config()))
    }

    /// Env ``index``'s latency in its current episode, control periods: the task's
    /// ``action_delay``, or the one drawn from ``action_delay_range`` at its reset.
    /// ``IndexError`` out of range.
    fn action_delay(&self, index: usize) -> PyResult<f64> {
        let state = self.lock()?;
        Ok(env(&state.inner, index)?.action_delay(state.inner.config()))
    }

    /// Env ``index``'s bus voltage in its current episode, V: the task's
    /// ``supply_voltage``, or the one drawn from ``supply_voltage_range`` at its reset;
    /// ``None`` without a voltage limit. ``IndexError`` out of range.
    fn supply_voltage(&self, index: usize) -> PyResult<Option<f64>> {
        let state = self.lock()?;
        Ok(env(&state.inner, index)?.supply_voltage(state.inner.config()))
    }

    /// Env ``index``'s dead band in its current episode, rad: the task's ``backlash``, or
    /// the one drawn from ``backlash_range`` at its reset; 0 without backlash.
    /// ``IndexError`` out of range.
    fn backlash(&self, index: usize) -> PyResult<f64> {
        let state = self.lock()?;
        Ok(env(&state.inner, index)?.backlash(state.inner.config()))
    }

    /// Env ``index``'s gear ``(gap, rotor_rate, contact)``: the gap ``wheel - gear output``,
    /// rad at the wheel (within ``+-backlash / 2``), the rotor's speed relative to the body,
    /// rad/s at the wheel, and the wall the wheel rests on (-1 low, +1 high, 0 in the gap);
    /// ``(0, 0, 0)`` without backlash. ``IndexError`` out of range.
    fn gear(&self, index: usize) -> PyResult<(f64, f64, i8)> {
        let state = self.lock()?;
        let gear = *env(&state.inner, index)?.gear();
        let contact = match gear.contact {
            Contact::Free => 0,
            Contact::Low => -1,
            Contact::High => 1,
        };
        Ok((gear.gap, gear.rotor_rate, contact))
    }

    /// Env ``index``'s last info ``{"state", "current", "force", "time", "diverged"}``.
    /// ``IndexError`` out of range.
    fn last_info<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let state = self.lock()?;
        info_dict(py, &env(&state.inner, index)?.last(state.inner.config()).1)
    }

    /// A snapshot of every env (plant, state, clock, kick, measurement errors, random stream) as
    /// :meth:`set_state` on a batch of the same size and task puts it back, after which it
    /// continues bit-identically.
    ///
    /// Raises:
    ///     RuntimeError: an interrupted step left the envs part-way (reset them first).
    fn get_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        let state = self.lock()?;
        state.inner.check_whole()?;
        Ok(PyBytes::new(py, &state.inner.snapshot()))
    }

    /// Restores a snapshot of :meth:`get_state`.
    ///
    /// Raises:
    ///     ValueError: a corrupt or foreign snapshot, or one of a batch of another size;
    ///         nothing changes then.
    ///     TypeError: ``state`` is not bytes.
    fn set_state(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        let bytes = state.cast::<PyBytes>().map_err(|_| {
            PyTypeError::new_err(format!("state must be bytes from Batch.get_state(), got {}", type_name(state)))
        })?;
        Ok(self.lock()?.inner.restore(bytes.as_bytes())?)
    }

    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        let args = PyTuple::new(
            py,
            [Bound::new(py, self.config()?)?.into_any(), self.num_envs.into_pyobject(py)?.into_any()],
        )?;
        let kwargs = PyDict::new(py);
        kwargs.set_item("autoreset", autoreset_name(self.lock()?.inner.autoreset()))?;
        kwargs.set_item("num_threads", self.num_threads)?;
        Ok((args, kwargs))
    }

    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        self.get_state(py)
    }

    fn __setstate__(&self, state: &Bound<'_, PyAny>) -> PyResult<()> {
        self.set_state(state)
    }
}

impl PyBatch {
    /// The batch, for one call; [`IN_USE`] while another thread's call holds it.
    fn lock(&self) -> PyResult<MutexGuard<'_, BatchState>> {
        match self.state.try_lock() {
            Ok(state) => Ok(state),
            Err(TryLockError::WouldBlock) => Err(PyRuntimeError::new_err(IN_USE)),
            // Only a panic inside a call poisons the lock, and the core has none to give.
            Err(TryLockError::Poisoned(_)) => {
                Err(PyRuntimeError::new_err("this Batch is unusable: a call on it stopped inside the core"))
            }
        }
    }
}

/// The commanded currents of `actions`, one per env of `batch`: shape `(N,)` or `(N, 1)`,
/// numbers, finite (checked by the core).
fn commands(batch: &Batch, actions: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let n = batch.num_envs();
    let array: ArrayArg<'_> = actions.extract()?;
    let array = array.get("actions")?;
    let shape = array.shape().to_vec();
    if !(shape == [n] || shape == [n, 1]) {
        return Err(PyValueError::new_err(format!("actions must have shape ({n},) or ({n}, 1), got {shape:?}")));
    }
    let mut commands = flat("actions", array)?;
    batch.check_commands(&commands)?;
    clip_to_action_space(batch, &mut commands);
    Ok(commands)
}

/// Without saturation, clips commands to the action space's ±[`UNSATURATED_ACTION_LIMIT`]
/// (with it, saturation at `max_current`, the space's bound, already clips them).
fn clip_to_action_space(batch: &Batch, commands: &mut [f64]) {
    if batch.config().max_current.is_none() {
        let limit = UNSATURATED_ACTION_LIMIT;
        commands.iter_mut().for_each(|c| *c = c.clamp(-limit, limit));
    }
}

/// `(mask, final_obs, final_info_arrays)` of the envs whose episode the last step ended.
fn final_transitions<'py>(py: Python<'py>, batch: &Batch) -> PyResult<FinalArrays<'py>> {
    let finals: Vec<Option<(State, StepInfo)>> = batch.envs().map(|env| env.final_transition()).collect();
    let mask = bool_out(py, finals.iter().map(Option::is_some).collect());
    let observations = observation_f32(finals.iter().map(|f| f.map_or([0.0; 4], |(o, _)| o)));
    let infos: Vec<StepInfo> = finals.iter().map(|f| f.map_or_else(StepInfo::default, |(_, i)| i)).collect();
    Ok((mask, rows4_out(py, observations)?, info_arrays(py, &infos)?))
}

fn env(batch: &Batch, index: usize) -> PyResult<EnvView<'_>> {
    batch
        .env(index)
        .ok_or_else(|| PyIndexError::new_err(format!("env index must be in 0..{}, got {index}", batch.num_envs())))
}

/// Adds the batch to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatch>()?;
    Ok(())
}
