//! Closed-loop rollouts of a linear state-feedback policy `u = −K ŝ` for N envs × T steps,
//! entirely in Rust: the engine of gain, period and region-of-attraction sweeps.
//!
//! Each env is an [`EnvSlot`] reset as the environments reset it and stepped through the
//! same kernel, period rule and measurement as they step it, so a rollout and an env driven
//! by the same gains produce the same trajectory, bit for bit; its states stay in the
//! kernel's lanes from one step to the next.

// Why one long file: the rollout engine reuses the env's episodes and adds the linear policy,
// the Kalman filter and the output layout, which one loop ties together.

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Matrix2;
use rayon::prelude::*;

use crate::control::kalman::KalmanFilter;
use crate::control::kalman_bank::track;
use crate::env::config::{check_env_count, EnvConfig};
use crate::env::drive::{drive_lanes, DriveCache};
use crate::env::lanes::period_end_lanes;
use crate::env::slot::{self, period_end, EnvSlot, Episode, ResetOverrides};
use crate::kernel::lanes::{column, set_column, LaneState, PlantLanes};
use crate::plant::dynamics::Plant;
use crate::plant::dynamics::{check_state, State};
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::plant::saturation::saturate_lanes;
use crate::runtime::alloc::{checked_product, try_filled};
use crate::runtime::error::{KrangError, Result};
use crate::runtime::pool::WorkerPool;
use crate::sim::dispatch::{advance_lanes, with_avx2, LANES};
use crate::sim::integrate::control_step;
use crate::sim::simulate::{dot_lanes, MAX_SIMULATION_STEPS};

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

/// RK4 substeps (over a group's envs) between two looks at the stop flag of
/// [`rollout_interruptible`]: a millisecond or two of work, whatever the substeps per period.
const STOP_CHECK_SUBSTEPS: u64 = 1 << 17;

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
/// [`MAX_NUM_THREADS`](crate::runtime::pool::MAX_NUM_THREADS)); results do not depend on the count.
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

/// Envs rolled out together: eight chunks of the lane kernel. Enough that a group's fixed
/// costs spread over many envs, few enough that its states, plants and records stay in the
/// L1 and L2 caches over all the steps. Measured at N = 4096: 64 envs step about 1.25× faster
/// than 8, and 256 no faster than 64.
const GROUP: usize = 64;

/// Up to [`LANES`] envs of a group, held in lanes (component-major, as the lane kernel reads
/// them) from one step to the next.
struct Chunk {
    /// Index of its first env in the group.
    base: usize,
    /// Number of envs (the lanes past it run at rest with zero gains and are dropped).
    len: usize,
    /// The true states as integrated.
    states: LaneState<LANES>,
    /// What each env's controller sees at the next step.
    observed: LaneState<LANES>,
    /// The true states as recorded: where each env fell, from then on.
    held: LaneState<LANES>,
    /// `K` of each env.
    gains: LaneState<LANES>,
    plants: PlantLanes<LANES>,
    /// What the chunk's driven periods keep (under actuation options).
    drive: DriveCache,
    /// Some env of the chunk has a kick (otherwise no period of it can be kicked).
    kicks: bool,
    fell: [bool; LANES],
    fall_step: [i64; LANES],
    cost: [f64; LANES],
}

/// Rolls out envs `first..first + out.len()` together.
///
/// Each env is an [`EnvSlot`] reset exactly as an env resets it, and then stepped as
/// [`Batch::step`](crate::env::batch::Batch::step) steps it, through the same code: a
/// kick-free period of a chunk's envs through the lane kernel, a kicked one through
/// [`control_step`] (the two give the same numbers), the period's end by [`period_end`] and
/// the measurement by the slot's own generator. What a batch also does and a rollout does not
/// need (rewards, truncation, output arrays, a fallen env's measurements) is left out, and the
/// states stay in lanes between steps instead of going back to the slots.
fn run_group(spec: &RolloutSpec, first: usize, mut out: Vec<EnvRecord>, stop: &AtomicBool) -> Result<()> {
    let n = out.len();
    // One entry serves every env; otherwise env i takes entry i (lengths were validated).
    let at = |len: usize, i: usize| i.min(len.saturating_sub(1));
    let config = &spec.config;
    let mut slots: Vec<EnvSlot> = Vec::with_capacity(n);
    // Each env's episode as its reset leaves it; from there on the chunks' lanes hold it.
    let mut episodes: Vec<Episode> = Vec::with_capacity(n);
    let mut observed: Vec<State> = Vec::with_capacity(n);
    for i in first..first + n {
        let overrides = ResetOverrides {
            initial_state: Some(spec.initial_states[i]),
            impulse: (!spec.impulses.is_empty()).then(|| spec.impulses[at(spec.impulses.len(), i)]),
            params: (!spec.plant_params.is_empty()).then(|| spec.plant_params[at(spec.plant_params.len(), i)]),
        };
        let mut slot = EnvSlot::new(spec.seed.wrapping_add(i as u64));
        let mut episode = Episode::default();
        observed.push(slot.reset(config, &mut episode, &overrides).0);
        slots.push(slot);
        episodes.push(episode);
    }
    let nominal = PlantLanes::splat(&Plant::new(&config.params));
    let zeros = [[0.0; LANES]; 4];
    let mut chunks: Vec<Chunk> = (0..n)
        .step_by(LANES)
        .map(|base| {
            let len = LANES.min(n - base);
            let mut chunk = Chunk {
                base,
                len,
                states: zeros,
                observed: zeros,
                held: zeros,
                gains: zeros,
                plants: nominal,
                drive: DriveCache::default(),
                kicks: false,
                fell: [false; LANES],
                fall_step: [-1; LANES],
                cost: [0.0; LANES],
            };
            for (l, (slot, episode)) in slots[base..base + len].iter().zip(&episodes[base..]).enumerate() {
                set_column(&mut chunk.states, l, episode.state());
                set_column(&mut chunk.held, l, episode.state());
                set_column(&mut chunk.observed, l, &observed[base + l]);
                set_column(&mut chunk.gains, l, &spec.gains[at(spec.gains.len(), first + base + l)]);
                if !episode.nominal_plant {
                    chunk.plants.set(l, slot.plant().0);
                }
                chunk.kicks |= slot.impulse().is_some();
            }
            chunk
        })
        .collect();
    let mut filters: Vec<Option<KalmanFilter>> = (0..n)
        .map(|_| {
            spec.kalman.as_ref().and_then(|k| {
                KalmanFilter::new(config.stepper.control_period, k.process_noise, k.measurement_noise).ok()
            })
        })
        .collect();
    let dt = config.stepper.control_period;
    let every = spec.record_every;
    let noisy = slot::noisy(config);
    // Measured env by env where each env has its own episode's bias (as it has its own noise).
    let per_env_measurement = noisy || config.phi_bias_range.is_some() || config.sensor.active();
    let (ideal_drive, lane_drive) = (config.ideal_drive(), config.lane_drive());
    for chunk in &chunks {
        for l in 0..chunk.len {
            out[chunk.base + l].states[..4].copy_from_slice(&column(&chunk.held, l));
        }
    }
    let substeps_per_step = (n as u64).saturating_mul(config.stepper.substeps_per_period()).max(1);
    let check_every = (STOP_CHECK_SUBSTEPS / substeps_per_step).max(1) as usize;
    // The steps compiled for AVX2 where the CPU has it, like the kernel (the same numbers).
    with_avx2(
        #[inline(always)]
        || {
            for k in 0..spec.steps {
                if k % check_every == 0 && stop.load(Ordering::Relaxed) {
                    return Err(KrangError::Interrupted);
                }
                // The envs' clock at the period's start, as `Episode::time` computes it (every env
                // of a rollout has run k periods).
                let t0 = k as f64 * dt;
                // Once per step, not per env: a 64-bit division costs tens of cycles.
                let (record_inputs, record_state) = (k % every == 0, (k + 1) % every == 0);
                let (input_record, state_record) = (k / every, (k + 1) / every);
                for chunk in &mut chunks {
                    let (base, len) = (chunk.base, chunk.len);
                    // The controller's input: the measurement, or its Kalman estimate (a copy only then).
                    let filtered = spec.kalman.is_some().then(|| {
                        let mut estimates = chunk.observed;
                        for (l, filter) in filters[base..base + len].iter_mut().enumerate() {
                            if let Some(f) = filter {
                                let [phi, phi_rate] = track(f, [estimates[0][l], estimates[1][l]], k == 0);
                                (estimates[0][l], estimates[1][l]) = (phi, phi_rate);
                            }
                        }
                        estimates
                    });
                    let estimates = filtered.as_ref().unwrap_or(&chunk.observed);
                    // `u = −K ŝ` (the operations of `dot`), lane by lane; a fallen env gets no current.
                    let feedback = dot_lanes(&chunk.gains, estimates);
                    let commands: [f64; LANES] =
                        std::array::from_fn(|l| if chunk.fell[l] { 0.0 } else { -feedback[l] });
                    let currents = saturate_lanes(&commands, config.max_current);
                    // The inputs are recorded now, before the period overwrites the measurements.
                    if record_inputs {
                        let r = input_record;
                        for (l, record) in out[base..base + len].iter_mut().enumerate() {
                            record.measured[4 * r..4 * r + 4].copy_from_slice(&column(&chunk.observed, l));
                            record.estimated[4 * r..4 * r + 4].copy_from_slice(&column(estimates, l));
                            record.currents[r] = currents[l];
                        }
                    }
                    let mut kicked = [false; LANES];
                    if chunk.kicks {
                        for (l, slot) in slots[base..base + len].iter().enumerate() {
                            kicked[l] = config.stepper.active_kick(t0, slot.impulse()).is_some();
                        }
                    }
                    // As in a batch: a chunk of one or two envs is cheaper one by one, and both ways
                    // give the same numbers; under actuation options each env steps through its own
                    // actuator (in the driven lanes where its period is kick-free and the gear
                    // rigid), under backlash through its own gear, and the current applied (for the
                    // cost) is the actuator's.
                    let lanes = len > 2 && (ideal_drive || lane_drive) && kicked[..len].iter().any(|k| !k);
                    let mut applied = currents;
                    let mut reached = if lanes && lane_drive {
                        let ready: [bool; LANES] = std::array::from_fn(|l| l < len && !kicked[l]);
                        let (reached, driven) = drive_lanes(
                            config,
                            &mut slots[base..base + len],
                            &ready,
                            &commands[..len],
                            &chunk.plants,
                            &chunk.states,
                            &[t0; LANES],
                            &mut chunk.drive,
                        );
                        applied = driven;
                        reached
                    } else if lanes {
                        advance_lanes(&config.stepper, &chunk.plants, &chunk.states, &currents)
                    } else {
                        chunk.states
                    };
                    for (l, slot) in slots[base..base + len].iter_mut().enumerate() {
                        // The envs the lanes did not step: kicked, in a short chunk, or geared.
                        let alone = !lanes || kicked[l];
                        if !ideal_drive && (alone || !lane_drive) {
                            let step = slot.drive_period(config, &column(&chunk.states, l), commands[l], t0);
                            set_column(&mut reached, l, &step.state);
                            applied[l] = step.current;
                        } else if ideal_drive && alone {
                            let previous = column(&chunk.states, l);
                            // The current is already saturated: saturating it again changes nothing.
                            let step = control_step(
                                slot.plant().0,
                                &config.stepper,
                                config.max_current,
                                &previous,
                                currents[l],
                                t0,
                                slot.impulse(),
                            );
                            set_column(&mut reached, l, &step.state);
                        }
                    }
                    if per_env_measurement || chunk.fell.iter().any(|&f| f) {
                        chunk.end_period(config, &mut slots[base..base + len], &reached, &applied, noisy, k);
                    } else {
                        chunk.end_period_lanes(config, &reached, &applied, k);
                    }
                    if record_state {
                        let r = state_record;
                        for (l, record) in out[base..base + len].iter_mut().enumerate() {
                            record.states[4 * r..4 * r + 4].copy_from_slice(&column(&chunk.held, l));
                        }
                    }
                }
            }
            Ok(())
        },
    )?;
    for chunk in &chunks {
        for (l, record) in out[chunk.base..chunk.base + chunk.len].iter_mut().enumerate() {
            (*record.fell, *record.fall_step, *record.cost) = (chunk.fell[l], chunk.fall_step[l], chunk.cost[l]);
        }
    }
    Ok(())
}

impl Chunk {
    /// The end of period `k` for the chunk's envs (`slots`), which reached `reached` under
    /// `currents`, env by env: the period rule ([`period_end`]), the measurement (with the
    /// env's own generator under noise), the cost and the fall.
    fn end_period(
        &mut self,
        config: &EnvConfig,
        slots: &mut [EnvSlot],
        reached: &LaneState<LANES>,
        currents: &[f64; LANES],
        noisy: bool,
        k: usize,
    ) {
        for (l, slot) in slots.iter_mut().enumerate() {
            let end = period_end(config, &column(&self.states, l), &column(reached, l));
            set_column(&mut self.states, l, &end.state);
            if self.fell[l] {
                continue;
            }
            let measured = if config.sensor.active() {
                slot.sense(config, k as u64 + 1, &end.state);
                slot.sensed_observation(config)
            } else if noisy {
                slot.measure(config, end.state)
            } else {
                slot.biased(config, end.state)
            };
            set_column(&mut self.observed, l, &measured);
            set_column(&mut self.held, l, &end.state);
            // A diverged period is not kept (the env holds its last state), and costs
            // nothing, as it pays no reward: the cost stays finite.
            if !end.diverged {
                self.cost[l] += period_cost(config, &end.state, currents[l]);
            }
            if end.terminated {
                self.fell[l] = true;
                self.fall_step[l] = k as i64 + 1;
            }
        }
    }

    /// [`Chunk::end_period`] where no env of the chunk has fallen and the measurement has no
    /// noise and the config's fixed bias: the same values for all lanes at once (the lanes past `len` rest at zero, never
    /// falling).
    fn end_period_lanes(&mut self, config: &EnvConfig, reached: &LaneState<LANES>, currents: &[f64; LANES], k: usize) {
        let end = period_end_lanes(config, &self.states, reached);
        self.states = end.state;
        self.held = end.state;
        self.observed = end.state;
        slot::biased_lanes(config, &mut self.observed);
        for (l, &applied) in currents.iter().enumerate() {
            let cost = period_cost(config, &column(&end.state, l), applied);
            // As env by env: a diverged period costs nothing (`+ 0.0` leaves a cost ≥ 0 as is).
            self.cost[l] += if end.diverged[l] { 0.0 } else { cost };
            self.fell[l] = end.terminated[l];
        }
        for l in 0..LANES {
            if end.terminated[l] {
                self.fall_step[l] = k as i64 + 1;
            }
        }
    }
}

/// The cost of one control period that ends in `state` under the applied `current`:
/// `T_s (sᵀQs + R u²)` with the task's reward weights. An episode's cost is the sum of its
/// periods' costs in time order, up to and including the one it ends in, a period whose
/// physics diverged adding nothing ([`RolloutResult::cost`], [`add_period_costs`]).
#[inline(always)]
pub fn period_cost(config: &EnvConfig, state: &State, current: f64) -> f64 {
    let dt = config.stepper.control_period;
    dt * (quadratic_state_cost(config, state) + config.reward.current_weight * current * current)
}

/// Adds to each env's episode cost in `costs` the [`period_cost`] of each of its counted
/// periods, in time order, as a rollout adds them (so a cost summed chunk by chunk equals the
/// rollout's bit for bit). `states`, `currents` and `counted` hold whole periods of
/// `costs.len()` envs, period by period; `counted` marks the periods that cost (the env's
/// episode ran and its physics did not diverge).
pub fn add_period_costs(config: &EnvConfig, costs: &mut [f64], states: &[State], currents: &[f64], counted: &[bool]) {
    let n = costs.len();
    if n == 0 {
        return;
    }
    let periods = states.chunks_exact(n).zip(currents.chunks_exact(n)).zip(counted.chunks_exact(n));
    for ((states, currents), counted) in periods {
        for (((cost, state), &current), &counts) in costs.iter_mut().zip(states).zip(currents).zip(counted) {
            if counts {
                *cost += period_cost(config, state, current);
            }
        }
    }
}

/// `Σ_j w_j s_j²` with the reward's state weights, in index order.
#[inline(always)]
fn quadratic_state_cost(config: &EnvConfig, s: &State) -> f64 {
    let w = &config.reward.state_weights;
    w[0] * s[0] * s[0] + w[1] * s[1] * s[1] + w[2] * s[2] * s[2] + w[3] * s[3] * s[3]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::KickDistribution;
    use crate::sim::dispatch::tests::on_baseline;

    /// `K` of `u = −K s`: the continuous LQR gain of the default plant (Q = I, R = 1).
    const GAIN: [f64; 4] = [-225.871_480_02, -70.530_136_83, -1.0, -7.831_002_9];

    fn spec(config: EnvConfig, kalman: Option<KalmanSettings>) -> RolloutSpec {
        let n = 37;
        RolloutSpec {
            config,
            gains: vec![GAIN],
            initial_states: (0..n).map(|i| [0.55 * (i as f64 / n as f64) - 0.1, 0.2, 0.0, 0.0]).collect(),
            plant_params: Vec::new(),
            impulses: Vec::new(),
            steps: 400,
            kalman,
            seed: 5,
            record_every: 4,
        }
    }

    #[test]
    fn the_baseline_and_the_avx2_builds_give_the_same_rollout() {
        // Kicks that start inside the run, falls (the widest starting tilts and the largest
        // kicks), with and without noise and a Kalman filter: the chunk-wise and the
        // env-wise period ends, the lane kernel and the kicked periods.
        let kicks =
            Some(KickDistribution { start: (0.05, 0.5), magnitude: (0.0, 3000.0), ..KickDistribution::default() });
        let quiet = EnvConfig { kick: kicks, ..EnvConfig::default() };
        let noisy = EnvConfig { noise_std: [0.002, 0.01, 0.0, 0.0], phi_bias: 0.001, ..quiet.clone() };
        let kalman = KalmanSettings {
            process_noise: Matrix2::identity() * 1e-4,
            measurement_noise: Matrix2::from_diagonal(&nalgebra::Vector2::new(4e-6, 1e-4)),
        };
        let drawn = EnvConfig {
            noise_std_range: Some([(0.0, 0.004), (0.0, 0.02), (0.0, 0.0), (0.0, 0.0)]),
            phi_bias_range: Some((-0.002, 0.002)),
            ..quiet.clone()
        };
        let drawn_bias = EnvConfig { noise_std_range: None, ..drawn.clone() };
        let specs = [
            spec(quiet, None),
            spec(noisy.clone(), None),
            spec(noisy, Some(kalman)),
            spec(drawn.clone(), None),
            spec(drawn, Some(kalman)),
            spec(drawn_bias, None),
        ];
        for spec in specs {
            let picked = rollout(&spec, 1).unwrap();
            let baseline = on_baseline(|| rollout(&spec, 1).unwrap());
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&picked.states), bits(&baseline.states));
            assert_eq!(bits(&picked.measured), bits(&baseline.measured));
            assert_eq!(bits(&picked.estimated), bits(&baseline.estimated));
            assert_eq!(bits(&picked.currents), bits(&baseline.currents));
            assert_eq!((&picked.fell, &picked.fall_step), (&baseline.fell, &baseline.fall_step));
            assert_eq!(bits(&picked.cost), bits(&baseline.cost));
            let fell = picked.fell.iter().filter(|&&f| f).count();
            assert!(fell > 0 && fell < spec.initial_states.len(), "{fell} of the envs fell");
        }
    }

    #[test]
    fn actuated_envs_roll_out_in_the_driven_lanes_as_each_alone_does() {
        // Kicks inside the run and falls, under a fractional latency, the current loop and a
        // drawn bus: a rollout of 37 envs (the driven lanes, kicked periods one by one) against
        // each env's own rollout (the one-env path), and the baseline build against AVX2.
        use crate::plant::actuation::{Actuation, ASSUMED_CURRENT_TIME_CONSTANT};
        let kicks =
            Some(KickDistribution { start: (0.05, 0.5), magnitude: (0.0, 3000.0), ..KickDistribution::default() });
        let actuation = Actuation {
            delay_range: Some((0.0, 2.5)),
            time_constant: ASSUMED_CURRENT_TIME_CONSTANT,
            supply_voltage_range: Some((12.0, 24.0)),
            ..Actuation::default()
        };
        let config = EnvConfig { kick: kicks, actuation, ..EnvConfig::default() };
        assert!(config.lane_drive());
        let all = spec(config, None);
        let together = rollout(&all, 1).unwrap();
        let baseline = on_baseline(|| rollout(&all, 1).unwrap());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&together.states), bits(&baseline.states));
        assert_eq!(bits(&together.cost), bits(&baseline.cost));
        let (per_env, records) = (4 * (together.records + 1), together.records);
        for (i, start) in all.initial_states.iter().enumerate() {
            let one = RolloutSpec { initial_states: vec![*start], seed: all.seed + i as u64, ..all.clone() };
            let alone = rollout(&one, 1).unwrap();
            assert_eq!(bits(&alone.states), bits(&together.states[i * per_env..(i + 1) * per_env]), "env {i}");
            assert_eq!(bits(&alone.currents), bits(&together.currents[i * records..(i + 1) * records]), "env {i}");
            assert_eq!((alone.fell[0], alone.fall_step[0]), (together.fell[i], together.fall_step[i]), "env {i}");
            assert_eq!(alone.cost[0].to_bits(), together.cost[i].to_bits(), "env {i}");
        }
        let fell = together.fell.iter().filter(|&&f| f).count();
        assert!(fell > 0 && fell < all.initial_states.len(), "{fell} of the envs fell");
    }

    #[test]
    fn period_costs_added_chunk_by_chunk_are_the_rollouts_cost() {
        // Weighted, with falls: the costs of the recorded periods, added in chunks of 7
        // periods (as the evaluation harness adds its buffers), give the rollout's bits.
        let reward = crate::env::config::RewardWeights {
            state_weights: [2.0, 0.5, 3.0, 1.5],
            current_weight: 0.25,
            ..Default::default()
        };
        let spec = RolloutSpec { record_every: 1, ..spec(EnvConfig { reward, ..EnvConfig::default() }, None) };
        let result = rollout(&spec, 1).unwrap();
        let (n, steps) = (result.num_envs, result.records);
        let period_major = |k: usize| -> (Vec<State>, Vec<f64>, Vec<bool>) {
            let states = (0..n).map(|i| column4(&result.states, ((i * (steps + 1)) + k + 1) * 4)).collect();
            let currents = (0..n).map(|i| result.currents[i * steps + k]).collect();
            let counted = (0..n).map(|i| result.fall_step[i] < 0 || (k as i64) < result.fall_step[i]).collect();
            (states, currents, counted)
        };
        let mut costs = vec![0.0; n];
        for chunk in (0..steps).collect::<Vec<_>>().chunks(7) {
            let (mut states, mut currents, mut counted) = (Vec::new(), Vec::new(), Vec::new());
            for &k in chunk {
                let (s, u, c) = period_major(k);
                states.extend(s);
                currents.extend(u);
                counted.extend(c);
            }
            add_period_costs(&spec.config, &mut costs, &states, &currents, &counted);
        }
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&costs), bits(&result.cost));
        assert!(result.fell.iter().any(|&f| f) && costs.iter().all(|&c| c > 0.0));
    }

    fn column4(values: &[f64], at: usize) -> State {
        [values[at], values[at + 1], values[at + 2], values[at + 3]]
    }
}
