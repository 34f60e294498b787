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
}

/// One env's transition.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EnvStep {
    /// The measured state (noise and bias included), float64; the env casts it to float32.
    pub observation: State,
    /// The reward of the transition.
    pub reward: f64,
    /// The body fell, left the track or the state stopped being finite.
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
struct PendingStep {
    /// Sum of the periods' rewards.
    reward: f64,
    /// The applied current of the last period, A.
    current: f64,
    /// The mean external force of the last period, N.
    force: f64,
    /// The last period terminated the episode.
    terminated: bool,
}

/// One environment.
#[derive(Debug, Clone)]
pub struct EnvSlot {
    rng: Xoshiro256PlusPlus,
    /// The true plant of the current episode.
    plant: Plant,
    /// Bumped whenever `plant` changes, so that a batch can cache the plant's constants.
    plant_version: u64,
    state: State,
    impulse: Option<Impulse>,
    /// Env steps (decisions) of the episode so far, for truncation.
    steps: u64,
    /// Control periods of the episode so far, for the time.
    periods: u64,
    /// What the step under way has accumulated over its control periods.
    pending: PendingStep,
    /// The episode ended on the last step; under next-step autoreset the next step resets.
    done: bool,
    /// The last observation and info handed out, for batch resets that leave this env alone.
    last: (State, StepInfo),
    /// Under same-step autoreset, the last observation and info of the episode that the last
    /// step ended (the step itself returned the new episode's first ones).
    final_transition: Option<(State, StepInfo)>,
}

impl EnvSlot {
    /// A fresh env whose generator is seeded with `seed`; call [`EnvSlot::reset`] before use.
    pub fn new(seed: u64) -> Self {
        EnvSlot {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            plant: Plant::new(&KrangParams::default()),
            plant_version: 0,
            state: [0.0; 4],
            impulse: None,
            steps: 0,
            periods: 0,
            pending: PendingStep::default(),
            done: true,
            last: ([0.0; 4], StepInfo::default()),
            final_transition: None,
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

    /// The last observation and info this env handed out.
    pub fn last(&self) -> &(State, StepInfo) {
        &self.last
    }

    /// Under same-step autoreset: the ending observation and info, if the last step ended an
    /// episode.
    pub fn final_transition(&self) -> Option<&(State, StepInfo)> {
        self.final_transition.as_ref()
    }

    /// Time since the episode started, s.
    pub fn time(&self, config: &EnvConfig) -> f64 {
        // A multiple of the period, not a running sum, so that the time never drifts.
        self.periods as f64 * config.stepper.control_period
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
        self.plant = Plant::new(&overrides.params.unwrap_or(params));
        self.plant_version = self.plant_version.wrapping_add(1);
        self.state = overrides.initial_state.unwrap_or(state);
        self.impulse = overrides.impulse.unwrap_or(drawn_kick);
        self.steps = 0;
        self.periods = 0;
        self.done = false;
        let info = StepInfo { state: self.state, current: 0.0, force: 0.0, time: 0.0 };
        self.last = (self.measure(config, self.state), info);
        self.last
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
        self.final_transition = None;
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
        config.stepper.active_kick(self.time(config), self.impulse.as_ref()).is_none()
    }

    /// The plant (and its version: see `plant_version`), state and applied current of the
    /// next control period under `command`.
    #[inline(always)]
    pub(crate) fn lane_inputs(&self, config: &EnvConfig, command: f64) -> (&Plant, u64, &State, f64) {
        (&self.plant, self.plant_version, &self.state, saturate(command, config.max_current))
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
    /// state, adds the period's reward and checks termination. Returns whether the step goes
    /// on, i.e. the period did not terminate the episode.
    ///
    /// A state that stops being finite (only possible without saturation and with an absurd
    /// command) is not stored: the env keeps its last finite state and terminates, so that no
    /// NaN reaches a user.
    #[inline(always)]
    pub(crate) fn end_period(&mut self, config: &EnvConfig, transition: Transition) -> bool {
        let finite = transition.state.iter().all(|v| v.is_finite());
        // Kept in a local (not re-read from `self`) to spare the hot batch loop the reloads.
        let state = if finite { transition.state } else { self.state };
        self.state = state;
        self.periods += 1;
        let [phi, _, x, _] = state;
        let terminated = !finite || phi.abs() > config.phi_limit || config.x_limit.is_some_and(|limit| x.abs() > limit);
        let pending = &mut self.pending;
        pending.reward += config.reward.reward(&state, transition.current);
        pending.current = transition.current;
        pending.force = transition.force;
        pending.terminated = terminated;
        !terminated
    }

    /// Ends a step whose control periods have run: counts the decision, checks truncation,
    /// measures the state once and, under same-step autoreset, resets an env whose episode
    /// ended (keeping the ending transition in [`EnvSlot::final_transition`]).
    #[inline(always)]
    pub(crate) fn finish_step(&mut self, config: &EnvConfig, mode: AutoresetMode) -> EnvStep {
        let PendingStep { reward, current, force, terminated } = self.pending;
        let state = self.state;
        self.steps += 1;
        let truncated = config.max_episode_steps.is_some_and(|limit| self.steps >= limit);
        self.done = terminated || truncated;
        let info = StepInfo { state, current, force, time: self.time(config) };
        let observation = self.measure(config, state);
        self.last = (observation, info);
        let mut result = EnvStep { observation, reward, terminated, truncated, info };
        if mode == AutoresetMode::SameStep && self.done {
            self.final_transition = Some((observation, info));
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
    fn measure(&mut self, config: &EnvConfig, state: State) -> State {
        let mut measured = state;
        for (m, std) in measured.iter_mut().zip(config.noise_std) {
            if std > 0.0 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *m += std * z;
            }
        }
        measured[0] += config.phi_bias;
        measured
    }
}

/// A uniform draw on `[low, high]`; a degenerate range still consumes one draw so that the
/// stream stays aligned whatever the config.
fn uniform(rng: &mut Xoshiro256PlusPlus, low: f64, high: f64) -> f64 {
    let unit: f64 = StandardUniform.sample(rng);
    low + (high - low) * unit
}

impl EnvSlot {
    /// Everything this env carries from one step to the next (see [`super::snapshot`]).
    pub fn snapshot(&self) -> SlotSnapshot {
        SlotSnapshot {
            rng: self.rng.state(),
            params: *self.plant.params(),
            state: self.state,
            impulse: self.impulse,
            steps: self.steps,
            periods: self.periods,
            done: self.done,
            last: self.last,
            final_transition: self.final_transition,
        }
    }

    /// Puts this env where `snapshot` was taken: it then continues bit-identically.
    pub fn restore(&mut self, snapshot: &SlotSnapshot) {
        self.rng = Xoshiro256PlusPlus::from_seed(snapshot.rng);
        self.plant = Plant::new(&snapshot.params);
        // A new version, so that a batch recomputes its cached constants of this plant.
        self.plant_version = self.plant_version.wrapping_add(1);
        self.state = snapshot.state;
        self.impulse = snapshot.impulse;
        self.steps = snapshot.steps;
        self.periods = snapshot.periods;
        self.pending = PendingStep::default();
        self.done = snapshot.done;
        self.last = snapshot.last;
        self.final_transition = snapshot.final_transition;
    }
}
