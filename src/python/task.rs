//! Bindings of the task config: every task keyword of the envs, checked and held as the core's
//! `EnvConfig`, and the per-reset overrides the envs accept.

// Why one long file: most of it is the Python-facing doc comments of the task's 36 keywords, the
// one source of the stub's docstrings.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyMapping, PyTuple};

use super::args::{type_name, Arg, Strict};
use super::arrays::{flat, rows4, vector, ArrayArg, PyUntypedArrayMethods};
use super::params::PyKrangParams;
use crate::env::config::{
    positive_count, EnvConfig, KickDistribution, ParamRange, RewardWeights, DEFAULT_ACTION_REPEAT,
};
use crate::env::sensors::SensorModel;
use crate::env::slot::ResetOverrides;
use crate::plant::actuation::Actuation;
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::sim::backlash::Backlash;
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
pub(super) fn reset_overrides(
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

/// Adds the task config to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTaskConfig>()?;
    Ok(())
}
