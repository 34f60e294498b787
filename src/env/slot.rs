//! One environment: its random generator, its episode and its plant state. The batch holds a
//! vector of these; the single env is a batch of one.

use rand::distr::{Distribution, StandardUniform};
use rand::SeedableRng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::config::EnvConfig;
use super::snapshot::SlotSnapshot;
use crate::dynamics::{Plant, State};
use crate::impulse::Impulse;
use crate::integrate::{control_step, Transition};
use crate::params::KrangParams;
use crate::saturation::saturate;

/// What a reset may fix instead of drawing it, for reproducible evaluation scenarios.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ResetOverrides {
    /// Exact starting state.
    pub initial_state: Option<State>,
    /// Exact kick: `Some(None)` for no kick at all, `Some(Some(k))` for the kick `k`.
    pub impulse: Option<Option<Impulse>>,
    /// Exact true parameters of the plant.
    pub params: Option<KrangParams>,
}

/// What an env reports besides its observation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepInfo {
    /// The true plant state `[φ, φ̇, x, ẋ]`.
    pub state: State,
    /// The applied current over the last period, A (0 after a reset).
    pub current: f64,
    /// The mean external force over the last period, N (0 after a reset).
    pub force: f64,
    /// Time since the episode started, s.
    pub time: f64,
    /// The step ended the episode because the physics diverged (see [`diverged`]): the state
    /// reported is the last one within bounds, and the step's reward is 0.
    pub diverged: bool,
}

/// Largest magnitude a state component may reach, in SI units (rad, rad/s, m, m/s): beyond it
/// the physics has diverged and the episode ends.
///
/// 1e30 is 30 orders of magnitude past anything the robot can do (so no real trajectory is
/// ever cut short) and 8 orders below float32's largest finite value (3.4e38), so that the
/// float32 observation of a state within the bound, noise and bias added, stays finite.
pub const DIVERGENCE_BOUND: f64 = 1e30;

/// Whether `state` has diverged: a component is NaN, infinite or beyond [`DIVERGENCE_BOUND`].
#[inline(always)]
pub fn diverged(state: &State) -> bool {
    // Written so that NaN (which fails every comparison) counts as diverged.
    !state.iter().all(|v| v.abs() <= DIVERGENCE_BOUND)
}

/// How a control period ends: see [`period_end`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PeriodEnd {
    /// The state kept: the one reached, or the one before where the reached one diverged.
    pub state: State,
    /// The period ends the episode: the body fell, the base left the track, or the physics
    /// diverged.
    pub terminated: bool,
    /// The reached state has [`diverged`].
    pub diverged: bool,
}

/// The end of a control period from `previous` to `reached`, the one rule of every path (the
/// envs' and the rollout's): a state that has [`diverged`] is not kept, so that the env holds
/// its last state within bounds and no NaN or infinity reaches a user; the episode terminates
/// past `phi_limit`, past `x_limit`, or on divergence.
#[inline(always)]
pub(crate) fn period_end(config: &EnvConfig, previous: &State, reached: &State) -> PeriodEnd {
    let diverged = diverged(reached);
    let state = if diverged { *previous } else { *reached };
    let [phi, _, x, _] = state;
    let terminated = diverged || phi.abs() > config.phi_limit || config.x_limit.is_some_and(|limit| x.abs() > limit);
    PeriodEnd { state, terminated, diverged }
}

/// One env's transition.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EnvStep {
    /// The measured state (noise and bias included), float64; the env casts it to float32.
    pub observation: State,
    /// The reward of the transition.
    pub reward: f64,
    /// The body fell, left the track or the physics diverged.
    pub terminated: bool,
    /// The step limit was reached.
    pub truncated: bool,
    /// True state, applied current and force, time.
    pub info: StepInfo,
}

/// What happens to an env whose episode ended (Gymnasium's `AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the end resets the env and returns its first observation, reward 0.
    NextStep,
    /// The step that ends an episode also resets the env; the ending observation and info
    /// are kept in [`EnvSlot::final_transition`].
    SameStep,
    /// Never: the caller resets ended envs.
    Disabled,
}

/// The running totals of a step over its control periods.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
struct PendingStep {
    /// Sum of the periods' rewards.
    reward: f64,
    /// The applied current of the last period, A.
    current: f64,
    /// The mean external force of the last period, N.
    force: f64,
    /// The last period terminated the episode.
    terminated: bool,
    /// The last period diverged (and so terminated the episode).
    diverged: bool,
}

/// One environment.
///
/// `repr(C)`, aligned to a cache line, with everything a noise-free step reads or writes in
/// its first two lines and the rest (the last noisy observation, the generator, the plant,
/// the ending transition) after them: a batch steps thousands of these per call, so the cache
/// lines a step touches per env bound its speed.
#[derive(Debug, Clone)]
#[repr(C, align(64))]
pub struct EnvSlot {
    state: State,
    /// Control periods of the episode so far, for the time.
    periods: u64,
    /// Env steps (decisions) of the episode so far, for truncation.
    steps: u64,
    /// What the current or last step accumulated over its control periods: with `state` and
    /// `periods`, the last info handed out.
    pending: PendingStep,
    /// The episode ended on the last step; under next-step autoreset the next step resets.
    done: bool,
    /// Under same-step autoreset, whether the last step ended an episode (then its last
    /// observation and info are in `final_transition`).
    has_final: bool,
    /// The plant is the config's nominal one (no randomisation, no override), so that a batch
    /// may use one shared copy of its constants.
    nominal_plant: bool,
    impulse: Option<Impulse>,
    /// Bumped whenever `plant` changes, so that a batch can cache the plant's constants.
    plant_version: u64,
    /// The last observation handed out, kept only under measurement noise (without it the
    /// observation is recomputed from the state: see [`EnvSlot::observation`]).
    last_observation: State,
    rng: Xoshiro256PlusPlus,
    /// The true plant of the current episode.
    plant: Box<Plant>,
    /// See `has_final`.
    final_transition: (State, StepInfo),
}

impl EnvSlot {
    /// A fresh env whose generator is seeded with `seed`; call [`EnvSlot::reset`] before use.
    pub fn new(seed: u64) -> Self {
        EnvSlot {
            state: [0.0; 4],
            periods: 0,
            steps: 0,
            plant_version: 0,
            done: true,
            has_final: false,
            nominal_plant: false,
            pending: PendingStep::default(),
            impulse: None,
            last_observation: [0.0; 4],
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            plant: Box::new(Plant::new(&KrangParams::default())),
            final_transition: ([0.0; 4], StepInfo::default()),
        }
    }

    /// Reseeds the generator; the next reset draws from the new stream.
    pub fn seed(&mut self, seed: u64) {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    }

    /// The true parameters of the current episode.
    pub fn params(&self) -> &KrangParams {
        self.plant.params()
    }

    /// The current episode's kick, if any.
    pub fn impulse(&self) -> Option<&Impulse> {
        self.impulse.as_ref()
    }

    /// The true plant state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The last observation this env handed out.
    pub fn observation(&self, config: &EnvConfig) -> State {
        if noisy(config) {
            self.last_observation
        } else {
            biased(config, self.state)
        }
    }

    /// The last observation and info this env handed out.
    pub fn last(&self, config: &EnvConfig) -> (State, StepInfo) {
        let PendingStep { current, force, diverged, .. } = self.pending;
        let info = StepInfo { state: self.state, current, force, time: self.time(config), diverged };
        (self.observation(config), info)
    }

    /// Under same-step autoreset: the ending observation and info, if the last step ended an
    /// episode.
    pub fn final_transition(&self) -> Option<&(State, StepInfo)> {
        self.has_final.then_some(&self.final_transition)
    }

    /// Whether the plant is the config's nominal one (see [`EnvSlot::lane_inputs`]).
    #[inline(always)]
    pub(crate) fn has_nominal_plant(&self) -> bool {
        self.nominal_plant
    }

    /// Time since the episode started, s.
    pub fn time(&self, config: &EnvConfig) -> f64 {
        // A multiple of the period, not a running sum, so that the time never drifts. Through
        // i64, which x86-64 converts in one instruction (u64 takes a branchy sequence): the
        // same value, as the count stays far below 2⁶³.
        (self.periods as i64) as f64 * config.stepper.control_period
    }

    /// Starts a new episode and returns its first observation and info.
    ///
    /// The draws always happen in the same order and number (parameters, starting state,
    /// kick), whatever the overrides fix, so that an override never shifts the random stream
    /// of later episodes.
    pub fn reset(&mut self, config: &EnvConfig, overrides: &ResetOverrides) -> (State, StepInfo) {
        let mut params = config.params;
        for range in &config.param_ranges {
            let factor = uniform(&mut self.rng, range.low, range.high);
            if let Ok(nominal) = params.get(&range.field) {
                // The field name was checked when the config was validated.
                let _ = params.set(&range.field, nominal * factor);
            }
        }
        let mut state = [0.0; 4];
        for (s, half_width) in state.iter_mut().zip(config.initial_state_range) {
            *s = uniform(&mut self.rng, -half_width, half_width);
        }
        let drawn_kick = self.draw_kick(config);
        *self.plant = Plant::new(&overrides.params.unwrap_or(params));
        self.plant_version = self.plant_version.wrapping_add(1);
        self.nominal_plant = overrides.params.is_none() && config.param_ranges.is_empty();
        self.state = overrides.initial_state.unwrap_or(state);
        self.impulse = overrides.impulse.unwrap_or(drawn_kick);
        self.steps = 0;
        self.periods = 0;
        self.done = false;
        self.pending = PendingStep::default();
        self.last_observation = self.measure(config, self.state);
        self.last(config)
    }

    fn draw_kick(&mut self, config: &EnvConfig) -> Option<Impulse> {
        let kick = config.kick?;
        let happens = uniform(&mut self.rng, 0.0, 1.0) < kick.probability;
        let magnitude = uniform(&mut self.rng, kick.magnitude.0, kick.magnitude.1);
        let negative = kick.random_sign && uniform(&mut self.rng, 0.0, 1.0) < 0.5;
        let start = uniform(&mut self.rng, kick.start.0, kick.start.1);
        happens.then_some(Impulse {
            force: if negative { -magnitude } else { magnitude },
            start,
            duration: kick.duration,
        })
    }

    /// Starts a step of a batch under `mode`: an env that ended under next-step autoreset is
    /// reset instead, and that reset's transition (reward 0) is returned; otherwise `None`,
    /// and the step runs through [`EnvSlot::advance_period`] and [`EnvSlot::finish_step`].
    #[inline(always)]
    pub(crate) fn begin_step(&mut self, config: &EnvConfig, mode: AutoresetMode) -> Option<EnvStep> {
        self.has_final = false;
        self.pending = PendingStep::default();
        if mode == AutoresetMode::NextStep && self.done {
            let (observation, info) = self.reset(config, &ResetOverrides::default());
            return Some(EnvStep { observation, info, ..EnvStep::default() });
        }
        None
    }

    /// Whether the coming control period is kick-free, so that a batch may integrate it for
    /// several envs at once through the lane kernel (see [`EnvSlot::lane_inputs`]).
    #[inline(always)]
    pub(crate) fn period_is_kick_free(&self, config: &EnvConfig) -> bool {
        self.impulse.is_none() || config.stepper.active_kick(self.time(config), self.impulse.as_ref()).is_none()
    }

    /// The state and applied current of the next control period under `command`; the plant
    /// is [`EnvSlot::plant`], or the config's nominal one where [`EnvSlot::has_nominal_plant`].
    #[inline(always)]
    pub(crate) fn lane_inputs(&self, config: &EnvConfig, command: f64) -> (&State, f64) {
        (&self.state, saturate(command, config.max_current))
    }

    /// The plant and its version (bumped whenever the plant changes, so that a batch can
    /// cache its constants).
    #[inline(always)]
    pub(crate) fn plant(&self) -> (&Plant, u64) {
        (&self.plant, self.plant_version)
    }

    /// Integrates one control period here (kick windows included) under `command`; returns
    /// whether the step goes on (see [`EnvSlot::end_period`]).
    #[inline(always)]
    pub(crate) fn advance_period(&mut self, config: &EnvConfig, command: f64) -> bool {
        let t0 = self.time(config);
        let transition = control_step(
            &self.plant,
            &config.stepper,
            config.max_current,
            &self.state,
            command,
            t0,
            self.impulse.as_ref(),
        );
        self.end_period(config, transition)
    }

    /// The bookkeeping of one control period once the plant has moved (here, or lane by lane
    /// in the batch's kernel with the very operations [`control_step`] performs): keeps the
    /// state, adds the period's reward and checks the end conditions. Returns whether the step
    /// goes on, i.e. the period did not terminate the episode.
    ///
    /// A state that has [`diverged`] (a huge kick or current without saturation) is not
    /// stored: the env keeps its last state within bounds, the period's reward is 0 and the
    /// episode terminates with `diverged` set, so that no NaN or infinity reaches a user.
    #[inline(always)]
    pub(crate) fn end_period(&mut self, config: &EnvConfig, transition: Transition) -> bool {
        let PeriodEnd { state, terminated, diverged } = period_end(config, &self.state, &transition.state);
        self.state = state;
        self.periods += 1;
        let pending = &mut self.pending;
        let reward = config.reward.reward(&state, transition.current);
        pending.reward += if diverged { 0.0 } else { reward };
        pending.current = transition.current;
        pending.force = transition.force;
        pending.terminated = terminated;
        pending.diverged = diverged;
        !terminated
    }

    /// Ends a step whose control periods have run: counts the decision, checks truncation,
    /// measures the state once and, under same-step autoreset, resets an env whose episode
    /// ended (keeping the ending transition in [`EnvSlot::final_transition`]).
    #[inline(always)]
    pub(crate) fn finish_step(&mut self, config: &EnvConfig, mode: AutoresetMode) -> EnvStep {
        self.finish_step_measured(config, mode, noisy(config))
    }

    /// [`EnvSlot::finish_step`] with `noisy(config)` worked out by the caller, once for a
    /// whole batch instead of once per env.
    #[inline(always)]
    pub(crate) fn finish_step_measured(&mut self, config: &EnvConfig, mode: AutoresetMode, noisy: bool) -> EnvStep {
        // Field by field: a copy of the whole struct reads it in 16-byte loads across the
        // 8-byte stores `end_period` just made, which the CPU cannot forward (a stall that
        // cost a tenth of a batch step's bookkeeping).
        let pending = &self.pending;
        let (reward, current, force) = (pending.reward, pending.current, pending.force);
        let (terminated, diverged) = (pending.terminated, pending.diverged);
        let state = self.state;
        self.steps += 1;
        let truncated = config.max_episode_steps.is_some_and(|limit| self.steps >= limit);
        self.done = terminated || truncated;
        let info = StepInfo { state, current, force, time: self.time(config), diverged };
        let observation = if noisy { self.measure(config, state) } else { biased(config, state) };
        if noisy {
            self.last_observation = observation;
        }
        let mut result = EnvStep { observation, reward, terminated, truncated, info };
        if mode == AutoresetMode::SameStep && self.done {
            self.has_final = true;
            self.final_transition = (observation, info);
            let (observation, info) = self.reset(config, &ResetOverrides::default());
            result.observation = observation;
            result.info = info;
        }
        result
    }

    /// One step of this env alone under `mode`: the commanded current (A, saturated here) held
    /// for `action_repeat` control periods, stopping at the first that terminates. An env
    /// that ended is reset on the next step (next-step), on the same step (same-step, keeping
    /// the ending transition) or never.
    pub fn step_autoreset(&mut self, config: &EnvConfig, mode: AutoresetMode, command: f64) -> EnvStep {
        if let Some(reset) = self.begin_step(config, mode) {
            return reset;
        }
        for _ in 0..config.action_repeat {
            if !self.advance_period(config, command) {
                break;
            }
        }
        self.finish_step(config, mode)
    }

    /// The measured state: truth plus Gaussian noise (components with a non-zero std only, in
    /// index order) plus the bias on φ.
    #[inline(always)]
    pub(crate) fn measure(&mut self, config: &EnvConfig, state: State) -> State {
        let mut measured = state;
        for (m, std) in measured.iter_mut().zip(config.noise_std) {
            if std > 0.0 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *m += std * z;
            }
        }
        biased(config, measured)
    }
}

/// Whether the config measures with noise (then an observation must be stored, not recomputed).
#[inline(always)]
pub(crate) fn noisy(config: &EnvConfig) -> bool {
    config.noise_std.iter().any(|&std| std > 0.0)
}

/// `state` with the bias on φ added: the whole measurement without noise.
#[inline(always)]
pub(crate) fn biased(config: &EnvConfig, mut state: State) -> State {
    state[0] += config.phi_bias;
    state
}

/// A uniform draw on `[low, high]`; a degenerate range still consumes one draw so that the
/// stream stays aligned whatever the config.
fn uniform(rng: &mut Xoshiro256PlusPlus, low: f64, high: f64) -> f64 {
    let unit: f64 = StandardUniform.sample(rng);
    low + (high - low) * unit
}

impl EnvSlot {
    /// Everything this env carries from one step to the next (see [`super::snapshot`]).
    pub fn snapshot(&self, config: &EnvConfig) -> SlotSnapshot {
        SlotSnapshot {
            rng: self.rng.state(),
            params: *self.plant.params(),
            state: self.state,
            impulse: self.impulse,
            steps: self.steps,
            periods: self.periods,
            done: self.done,
            last: self.last(config),
            final_transition: self.final_transition().copied(),
        }
    }

    /// Puts this env where `snapshot` was taken under `config`: it then continues
    /// bit-identically.
    pub fn restore(&mut self, config: &EnvConfig, snapshot: &SlotSnapshot) {
        self.rng = Xoshiro256PlusPlus::from_seed(snapshot.rng);
        *self.plant = Plant::new(&snapshot.params);
        self.nominal_plant = snapshot.params == config.params;
        // A new version, so that a batch recomputes its cached constants of this plant.
        self.plant_version = self.plant_version.wrapping_add(1);
        self.state = snapshot.state;
        self.impulse = snapshot.impulse;
        self.steps = snapshot.steps;
        self.periods = snapshot.periods;
        // What `last` reads back: the last period's current, force and divergence (the
        // reward and termination of a step are summed afresh by the next one).
        let (observation, info) = snapshot.last;
        self.pending =
            PendingStep { current: info.current, force: info.force, diverged: info.diverged, ..Default::default() };
        self.last_observation = observation;
        self.done = snapshot.done;
        self.has_final = snapshot.final_transition.is_some();
        self.final_transition = snapshot.final_transition.unwrap_or(([0.0; 4], StepInfo::default()));
    }
}
