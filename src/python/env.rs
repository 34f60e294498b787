//! Bindings of the environment core: the task config and the batch of envs behind the single
//! env, the Gymnasium vector env and the SB3 VecEnv.

use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::args::{Count, Real};
use super::arrays::{rows4, rows4_out, vector, vector_out, ArrayArg, PyUntypedArrayMethods};
use super::params::{params_or_default, PyKrangParams};
use super::physics::impulse_from_tuple;
use super::to_py_err;
use crate::dynamics::State;
use crate::env::batch::{AutoresetMode, Batch, StepArrays};
use crate::env::config::{
    positive_count, EnvConfig, KickDistribution, ParamRange, RewardWeights, DEFAULT_ACTION_REPEAT,
    DEFAULT_INITIAL_TILT, DEFAULT_PHI_LIMIT,
};
use crate::env::slot::{ResetOverrides, StepInfo};
use crate::integrate::{Stepper, DEFAULT_CONTROL_PERIOD, DEFAULT_MAX_CURRENT, DEFAULT_MAX_SUBSTEP};

/// The task shared by all envs of a batch (see the `.pyi` stub for every argument).
#[pyclass(name = "TaskConfig", module = "krang_env._core", frozen)]
#[derive(Clone)]
pub struct PyTaskConfig {
    pub inner: EnvConfig,
}

fn kick_from_dict(kick: &Bound<'_, PyDict>) -> PyResult<KickDistribution> {
    let mut out = KickDistribution::default();
    for (key, value) in kick.iter() {
        let key: String = key.extract()?;
        match key.as_str() {
            "probability" => out.probability = value.extract()?,
            "magnitude" => out.magnitude = value.extract()?,
            "start" => out.start = value.extract()?,
            "duration" => out.duration = value.extract()?,
            "random_sign" => out.random_sign = value.extract()?,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "kick: unknown key {key:?}; valid keys: probability, magnitude, start, duration, random_sign"
                )))
            }
        }
    }
    Ok(out)
}

#[pymethods]
impl PyTaskConfig {
    #[new]
    #[pyo3(signature = (*, params=None, control_period=DEFAULT_CONTROL_PERIOD, max_substep=DEFAULT_MAX_SUBSTEP, max_current=Some(DEFAULT_MAX_CURRENT), phi_limit=DEFAULT_PHI_LIMIT, x_limit=None, max_episode_steps=None, action_repeat=Count(DEFAULT_ACTION_REPEAT as i64), initial_state_range=None, noise_std=None, phi_bias=0.0, kick=None, randomization=None, reward_state_weights=None, reward_current_weight=Real(RewardWeights::default().current), reward_cost_scale=Real(RewardWeights::default().cost_scale)))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        params: Option<PyRef<'_, PyKrangParams>>,
        control_period: f64,
        max_substep: f64,
        max_current: Option<f64>,
        phi_limit: f64,
        x_limit: Option<f64>,
        max_episode_steps: Option<u64>,
        action_repeat: Count,
        initial_state_range: Option<ArrayArg<'_>>,
        noise_std: Option<ArrayArg<'_>>,
        phi_bias: f64,
        kick: Option<&Bound<'_, PyDict>>,
        randomization: Option<&Bound<'_, PyDict>>,
        reward_state_weights: Option<ArrayArg<'_>>,
        reward_current_weight: Real,
        reward_cost_scale: Real,
    ) -> PyResult<Self> {
        let mut ranges = Vec::new();
        for (field, bounds) in randomization.into_iter().flat_map(|d| d.iter()) {
            let (low, high): (f64, f64) = bounds
                .extract()
                .map_err(|_| PyValueError::new_err("randomization values must be (low, high) factor pairs"))?;
            ranges.push(ParamRange { field: field.extract()?, low, high });
        }
        let default_range = [DEFAULT_INITIAL_TILT, 0.0, 0.0, 0.0];
        let defaults = RewardWeights::default();
        let config = EnvConfig {
            params: params_or_default(params.as_deref()),
            stepper: Stepper::new(control_period, max_substep).map_err(to_py_err)?,
            max_current,
            phi_limit,
            x_limit,
            max_episode_steps,
            action_repeat: positive_count("action_repeat", action_repeat.0).map_err(to_py_err)?,
            initial_state_range: initial_state_range
                .map(|a| vector::<4>("initial_state_range", &a))
                .transpose()?
                .unwrap_or(default_range),
            noise_std: noise_std.map(|a| vector::<4>("noise_std", &a)).transpose()?.unwrap_or([0.0; 4]),
            phi_bias,
            kick: kick.map(kick_from_dict).transpose()?,
            param_ranges: ranges,
            reward: RewardWeights {
                state: reward_state_weights
                    .map(|a| vector::<4>("reward_state_weights", &a))
                    .transpose()?
                    .unwrap_or(defaults.state),
                current: reward_current_weight.0,
                cost_scale: reward_cost_scale.0,
            },
        };
        config.validate().map_err(to_py_err)?;
        Ok(PyTaskConfig { inner: config })
    }

    /// The nominal plant.
    #[getter]
    fn params(&self) -> PyKrangParams {
        PyKrangParams { inner: self.inner.params }
    }

    /// Control period, s.
    #[getter]
    fn control_period(&self) -> f64 {
        self.inner.stepper.control_period
    }

    /// Current limit, A, or None.
    #[getter]
    fn max_current(&self) -> Option<f64> {
        self.inner.max_current
    }

    /// Termination tilt, rad.
    #[getter]
    fn phi_limit(&self) -> f64 {
        self.inner.phi_limit
    }

    /// Truncation step count, or None.
    #[getter]
    fn max_episode_steps(&self) -> Option<u64> {
        self.inner.max_episode_steps
    }

    /// Control periods each env step holds the commanded current for.
    #[getter]
    fn action_repeat(&self) -> u64 {
        self.inner.action_repeat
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

/// N envs stepped in one call (see the `.pyi` stub).
#[pyclass(name = "Batch", module = "krang_env._core")]
pub struct PyBatch {
    inner: Batch,
}

fn observation_f32(observations: impl Iterator<Item = State>) -> Vec<f32> {
    // The plant runs in float64; observations are float32 by the Gymnasium convention.
    observations.flat_map(|o| o.map(|v| v as f32)).collect()
}

/// `(mask, final_obs, final_info_arrays)` of a same-step autoreset.
type FinalArrays<'py> = (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray2<f32>>, InfoArrays<'py>);

type InfoArrays<'py> =
    (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

fn info_arrays<'py>(py: Python<'py>, infos: &[StepInfo]) -> PyResult<InfoArrays<'py>> {
    Ok((
        rows4_out(py, infos.iter().flat_map(|i| i.state).collect())?,
        vector_out(py, infos.iter().map(|i| i.current).collect()),
        vector_out(py, infos.iter().map(|i| i.force).collect()),
        vector_out(py, infos.iter().map(|i| i.time).collect()),
    ))
}

fn info_dict<'py>(py: Python<'py>, info: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("state", vector_out(py, info.state.to_vec()))?;
    dict.set_item("current", info.current)?;
    dict.set_item("force", info.force)?;
    dict.set_item("time", info.time)?;
    Ok(dict)
}

fn bool_out<'py>(py: Python<'py>, values: Vec<bool>) -> Bound<'py, PyArray1<bool>> {
    Array1::from_vec(values).into_pyarray(py)
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (config, num_envs, autoreset="NextStep", num_threads=1))]
    fn new(config: PyRef<'_, PyTaskConfig>, num_envs: usize, autoreset: &str, num_threads: usize) -> PyResult<Self> {
        let batch =
            Batch::new(config.inner.clone(), num_envs, autoreset_mode(autoreset)?, num_threads).map_err(to_py_err)?;
        Ok(PyBatch { inner: batch })
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// Threads a step may use.
    #[getter]
    fn num_threads(&self) -> usize {
        self.inner.num_threads()
    }

    /// The shared task.
    #[getter]
    fn config(&self) -> PyTaskConfig {
        PyTaskConfig { inner: self.inner.config().clone() }
    }

    /// Reseeds the generator of each env index in `seeds` (a list of `(index, seed)`).
    fn seed(&mut self, seeds: Vec<(usize, u64)>) -> PyResult<()> {
        self.inner.seed(&seeds).map_err(to_py_err)
    }

    /// Resets the masked envs (all by default); returns `(obs, (state, current, force, time))`
    /// for every env.
    #[pyo3(signature = (mask=None, initial_state=None, impulse=None, fix_impulse=false, params=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        mask: Option<Vec<bool>>,
        initial_state: Option<ArrayArg<'py>>,
        impulse: Option<(f64, f64, f64)>,
        fix_impulse: bool,
        params: Option<PyRef<'py, PyKrangParams>>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, InfoArrays<'py>)> {
        let states = initial_state.map(|a| rows4("initial_state", &a)).transpose()?;
        let impulse = impulse_from_tuple(impulse)?;
        let params = params.map(|p| p.inner);
        if let Some(p) = &params {
            p.validate().map_err(to_py_err)?;
        }
        let base = ResetOverrides { initial_state: None, impulse: fix_impulse.then_some(impulse), params };
        let overrides: Vec<ResetOverrides> = match states {
            None => vec![base],
            Some(rows) => rows.into_iter().map(|s| ResetOverrides { initial_state: Some(s), ..base }).collect(),
        };
        let results = self.inner.reset(mask.as_deref(), &overrides).map_err(to_py_err)?;
        let observations = observation_f32(results.iter().map(|(o, _)| *o));
        let infos: Vec<StepInfo> = results.iter().map(|(_, i)| *i).collect();
        Ok((rows4_out(py, observations)?, info_arrays(py, &infos)?))
    }

    /// Steps all envs; returns `(obs, rewards, terminated, truncated, info_arrays, final)`,
    /// `final` being None or `(mask, final_obs, final_info_arrays)` under same-step autoreset.
    fn step<'py>(&mut self, py: Python<'py>, actions: ArrayArg<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.inner.num_envs();
        let shape = actions.shape().to_vec();
        if !(shape == [n] || shape == [n, 1]) {
            return Err(PyValueError::new_err(format!("actions must have shape ({n},) or ({n}, 1), got {shape:?}")));
        }
        let commands: Vec<f64> = actions.as_array().iter().copied().collect();
        let inner = &mut self.inner;
        let (out, finals) = py
            .detach(|| {
                let mut out = StepArrays::zeros(n);
                inner.step(&commands, out.outputs()).map(|finals| (out, finals))
            })
            .map_err(to_py_err)?;
        let finals = if finals > 0 { Some(self.final_transitions(py)?) } else { None };
        let infos = (
            rows4_out(py, out.state)?,
            vector_out(py, out.current),
            vector_out(py, out.force),
            vector_out(py, out.time),
        );
        (
            rows4_out(py, out.observation)?,
            vector_out(py, out.reward),
            bool_out(py, out.terminated),
            bool_out(py, out.truncated),
            infos,
            finals,
        )
            .into_pyobject(py)
    }

    /// Steps a batch of one: `(obs, reward, terminated, truncated, info)` like `Env.step`.
    fn step_single<'py>(&mut self, py: Python<'py>, action: ArrayArg<'py>) -> PyResult<Bound<'py, PyTuple>> {
        if self.inner.num_envs() != 1 {
            return Err(PyValueError::new_err("step_single needs a batch of one env"));
        }
        let shape = action.shape().to_vec();
        if shape.iter().product::<usize>() != 1 || shape.len() > 2 {
            return Err(PyValueError::new_err(format!(
                "action must be one current in A, shape (1,), got shape {shape:?}"
            )));
        }
        let command: Vec<f64> = action.as_array().iter().copied().collect();
        let mut out = StepArrays::zeros(1);
        self.inner.step(&command, out.outputs()).map_err(to_py_err)?;
        let info = StepInfo {
            state: [out.state[0], out.state[1], out.state[2], out.state[3]],
            current: out.current[0],
            force: out.force[0],
            time: out.time[0],
        };
        let observation = Array1::from_vec(out.observation).into_pyarray(py);
        (observation, out.reward[0], out.terminated[0], out.truncated[0], info_dict(py, &info)?).into_pyobject(py)
    }

    /// True state of env `index`.
    fn state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vector_out(py, self.slot(index)?.state().to_vec()))
    }

    /// True parameters of env `index`'s current episode.
    fn params(&self, index: usize) -> PyResult<PyKrangParams> {
        Ok(PyKrangParams { inner: *self.slot(index)?.params() })
    }

    /// Env `index`'s kick `(force, start, duration)`, or None.
    fn impulse(&self, index: usize) -> PyResult<Option<(f64, f64, f64)>> {
        Ok(self.slot(index)?.impulse().map(|k| (k.force, k.start, k.duration)))
    }

    /// Last info of env `index` as a dict.
    fn last_info<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        info_dict(py, &self.slot(index)?.last().1)
    }
}

impl PyBatch {
    /// `(mask, final_obs, final_info_arrays)` of the envs whose episode the last step ended.
    fn final_transitions<'py>(&self, py: Python<'py>) -> PyResult<FinalArrays<'py>> {
        let finals: Vec<Option<&(State, StepInfo)>> = self.inner.slots().iter().map(|s| s.final_transition()).collect();
        let mask = bool_out(py, finals.iter().map(Option::is_some).collect());
        let observations = observation_f32(finals.iter().map(|f| f.map_or([0.0; 4], |(o, _)| *o)));
        let infos: Vec<StepInfo> = finals.iter().map(|f| f.map_or_else(StepInfo::default, |(_, i)| *i)).collect();
        Ok((mask, rows4_out(py, observations)?, info_arrays(py, &infos)?))
    }

    fn slot(&self, index: usize) -> PyResult<&crate::env::slot::EnvSlot> {
        self.inner.slot(index).ok_or_else(|| {
            PyIndexError::new_err(format!("env index must be in 0..{}, got {index}", self.inner.num_envs()))
        })
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTaskConfig>()?;
    m.add_class::<PyBatch>()?;
    Ok(())
}
