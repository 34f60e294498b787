//! Bindings of the environment core: the task config and the batch of envs behind the single
//! env, the Gymnasium vector env and the SB3 VecEnv.

use std::mem::MaybeUninit;
use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyMapping, PyTuple};

use super::args::{count, type_name, Arg, Strict};
use super::arrays::{flat, rows4, rows4_out, vector, vector_out, ArrayArg, PyUntypedArrayMethods};
use super::interrupt::interruptible;
use super::params::PyKrangParams;
use crate::env::batch::{check_reset, AutoresetMode, Batch, EnvView, StepArrays, StepOutputs};
use crate::env::config::{
    positive_count, EnvConfig, KickDistribution, ParamRange, RewardWeights, DEFAULT_ACTION_REPEAT,
    UNSATURATED_ACTION_LIMIT,
};
use crate::env::sensors::SensorModel;
use crate::env::slot::{ResetOverrides, StepInfo};
use crate::plant::actuation::Actuation;
use crate::plant::dynamics::State;
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::sim::backlash::{Backlash, Contact};
use crate::sim::integrate::Stepper;

/// The task shared by every env of a :class:`Batch` (immutable; keyword-only arguments).
///
/// The keywords are exactly the task arguments of ``krang_env.KrangBalanceEnv`` (plus
/// ``max_episode_steps``); :meth:`defaults` gives every default, and each argument reads back
/// as a property of the same name. Every value is checked here, once, for every front end.
///
/// Args:
///     params: nominal plant; ``None`` for the defaults.
///     control_period: ``T_s``, s, in (0, :data:`MAX_CONTROL_PERIOD`] (default
///         :data:`DEFAULT_CONTROL_PERIOD`).
///     max_substep: longest RK4 substep, s, in (0, 0.01], at least ``control_period / 1e6``
///         (default :data:`DEFAULT_MAX_SUBSTEP`).
///     max_current: current limit, A, > 0; ``None``: no saturation (default
///         :data:`DEFAULT_MAX_CURRENT`).
///     phi_limit: an episode terminates when ``|phi| > phi_limit``, rad, > 0 (default
///         :data:`DEFAULT_PHI_LIMIT`).
///     x_limit: an episode terminates when ``|x| > x_limit``, m, > 0; ``None``: never.
///     max_episode_steps: truncation after this many env steps (decisions, >= 1); ``None``:
///         never.
///     action_repeat: control periods each env step holds the commanded current for, an int
///         >= 1, with at most 1e6 RK4 substeps per env step in all. The step's reward is the
///         sum over those periods; termination is checked after every period and the step
///         stops at the first that terminates; kicks act as if the current were commanded
///         every period; the observation is measured (and its noise drawn) once, at the end
///         of the step.
///     initial_state_range: half-widths (4,) of the uniform starting state around 0 (rad,
///         rad/s, m, m/s), each in ``[0, limit]`` with the state limits ``(1e5, 100, 1e6,
///         100)``; ``None``: ``[DEFAULT_INITIAL_TILT, 0, 0, 0]``.
///     noise_std: standard deviations (4,) of Gaussian measurement noise per state component,
///         each in ``[0, limit]`` (the same limits); ``None``: zeros (section 4.9).
///     phi_bias: constant error added to the measured ``phi``, rad, in ``[-pi, pi]`` (section
///         4.8.4).
///     noise_std_range: per-episode noise std instead of ``noise_std``: shape (4, 2), a
///         ``(low, high)`` per component of ``[phi, phidot, x, xdot]`` (rad, rad/s, m, m/s),
///         ``0 <= low <= high <= limit`` (the state limits); each reset draws every
///         component's std uniformly from its range. ``None`` (default): ``noise_std`` applies.
///         Exclusive of a non-zero ``noise_std``.
///     phi_bias_range: per-episode bias on the measured ``phi`` instead of ``phi_bias``:
///         ``(low, high)`` rad, ``-pi <= low <= high <= pi``, drawn uniformly at each reset.
///         ``None`` (default): ``phi_bias`` applies. Exclusive of a non-zero ``phi_bias``.
///     kick_probability: chance of a kick per episode, in [0, 1]; 0 disables kicks.
///     kick_magnitude: uniform range ``(low, high)`` of the kick force magnitude, N,
///         ``0 <= low <= high <= 1e5``; the sign is drawn at random.
///     kick_start: uniform range ``(low, high)`` of the kick start time, s, ``0 <= low <= high``.
///     kick_duration: kick length, s, >= 0.
///     param_ranges: ``{field: (low, high)}``: the true value of a :class:`KrangParams` field
///         is the nominal one times a factor drawn uniformly from ``[low, high]`` each episode,
///         ``0 < low <= high``, the resulting values within the field's range (section 4.8).
///     reward_state_weights: diagonal of ``Q`` (4,), >= 0; ``None``: ones.
///     reward_current_weight: ``R``, per A^2, >= 0.
///     reward_cost_scale: cost at which the reward reaches 0, > 0; default ``R * (50 A)^2``
///         = 2500.
///     sensor_period: control periods per sensor sample, an int in ``[1, 1000]`` (default 1):
///         the state is sampled at the end of every ``sensor_period``-th period of an episode
///         (and at reset), and between samples the observation holds the last one (noise and
///         bias included).
///     sensor_encoder_cpr: wheel encoder counts per wheel revolution relative to the body, an
///         int in ``[1, 2**30]``, or ``None`` (default: x and xdot exact). The measured x is
///         ``r * (count * 2 pi / cpr + phi)``, the count floored from the wheel's angle
///         relative to the body ``x / r - phi``; xdot is ``r * (count difference * 2 pi / cpr
///         / sample period + phidot)``, with the nominal radius ``r``.
///     sensor_tilt_tau: time constant ``tau`` of the complementary filter, s, in ``[0, 1e4]``,
///         or ``None`` (default: phi and phidot exact); it switches the IMU on. phidot is the
///         gyro's reading ``phidot + b + n_g``; phi is the filter's ``a (phi_est + gyro T) +
///         (1 - a) phi_acc`` with ``a = tau / (tau + T)``, ``T`` the sample period, started at
///         reset from the accelerometer's tilt ``phi_acc = phi + n_a``.
///     sensor_gyro_noise: std of the gyro's white noise ``n_g`` per sample, rad/s, in
///         ``[0, 100]`` (default 0).
///     sensor_gyro_bias_walk: std of the gyro bias's random walk, rad/s per sqrt(s), in
///         ``[0, 100]`` (default 0): each sample adds a step of std ``walk * sqrt(T)``.
///     sensor_gyro_bias_range: ``(low, high)`` rad/s, ``-100 <= low <= high <= 100``: the
///         gyro's bias at reset, drawn uniformly; ``None`` (default): 0.
///     sensor_accel_noise: std of the accelerometer's tilt noise ``n_a`` per sample, rad, in
///         ``[0, pi]`` (default 0). The gyro and accelerometer keywords need
///         ``sensor_tilt_tau``.
///     action_delay: latency of the command, control periods, in ``[0, 250]``, integer or
///         fractional (a fraction splits the period: the older command holds until
///         ``fraction * control_period``); commands before the episode are 0. 0: none.
///     action_delay_range: per-episode latency ``(low, high)`` periods, ``0 <= low <= high
///         <= 250``, drawn uniformly at each reset; ``None``: ``action_delay`` applies.
///         Exclusive of a non-zero ``action_delay``.
///     current_time_constant: ``tau`` of the drive's current loop, s, in ``[0, 1]``: the
///         current follows the (delayed, saturated) command as a first-order lag. 0: at once.
///     supply_voltage: bus voltage ``V`` of the drive, V, in ``(0, 1e4]``: the current is
///         bounded by ``(+-V - k_e * omega_m) / winding_resistance`` at the motor speed
///         ``omega_m = gear_ratio * (xdot / r - phidot)``, ``k_e = torque_per_amp / (2 *
///         gear_ratio)``. ``None`` (default): no voltage limit.
///     supply_voltage_range: per-episode bus voltage ``(low, high)`` V, ``0 < low <= high <=
///         1e4``, drawn uniformly at each reset; ``None``: ``supply_voltage`` applies.
///         Exclusive of ``supply_voltage``.
///     winding_resistance: ``R_m`` of one motor, ohm, in ``(0, 100]``, read only under a
///         voltage limit (default :data:`DEFAULT_WINDING_RESISTANCE`, an assumption).
///     backlash: total width of the gear's dead band between motor and wheel, rad at the
///         wheel, in ``[0, 0.1]`` (:data:`MAX_BACKLASH`): the wheel turns that far against the
///         gear's output without contact; the rotor (``gear_ratio**2 * rotor_inertia``) is
///         driven alone in the gap and meets the wheel in a plastic impact. Each episode
///         starts in the middle of the gap. 0 (default): the rigid drive train.
///     backlash_range: per-episode width ``(low, high)`` rad, ``0 <= low <= high <= 0.1``,
///         drawn uniformly at each reset; ``None``: ``backlash`` applies. Exclusive of a
///         non-zero ``backlash``.
///
/// The per-period reward is ``1 - min((s^T Q s + R u^2) / cost_scale, 1)``, in [0, 1].
///
/// Raises:
///     ValueError: an invalid value (the message names the argument and its valid range).
///     TypeError: an argument of the wrong type, or an unknown keyword (the message names it).
#[pyclass(name = "TaskConfig", module = "krang_env._core", frozen)]
#[derive(Clone)]
pub struct PyTaskConfig {
    /// The core config.
    pub inner: EnvConfig,
}

/// Defaults of the task, for the constructor's signature: one source, the core's.
fn defaults() -> EnvConfig {
    EnvConfig::default()
}

/// `noise_std_range`: shape (4, 2), a `(low, high)` per state component; `None` when `None`.
/// The values are checked by the core.
fn std_ranges(value: Option<&Bound<'_, PyAny>>) -> PyResult<Option<[(f64, f64); 4]>> {
    let Some(value) = value.filter(|v| !v.is_none()) else { return Ok(None) };
    let array: ArrayArg<'_> = value.extract()?;
    let array = array.get("noise_std_range")?;
    let shape = array.shape().to_vec();
    if shape != [4, 2] {
        return Err(PyValueError::new_err(format!(
            "noise_std_range must have shape (4, 2), a (low, high) per component of [phi, phidot, x, xdot], \
             got {shape:?}"
        )));
    }
    let v = flat("noise_std_range", array)?;
    Ok(Some([(v[0], v[1]), (v[2], v[3]), (v[4], v[5]), (v[6], v[7])]))
}

/// The kick distribution of `config`; a config without kicks reads as probability 0.
fn kick_of(config: &EnvConfig) -> KickDistribution {
    config.kick.unwrap_or(KickDistribution { probability: 0.0, ..KickDistribution::default() })
}

/// `param_ranges`: a mapping from [`KrangParams`](crate::plant::params::KrangParams) field names to
/// `(low, high)` factors. Field names and ranges are checked by the core.
fn param_ranges_from(ranges: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<ParamRange>> {
    let Some(ranges) = ranges.filter(|r| !r.is_none()) else { return Ok(Vec::new()) };
    let mapping = ranges.cast::<PyMapping>().map_err(|_| {
        PyTypeError::new_err(format!(
            "param_ranges must map KrangParams field names to (low, high) factors, got {}",
            type_name(ranges)
        ))
    })?;
    let mut out = Vec::new();
    for item in mapping.items()?.iter() {
        let (field, bounds): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
        let field: String = field.extract().map_err(|_| {
            PyTypeError::new_err(format!("param_ranges keys must be KrangParams field names, got {field}"))
        })?;
        let (low, high) = <(f64, f64)>::parse(&bounds)
            .map_err(|why| PyTypeError::new_err(format!("param_ranges[{field:?}] {why}")))?;
        out.push(ParamRange { field, low, high });
    }
    Ok(out)
}

/// A 4-vector argument (one value per component of `[phi, phidot, x, xdot]`), `default`
/// when `None`.
fn four(name: &str, value: Option<&Bound<'_, PyAny>>, default: [f64; 4]) -> PyResult<[f64; 4]> {
    let Some(value) = value.filter(|v| !v.is_none()) else { return Ok(default) };
    let array: ArrayArg<'_> = value.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name} must hold 4 numbers, one per component of [phi, phidot, x, xdot], got {}",
            type_name(value)
        ))
    })?;
    vector::<4>(name, &array)
}

/// A `params` argument: a `KrangParams`, or `None`.
fn params_arg(value: Option<&Bound<'_, PyAny>>) -> PyResult<Option<KrangParams>> {
    match value.filter(|v| !v.is_none()) {
        None => Ok(None),
        Some(value) => value.cast::<PyKrangParams>().map(|p| Some(p.get().inner)).map_err(|_| {
            PyTypeError::new_err(format!("params must be a KrangParams or None, got {}", type_name(value)))
        }),
    }
}

/// The overrides of a reset (one for all envs, or one per row of `initial_state`); their
/// values are checked by the core.
fn reset_overrides(
    initial_state: Option<&Bound<'_, PyAny>>,
    impulse: Option<&Bound<'_, PyAny>>,
    fix_impulse: bool,
    params: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<ResetOverrides>> {
    let states = match initial_state.filter(|v| !v.is_none()) {
        None => None,
        Some(value) => {
            let array: ArrayArg<'_> = value.extract().map_err(|_| {
                PyTypeError::new_err(format!("initial_state must be numbers [phi, phidot, x, xdot], got {value}"))
            })?;
            Some(rows4("initial_state", &array)?)
        }
    };
    let impulse = match impulse.filter(|v| !v.is_none()) {
        None => None,
        Some(value) => {
            let (force, start, duration) = <(f64, f64, f64)>::parse(value)
                .map_err(|why| PyTypeError::new_err(format!("impulse {why} or None")))?;
            Some(Impulse { force, start, duration })
        }
    };
    let base =
        ResetOverrides { initial_state: None, impulse: fix_impulse.then_some(impulse), params: params_arg(params)? };
    Ok(match states {
        None => vec![base],
        Some(rows) => rows.into_iter().map(|s| ResetOverrides { initial_state: Some(s), ..base }).collect(),
    })
}

/// The names of the task arguments, in the constructor's order.
const ARGUMENTS: [&str; 36] = [
    "params",
    "control_period",
    "max_substep",
    "max_current",
    "phi_limit",
    "x_limit",
    "max_episode_steps",
    "action_repeat",
    "initial_state_range",
    "noise_std",
    "phi_bias",
    "noise_std_range",
    "phi_bias_range",
    "kick_probability",
    "kick_magnitude",
    "kick_start",
    "kick_duration",
    "param_ranges",
    "reward_state_weights",
    "reward_current_weight",
    "reward_cost_scale",
    "sensor_period",
    "sensor_encoder_cpr",
    "sensor_tilt_tau",
    "sensor_gyro_noise",
    "sensor_gyro_bias_walk",
    "sensor_gyro_bias_range",
    "sensor_accel_noise",
    "action_delay",
    "action_delay_range",
    "current_time_constant",
    "supply_voltage",
    "supply_voltage_range",
    "winding_resistance",
    "backlash",
    "backlash_range",
];

#[pymethods]
impl PyTaskConfig {
    #[new]
    #[pyo3(signature = (
        *,
        params=None,
        control_period=Arg::of(defaults().stepper.control_period),
        max_substep=Arg::of(defaults().stepper.max_substep),
        max_current=defaults().max_current.map(Arg::of),
        phi_limit=Arg::of(defaults().phi_limit),
        x_limit=None,
        max_episode_steps=None,
        action_repeat=Arg::of(DEFAULT_ACTION_REPEAT as i64),
        initial_state_range=None,
        noise_std=None,
        phi_bias=Arg::of(defaults().phi_bias),
        noise_std_range=None,
        phi_bias_range=None,
        kick_probability=Arg::of(kick_of(&defaults()).probability),
        kick_magnitude=Arg::of(kick_of(&defaults()).magnitude),
        kick_start=Arg::of(kick_of(&defaults()).start),
        kick_duration=Arg::of(kick_of(&defaults()).duration),
        param_ranges=None,
        reward_state_weights=None,
        reward_current_weight=Arg::of(defaults().reward.current_weight),
        reward_cost_scale=Arg::of(defaults().reward.cost_scale),
        sensor_period=Arg::of(defaults().sensor.period as i64),
        sensor_encoder_cpr=None,
        sensor_tilt_tau=None,
        sensor_gyro_noise=Arg::of(defaults().sensor.gyro_noise),
        sensor_gyro_bias_walk=Arg::of(defaults().sensor.gyro_bias_walk),
        sensor_gyro_bias_range=None,
        sensor_accel_noise=Arg::of(defaults().sensor.accel_noise),
        action_delay=Arg::of(defaults().actuation.delay),
        action_delay_range=None,
        current_time_constant=Arg::of(defaults().actuation.time_constant),
        supply_voltage=None,
        supply_voltage_range=None,
        winding_resistance=Arg::of(defaults().actuation.winding_resistance),
        backlash=Arg::of(defaults().backlash.width),
        backlash_range=None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        params: Option<&Bound<'_, PyAny>>,
        control_period: Arg<f64>,
        max_substep: Arg<f64>,
        max_current: Option<Arg<f64>>,
        phi_limit: Arg<f64>,
        x_limit: Option<Arg<f64>>,
        max_episode_steps: Option<Arg<i64>>,
        action_repeat: Arg<i64>,
        initial_state_range: Option<&Bound<'_, PyAny>>,
        noise_std: Option<&Bound<'_, PyAny>>,
        phi_bias: Arg<f64>,
        noise_std_range: Option<&Bound<'_, PyAny>>,
        phi_bias_range: Option<Arg<(f64, f64)>>,
        kick_probability: Arg<f64>,
        kick_magnitude: Arg<(f64, f64)>,
        kick_start: Arg<(f64, f64)>,
        kick_duration: Arg<f64>,
        param_ranges: Option<&Bound<'_, PyAny>>,
        reward_state_weights: Option<&Bound<'_, PyAny>>,
        reward_current_weight: Arg<f64>,
        reward_cost_scale: Arg<f64>,
        sensor_period: Arg<i64>,
        sensor_encoder_cpr: Option<Arg<i64>>,
        sensor_tilt_tau: Option<Arg<f64>>,
        sensor_gyro_noise: Arg<f64>,
        sensor_gyro_bias_walk: Arg<f64>,
        sensor_gyro_bias_range: Option<Arg<(f64, f64)>>,
        sensor_accel_noise: Arg<f64>,
        action_delay: Arg<f64>,
        action_delay_range: Option<Arg<(f64, f64)>>,
        current_time_constant: Arg<f64>,
        supply_voltage: Option<Arg<f64>>,
        supply_voltage_range: Option<Arg<(f64, f64)>>,
        winding_resistance: Arg<f64>,
        backlash: Arg<f64>,
        backlash_range: Option<Arg<(f64, f64)>>,
    ) -> PyResult<Self> {
        let base = defaults();
        let max_episode_steps = max_episode_steps.map(|c| c.get("max_episode_steps")).transpose()?;
        let config = EnvConfig {
            params: params_arg(params)?.unwrap_or_default(),
            stepper: Stepper {
                control_period: control_period.get("control_period")?,
                max_substep: max_substep.get("max_substep")?,
            },
            max_current: max_current.map(|r| r.get("max_current")).transpose()?,
            phi_limit: phi_limit.get("phi_limit")?,
            x_limit: x_limit.map(|r| r.get("x_limit")).transpose()?,
            max_episode_steps: max_episode_steps.map(|c| positive_count("max_episode_steps", c)).transpose()?,
            action_repeat: positive_count("action_repeat", action_repeat.get("action_repeat")?)?,
            initial_state_range: four("initial_state_range", initial_state_range, base.initial_state_range)?,
            noise_std: four("noise_std", noise_std, base.noise_std)?,
            phi_bias: phi_bias.get("phi_bias")?,
            noise_std_range: std_ranges(noise_std_range)?,
            phi_bias_range: phi_bias_range.map(|r| r.get("phi_bias_range")).transpose()?,
            // The kick is always kept, even at probability 0, so that its draws (and so every
            // later draw of an episode) do not depend on the probability.
            kick: Some(KickDistribution {
                probability: kick_probability.get("kick_probability")?,
                magnitude: kick_magnitude.get("kick_magnitude")?,
                start: kick_start.get("kick_start")?,
                duration: kick_duration.get("kick_duration")?,
                random_sign: true,
            }),
            param_ranges: param_ranges_from(param_ranges)?,
            reward: RewardWeights {
                state_weights: four("reward_state_weights", reward_state_weights, base.reward.state_weights)?,
                current_weight: reward_current_weight.get("reward_current_weight")?,
                cost_scale: reward_cost_scale.get("reward_cost_scale")?,
            },
            sensor: SensorModel {
                period: positive_count("sensor_period", sensor_period.get("sensor_period")?)?,
                encoder_cpr: match sensor_encoder_cpr {
                    Some(cpr) => Some(positive_count("sensor_encoder_cpr", cpr.get("sensor_encoder_cpr")?)?),
                    None => None,
                },
                tilt_tau: sensor_tilt_tau.map(|t| t.get("sensor_tilt_tau")).transpose()?,
                gyro_noise: sensor_gyro_noise.get("sensor_gyro_noise")?,
                gyro_bias_walk: sensor_gyro_bias_walk.get("sensor_gyro_bias_walk")?,
                gyro_bias_range: sensor_gyro_bias_range.map(|r| r.get("sensor_gyro_bias_range")).transpose()?,
                accel_noise: sensor_accel_noise.get("sensor_accel_noise")?,
            },
            actuation: Actuation {
                delay: action_delay.get("action_delay")?,
                delay_range: action_delay_range.map(|r| r.get("action_delay_range")).transpose()?,
                time_constant: current_time_constant.get("current_time_constant")?,
                supply_voltage: supply_voltage.map(|v| v.get("supply_voltage")).transpose()?,
                supply_voltage_range: supply_voltage_range.map(|r| r.get("supply_voltage_range")).transpose()?,
                winding_resistance: winding_resistance.get("winding_resistance")?,
            },
            backlash: Backlash {
                width: backlash.get("backlash")?,
                width_range: backlash_range.map(|r| r.get("backlash_range")).transpose()?,
            },
        };
        config.validate()?;
        Ok(PyTaskConfig { inner: config })
    }

    /// The names of the task arguments (the constructor's keywords), in order.
    #[staticmethod]
    fn argument_names() -> Vec<&'static str> {
        ARGUMENTS.to_vec()
    }

    /// The default of every task argument, as a dict keyed by the argument names.
    #[staticmethod]
    fn defaults<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        Bound::new(py, PyTaskConfig { inner: defaults() })?
            .call_method0("to_dict")?
            .cast_into::<PyDict>()
            .map_err(PyErr::from)
    }

    /// Every task argument of this config, as a dict keyed by the argument names: passed
    /// back as keywords, it builds an equal config.
    fn to_dict<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(slf.py());
        for name in ARGUMENTS {
            dict.set_item(name, slf.getattr(name)?)?;
        }
        Ok(dict)
    }

    fn __getnewargs_ex__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        Ok((PyTuple::empty(slf.py()), Self::to_dict(slf)?))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<Self>().is_ok_and(|o| o.get().inner == self.inner)
    }

    fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
        let dict = Self::to_dict(slf)?;
        let mut parts = Vec::new();
        for (key, value) in dict.iter() {
            parts.push(format!("{key}={}", value.repr()?));
        }
        Ok(format!("TaskConfig({})", parts.join(", ")))
    }

    /// The nominal plant.
    #[getter]
    fn params(&self) -> PyKrangParams {
        PyKrangParams { inner: self.inner.params }
    }

    /// Control period ``T_s``, s.
    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.stepper.control_period
    }

    /// Longest RK4 substep, s.
    #[getter]
    fn max_substep(&self) -> f64 {
        self.inner.stepper.max_substep
    }

    /// Current limit, A, or ``None``.
    #[getter]
    fn max_current(&self) -> Option<f64> {
        self.inner.max_current
    }

    /// Termination tilt, rad.
    #[getter]
    fn phi_limit(&self) -> f64 {
        self.inner.phi_limit
    }

    /// Termination distance, m, or ``None``.
    #[getter]
    fn x_limit(&self) -> Option<f64> {
        self.inner.x_limit
    }

    /// Truncation step count (env steps), or ``None``.
    #[getter]
    fn max_episode_steps(&self) -> Option<u64> {
        self.inner.max_episode_steps
    }

    /// Control periods each env step holds the commanded current for.
    #[getter]
    fn action_repeat(&self) -> u64 {
        self.inner.action_repeat
    }

    /// Half-widths of the uniform starting state ``[phi, phidot, x, xdot]``.
    #[getter]
    fn initial_state_range(&self) -> [f64; 4] {
        self.inner.initial_state_range
    }

    /// Standard deviations of the measurement noise per state component.
    #[getter]
    fn noise_std(&self) -> [f64; 4] {
        self.inner.noise_std
    }

    /// Constant error added to the measured phi, rad.
    #[getter]
    fn phi_bias(&self) -> f64 {
        self.inner.phi_bias
    }

    /// Per-episode ranges ``(low, high)`` of the noise std per state component, or ``None``.
    #[getter]
    fn noise_std_range(&self) -> Option<[(f64, f64); 4]> {
        self.inner.noise_std_range
    }

    /// Per-episode range ``(low, high)`` of the bias on phi, rad, or ``None``.
    #[getter]
    fn phi_bias_range(&self) -> Option<(f64, f64)> {
        self.inner.phi_bias_range
    }

    /// Chance of a kick per episode.
    #[getter]
    fn kick_probability(&self) -> f64 {
        kick_of(&self.inner).probability
    }

    /// Range of the kick force magnitude, N.
    #[getter]
    fn kick_magnitude(&self) -> (f64, f64) {
        kick_of(&self.inner).magnitude
    }

    /// Range of the kick start time, s.
    #[getter]
    fn kick_start(&self) -> (f64, f64) {
        kick_of(&self.inner).start
    }

    /// Kick duration, s.
    #[getter]
    fn kick_duration(&self) -> f64 {
        kick_of(&self.inner).duration
    }

    /// ``{field: (low, high)}`` factors on the true plant per episode.
    #[getter]
    fn param_ranges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for range in &self.inner.param_ranges {
            dict.set_item(&range.field, (range.low, range.high))?;
        }
        Ok(dict)
    }

    /// Latency of the command, control periods.
    #[getter]
    fn action_delay(&self) -> f64 {
        self.inner.actuation.delay
    }

    /// Per-episode range ``(low, high)`` of the latency, control periods, or ``None``.
    #[getter]
    fn action_delay_range(&self) -> Option<(f64, f64)> {
        self.inner.actuation.delay_range
    }

    /// Time constant of the current loop, s (0: none).
    #[getter]
    fn current_time_constant(&self) -> f64 {
        self.inner.actuation.time_constant
    }

    /// Bus voltage, V, or ``None`` (no voltage limit).
    #[getter]
    fn supply_voltage(&self) -> Option<f64> {
        self.inner.actuation.supply_voltage
    }

    /// Per-episode range ``(low, high)`` of the bus voltage, V, or ``None``.
    #[getter]
    fn supply_voltage_range(&self) -> Option<(f64, f64)> {
        self.inner.actuation.supply_voltage_range
    }

    /// Winding resistance of one motor, ohm.
    #[getter]
    fn winding_resistance(&self) -> f64 {
        self.inner.actuation.winding_resistance
    }

    /// Width of the gear's dead band, rad at the wheel (0: none).
    #[getter]
    fn backlash(&self) -> f64 {
        self.inner.backlash.width
    }

    /// Per-episode range ``(low, high)`` of the dead band's width, rad, or ``None``.
    #[getter]
    fn backlash_range(&self) -> Option<(f64, f64)> {
        self.inner.backlash.width_range
    }

    /// Diagonal of Q in the reward, per state component.
    #[getter]
    fn reward_state_weights(&self) -> [f64; 4] {
        self.inner.reward.state_weights
    }

    /// R in the reward, per A^2.
    #[getter]
    fn reward_current_weight(&self) -> f64 {
        self.inner.reward.current_weight
    }

    /// Cost at which the reward reaches 0.
    #[getter]
    fn reward_cost_scale(&self) -> f64 {
        self.inner.reward.cost_scale
    }

    /// Control periods per sensor sample.
    #[getter]
    fn sensor_period(&self) -> u64 {
        self.inner.sensor.period
    }

    /// Wheel encoder counts per wheel revolution, or None.
    #[getter]
    fn sensor_encoder_cpr(&self) -> Option<u64> {
        self.inner.sensor.encoder_cpr
    }

    /// Time constant of the complementary filter, s, or None (IMU off).
    #[getter]
    fn sensor_tilt_tau(&self) -> Option<f64> {
        self.inner.sensor.tilt_tau
    }

    /// Std of the gyro's white noise per sample, rad/s.
    #[getter]
    fn sensor_gyro_noise(&self) -> f64 {
        self.inner.sensor.gyro_noise
    }

    /// Std of the gyro bias's random walk, rad/s per sqrt(s).
    #[getter]
    fn sensor_gyro_bias_walk(&self) -> f64 {
        self.inner.sensor.gyro_bias_walk
    }

    /// Range ``(low, high)`` of the gyro's bias at reset, rad/s, or None.
    #[getter]
    fn sensor_gyro_bias_range(&self) -> Option<(f64, f64)> {
        self.inner.sensor.gyro_bias_range
    }

    /// Std of the accelerometer's tilt noise per sample, rad.
    #[getter]
    fn sensor_accel_noise(&self) -> f64 {
        self.inner.sensor.accel_noise
    }
}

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

/// Adds this file's classes and functions to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTaskConfig>()?;
    m.add_class::<PyBatch>()?;
    Ok(())
}
