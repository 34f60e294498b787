//! Closed-loop rollouts of a linear state-feedback policy `u = −K ŝ` for N envs × T steps,
//! entirely in Rust: the engine of gain, period and region-of-attraction sweeps.
//!
//! Each env is an [`EnvSlot`](crate::env::slot::EnvSlot) stepped exactly as the environments step it, so a rollout and
//! an env driven by the same gains produce the same trajectory.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Matrix2;
use rayon::prelude::*;

use crate::alloc::{checked_product, try_filled};
use crate::dynamics::{check_state, State};
use crate::env::batch::{AutoresetMode, Batch, StepArrays};
use crate::env::config::{check_env_count, EnvConfig};
use crate::env::slot::ResetOverrides;
use crate::error::{KrangError, Result};
use crate::impulse::Impulse;
use crate::kalman::KalmanFilter;
use crate::kalman_bank::track;
use crate::params::KrangParams;
use crate::pool::WorkerPool;
use crate::simulate::{dot, MAX_SIMULATION_STEPS};

/// Noise covariances of the Kalman filter on `[φ, φ̇]` (section 4.9.1, eq. 28).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanSettings {
    /// Process noise covariance `Q`.
    pub process_noise: Matrix2<f64>,
    /// Measurement noise covariance `R`.
    pub measurement_noise: Matrix2<f64>,
}

/// A batch of rollouts.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSpec {
    /// Task: control period, current limit, noise, bias, fall limit, reward weights (for the
    /// cost). Its kick distribution and randomisation apply where `impulses` and
    /// `plant_params` leave them free.
    pub config: EnvConfig,
    /// `K` per env (or one for all), `u = −K ŝ`.
    pub gains: Vec<[f64; 4]>,
    /// Starting state per env; its length is N.
    pub initial_states: Vec<State>,
    /// True plant per env (or one for all); empty: drawn from `config`.
    pub plant_params: Vec<KrangParams>,
    /// Kick per env (or one for all); empty: drawn from `config`.
    pub impulses: Vec<Option<Impulse>>,
    /// Number of control periods T.
    pub steps: usize,
    /// Optional Kalman filter on the measured `[φ, φ̇]`.
    pub kalman: Option<KalmanSettings>,
    /// Env `i`'s generator is seeded with `seed + i`.
    pub seed: u64,
    /// Keep every `record_every`-th step; must divide `steps`.
    pub record_every: usize,
}

/// Rollout results, env-major (`[env][record][component]` flattened).
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutResult {
    /// Number of envs N.
    pub num_envs: usize,
    /// Records per env R = T / record_every.
    pub records: usize,
    /// True states at steps 0, every, 2·every, …, T: N × (R + 1) × 4.
    pub states: Vec<f64>,
    /// Measured states seen at the recorded steps: N × R × 4.
    pub measured: Vec<f64>,
    /// The controller's input ŝ (the Kalman estimate where enabled): N × R × 4.
    pub estimated: Vec<f64>,
    /// Applied current at the recorded steps: N × R.
    pub currents: Vec<f64>,
    /// Whether each env fell (|φ| or |x| passed its limit, or the physics diverged).
    pub fell: Vec<bool>,
    /// The step at which it fell, or −1. A fallen env is held where it fell.
    pub fall_step: Vec<i64>,
    /// `∫ (sᵀQs + R u²) dt` per env until the end or the fall, with the config's weights.
    pub cost: Vec<f64>,
}

/// Longest rollout accepted, in recorded values per batch: bounds memory at about 8 GB.
pub const MAX_RECORDED_VALUES: usize = 1 << 30;

/// Steps between two looks at the stop flag of [`rollout_interruptible`]: about a
/// millisecond of work for a group of envs.
const STOP_CHECK_STEPS: usize = 1024;

/// A per-env argument holds one entry for all envs or one per env (or none, where allowed).
fn check_per_env<T>(name: &str, values: &[T], n: usize) -> Result<()> {
    if values.len() > 1 && values.len() != n {
        return Err(KrangError::shape(name, format!("1 or {n} entries (one per env)"), values.len().to_string()));
    }
    Ok(())
}

impl RolloutSpec {
    fn validate(&self) -> Result<()> {
        self.config.validate()?;
        if self.config.action_repeat != 1 {
            // A rollout records, costs and filters per control period: feedback runs every period.
            return Err(KrangError::invalid(
                "action_repeat",
                format!(
                    "must be 1 in a rollout (the feedback acts every control period), got {}",
                    self.config.action_repeat
                ),
            ));
        }
        let n = self.initial_states.len();
        check_env_count("initial_states", n)?;
        if self.gains.is_empty() {
            return Err(KrangError::invalid("gains", "must hold one gain vector, or one per env"));
        }
        check_per_env("gains", &self.gains, n)?;
        check_per_env("params", &self.plant_params, n)?;
        check_per_env("impulse", &self.impulses, n)?;
        if self.gains.iter().flatten().any(|k| !k.is_finite()) {
            return Err(KrangError::invalid("gains", "must be finite"));
        }
        for state in &self.initial_states {
            check_state("initial_states", state)?;
        }
        for p in &self.plant_params {
            p.validate()?;
        }
        for k in self.impulses.iter().flatten() {
            k.validate()?;
        }
        if !(1..=MAX_SIMULATION_STEPS).contains(&self.steps) {
            return Err(KrangError::invalid(
                "steps",
                format!("must be an integer in [1, {MAX_SIMULATION_STEPS}], got {}", self.steps),
            ));
        }
        if self.record_every == 0 || self.steps % self.record_every != 0 {
            return Err(KrangError::invalid(
                "record_every",
                format!("must be >= 1 and divide steps = {}, got {}", self.steps, self.record_every),
            ));
        }
        let records = self.steps / self.record_every;
        if checked_product("steps", &[n, records + 1, 13]).map_or(true, |values| values > MAX_RECORDED_VALUES) {
            return Err(KrangError::invalid(
                "steps",
                "N × steps / record_every is too large to record; raise record_every",
            ));
        }
        if let Some(k) = &self.kalman {
            KalmanFilter::new(self.config.stepper.control_period, k.process_noise, k.measurement_noise)?;
        }
        Ok(())
    }
}

/// Runs the rollouts on `num_threads` threads (1 to
/// [`MAX_NUM_THREADS`](crate::pool::MAX_NUM_THREADS)); results do not depend on the count.
pub fn rollout(spec: &RolloutSpec, num_threads: usize) -> Result<RolloutResult> {
    rollout_interruptible(spec, num_threads, &AtomicBool::new(false))
}

/// [`rollout`], stopping with [`KrangError::Interrupted`] soon after `stop` becomes true (set
/// from another thread: the Python binding sets it on Ctrl-C).
pub fn rollout_interruptible(spec: &RolloutSpec, num_threads: usize, stop: &AtomicBool) -> Result<RolloutResult> {
    spec.validate()?;
    let mut pool = WorkerPool::new(num_threads)?;
    let n = spec.initial_states.len();
    let records = spec.steps / spec.record_every;
    // validate() bounded n × (records + 1) × 13, so these products cannot overflow.
    let mut result = RolloutResult {
        num_envs: n,
        records,
        states: try_filled("steps", n * (records + 1) * 4, 0.0)?,
        measured: try_filled("steps", n * records * 4, 0.0)?,
        estimated: try_filled("steps", n * records * 4, 0.0)?,
        currents: try_filled("steps", n * records, 0.0)?,
        fell: try_filled("initial_states", n, false)?,
        fall_step: try_filled("initial_states", n, -1)?,
        cost: try_filled("initial_states", n, 0.0)?,
    };
    let records: Vec<EnvRecord> = result
        .states
        .chunks_mut((records + 1) * 4)
        .zip(result.measured.chunks_mut(records * 4))
        .zip(result.estimated.chunks_mut(records * 4))
        .zip(result.currents.chunks_mut(records))
        .zip(result.fell.iter_mut().zip(result.fall_step.iter_mut()).zip(result.cost.iter_mut()))
        .map(|((((states, measured), estimated), currents), ((fell, fall_step), cost))| EnvRecord {
            states,
            measured,
            estimated,
            currents,
            fell,
            fall_step,
            cost,
        })
        .collect();
    // Envs are rolled out in groups, each as a small batch stepping through the lane kernel;
    // groups are independent and spread over the threads.
    let mut groups: Vec<(usize, Vec<EnvRecord>)> = Vec::with_capacity(n.div_ceil(GROUP));
    for (i, record) in records.into_iter().enumerate() {
        if i % GROUP == 0 {
            groups.push((i, Vec::with_capacity(GROUP)));
        }
        if let Some((_, group)) = groups.last_mut() {
            group.push(record);
        }
    }
    let run = |(first, group): (usize, Vec<EnvRecord>)| run_group(spec, first, group, stop);
    match pool.get()? {
        None => groups.into_iter().try_for_each(run)?,
        Some(pool) => pool.install(|| groups.into_par_iter().try_for_each(run))?,
    }
    Ok(result)
}

/// One env's slices of the result arrays.
struct EnvRecord<'a> {
    states: &'a mut [f64],
    measured: &'a mut [f64],
    estimated: &'a mut [f64],
    currents: &'a mut [f64],
    fell: &'a mut bool,
    fall_step: &'a mut i64,
    cost: &'a mut f64,
}

/// Envs rolled out together, as one [`Batch`]: eight chunks of the lane kernel. Enough that
/// a batch step's fixed costs (its checks, its setup) spread over many envs, few enough that
/// the group's envs and records stay in the L1 and L2 caches over all the steps. Measured at
/// N = 4096: 64 envs step about 1.25× faster than 8, and 256 no faster than 64.
const GROUP: usize = 64;

/// Rolls out envs `first..first + out.len()` as one batch.
fn run_group(spec: &RolloutSpec, first: usize, mut out: Vec<EnvRecord>, stop: &AtomicBool) -> Result<()> {
    let n = out.len();
    // One entry serves every env; otherwise env i takes entry i (lengths were validated).
    let at = |len: usize, i: usize| i.min(len.saturating_sub(1));
    let config = &spec.config;
    let mut batch = Batch::new(config.clone(), n, AutoresetMode::Disabled, 1)?;
    let seeds: Vec<(usize, u64)> = (0..n).map(|j| (j, spec.seed.wrapping_add((first + j) as u64))).collect();
    batch.seed(&seeds)?;
    let overrides: Vec<ResetOverrides> = (first..first + n)
        .map(|i| ResetOverrides {
            initial_state: Some(spec.initial_states[i]),
            impulse: (!spec.impulses.is_empty()).then(|| spec.impulses[at(spec.impulses.len(), i)]),
            params: (!spec.plant_params.is_empty()).then(|| spec.plant_params[at(spec.plant_params.len(), i)]),
        })
        .collect();
    let gains: Vec<[f64; 4]> = (first..first + n).map(|i| spec.gains[at(spec.gains.len(), i)]).collect();
    let mut measured: Vec<State> = batch.reset(None, &overrides)?.into_iter().map(|(o, _)| o).collect();
    // A fallen env is held where it fell: its later steps (with zero current) are not looked at.
    let mut held: Vec<State> = batch.slots().iter().map(|s| *s.state()).collect();
    let mut filters: Vec<Option<KalmanFilter>> = (0..n)
        .map(|_| {
            spec.kalman.as_ref().and_then(|k| {
                KalmanFilter::new(config.stepper.control_period, k.process_noise, k.measurement_noise).ok()
            })
        })
        .collect();
    let dt = config.stepper.control_period;
    let every = spec.record_every;
    for (record, state) in out.iter_mut().zip(&held) {
        record.states[..4].copy_from_slice(state);
    }
    let mut commands = vec![0.0; n];
    let mut seen = vec![[0.0; 4]; n];
    let mut estimates = vec![[0.0; 4]; n];
    let mut arrays = StepArrays::zeros(n);
    // Accumulated here and written once at the end: neighbouring groups share cache lines of
    // the result arrays and may run on other threads.
    let mut fell = vec![false; n];
    let mut cost = vec![0.0; n];
    let mut fall_step = vec![-1_i64; n];
    for k in 0..spec.steps {
        if k % STOP_CHECK_STEPS == 0 && stop.load(Ordering::Relaxed) {
            return Err(KrangError::Interrupted);
        }
        // Values are worked on in locals and stored once: reading back a state just stored
        // piecewise stalls the CPU's store forwarding, which cost a quarter of this loop.
        for j in 0..n {
            let seen_now = measured[j];
            let mut estimate = seen_now;
            if let Some(f) = filters[j].as_mut() {
                let [phi, phi_rate] = track(f, [seen_now[0], seen_now[1]], k == 0);
                estimate[0] = phi;
                estimate[1] = phi_rate;
            }
            commands[j] = if fell[j] { 0.0 } else { -dot(&gains[j], &estimate) };
            (seen[j], estimates[j]) = (seen_now, estimate);
        }
        batch.step(&commands, arrays.outputs())?;
        // Once per step, not per env: a 64-bit division costs tens of cycles.
        let (record_inputs, record_state) = (k % every == 0, (k + 1) % every == 0);
        let (input_record, state_record) = (k / every, (k + 1) / every);
        for (j, (record, slot)) in out.iter_mut().zip(batch.slots()).enumerate() {
            let mut applied = 0.0;
            if !fell[j] {
                let state = *slot.state();
                measured[j] = slot.observation(config);
                held[j] = state;
                applied = arrays.current[j];
                // A diverged period is not kept (the env holds its last state), and costs
                // nothing, as it pays no reward: the cost stays finite.
                if !arrays.diverged[j] {
                    cost[j] +=
                        dt * (quadratic_state_cost(config, &state) + config.reward.current_weight * applied * applied);
                }
                if arrays.terminated[j] {
                    fell[j] = true;
                    fall_step[j] = k as i64 + 1;
                }
            }
            if record_inputs {
                let r = input_record;
                record.measured[4 * r..4 * r + 4].copy_from_slice(&seen[j]);
                record.estimated[4 * r..4 * r + 4].copy_from_slice(&estimates[j]);
                record.currents[r] = applied;
            }
            if record_state {
                let r = state_record;
                record.states[4 * r..4 * r + 4].copy_from_slice(&held[j]);
            }
        }
    }
    for (j, record) in out.iter_mut().enumerate() {
        (*record.fell, *record.fall_step, *record.cost) = (fell[j], fall_step[j], cost[j]);
    }
    Ok(())
}

fn quadratic_state_cost(config: &EnvConfig, s: &State) -> f64 {
    (0..4).map(|j| config.reward.state_weights[j] * s[j] * s[j]).sum()
}
