//! One environment: its [`Episode`] (plant state, clocks, step totals), which a batch keeps
//! lane by lane, and its [`EnvSlot`] (random generator, plant, kick), which a batch keeps in
//! a vector; the rules of a step for one env at a time. The single env is a batch of one.

// Why one long file: one env's episode and the rules of its step, for one env and for eight in
// lanes, which must agree bit for bit and are kept side by side.

use rand::distr::{Distribution, StandardUniform};
use rand::SeedableRng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::config::EnvConfig;
use super::sensors::{SensorState, WheelRadii};
use super::snapshot::SlotSnapshot;
use crate::kernel::lanes::LaneState;
use crate::plant::actuation::{Actuator, Held, Motor};
use crate::plant::dynamics::{Plant, State};
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::plant::saturation::saturate;
use crate::sim::backlash::Gear;
use crate::sim::integrate::{control_step, Transition};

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
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct PendingStep {
    /// Sum of the periods' rewards.
    pub reward: f64,
    /// The applied current of the last period, A.
    pub current: f64,
    /// The mean external force of the last period, N.
    pub force: f64,
    /// The last period terminated the episode.
    pub terminated: bool,
    /// The last period diverged (and so terminated the episode).
    pub diverged: bool,
}

/// The part of an env that every step reads and writes: the plant state, the episode's
/// clocks, the running totals of the step and a few flags.
///
/// A batch keeps these lane by lane, in the layout the lane kernel reads
/// (`EpisodeLanes`), so that a step streams through contiguous
/// arrays; this is one env's, for the paths that handle one env at a time (resets, kicked
/// periods, snapshots, a single env).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// The true plant state `[φ, φ̇, x, ẋ]`.
    pub(crate) state: State,
    /// Control periods of the episode so far, for the time.
    pub(crate) periods: u64,
    /// Env steps (decisions) of the episode so far, for truncation.
    pub(crate) steps: u64,
    /// What the current or last step accumulated over its control periods: with `state` and
    /// `periods`, the last info handed out.
    pub(crate) pending: PendingStep,
    /// The episode ended on the last step; under next-step autoreset the next step resets.
    pub(crate) done: bool,
    /// Under same-step autoreset, whether the last step ended an episode (then its last
    /// observation and info are in the slot's final transition).
    pub(crate) has_final: bool,
    /// The plant is the config's nominal one (no randomisation, no override), so that a batch
    /// may use one shared copy of its constants.
    pub(crate) nominal_plant: bool,
}

impl Default for Episode {
    /// Before the first reset: ended, so that next-step autoreset resets it on a first step.
    fn default() -> Self {
        Episode {
            state: [0.0; 4],
            periods: 0,
            steps: 0,
            pending: PendingStep::default(),
            done: true,
            has_final: false,
            nominal_plant: false,
        }
    }
}

impl Episode {
    /// The true plant state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Time since the episode started, s.
    pub fn time(&self, config: &EnvConfig) -> f64 {
        period_time(self.periods, config)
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
}

/// The time after `periods` control periods, s: a multiple of the period, not a running sum,
/// so that the time never drifts. Through i64, which x86-64 converts in one instruction (u64
/// takes a branchy sequence): the same value, as the count stays far below 2⁶³.
#[inline(always)]
pub(crate) fn period_time(periods: u64, config: &EnvConfig) -> f64 {
    (periods as i64) as f64 * config.stepper.control_period
}

/// [`period_time`] lane by lane, with the same values. x86-64 before AVX-512 has no vector
/// conversion of 64-bit integers, so a count below 2⁵² (every count a run reaches: 2⁵²
/// periods of 2 ms are 285,000 years) is converted exactly by placing it in the mantissa of
/// 2⁵² and subtracting 2⁵², which vectorises; larger counts take the cast.
#[inline(always)]
pub(crate) fn period_time_lanes<const L: usize>(periods: &[u64; L], config: &EnvConfig) -> [f64; L] {
    const TWO_52: f64 = 4_503_599_627_370_496.0;
    let mut time = [0.0; L];
    if periods.iter().fold(true, |small, &p| small & (p < 1 << 52)) {
        for l in 0..L {
            time[l] = (f64::from_bits(TWO_52.to_bits() | periods[l]) - TWO_52) * config.stepper.control_period;
        }
    } else {
        for l in 0..L {
            time[l] = period_time(periods[l], config);
        }
    }
    time
}

/// What one env keeps besides its [`Episode`]: the random generator, the plant, the kick,
/// the last noisy observation and the ending transition of same-step autoreset.
///
/// A batch holds a vector of these beside its episode lanes; a step reads one only where
/// an env needs more than the lanes (a reset, a kicked period, a noisy measurement, a plant
/// that changed).
#[derive(Debug, Clone)]
pub struct EnvSlot {
    rng: Xoshiro256PlusPlus,
    /// The true plant of the current episode.
    plant: Box<Plant>,
    /// Bumped whenever `plant` changes, so that a batch can cache the plant's constants.
    plant_version: u64,
    impulse: Option<Impulse>,
    /// The last observation handed out, kept only under measurement noise (without it the
    /// observation is recomputed from the state: see [`EnvSlot::observation`]).
    last_observation: State,
    /// The ending transition, valid where the episode's `has_final` is set.
    final_transition: (State, StepInfo),
    /// The episode's noise std per component, drawn at reset; read only where the config
    /// has a `noise_std_range` (see [`EnvSlot::noise_std`]).
    noise_std: State,
    /// The episode's bias on φ, rad, drawn at reset; read only where the config has a
    /// `phi_bias_range` (see [`EnvSlot::phi_bias`]).
    phi_bias: f64,
    /// The sensors between the state and the observation; read only where the config has
    /// them on (see [`EnvSlot::sense`]).
    sensors: SensorState,
    /// The latency, current loop and bus of the episode; idle unless the config has
    /// actuation options.
    actuator: Actuator,
    /// The gear's dead band and its states; idle unless the config has backlash.
    gear: Gear,
}

impl EnvSlot {
    /// A fresh env whose generator is seeded with `seed`, with [`Episode::default`] as its
    /// episode; call [`EnvSlot::reset`] before use.
    pub fn new(seed: u64) -> Self {
        let rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        EnvSlot {
            plant_version: 0,
            impulse: None,
            last_observation: [0.0; 4],
            plant: Box::new(Plant::new(&KrangParams::default())),
            final_transition: ([0.0; 4], StepInfo::default()),
            noise_std: [0.0; 4],
            phi_bias: 0.0,
            sensors: SensorState::new(&rng),
            rng,
            actuator: Actuator::default(),
            gear: Gear::default(),
        }
    }

    /// Reseeds the generator; the next reset draws from the new stream.
    pub fn seed(&mut self, seed: u64) {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self.sensors.seed(&self.rng);
    }

    /// The true parameters of the current episode.
    pub fn params(&self) -> &KrangParams {
        self.plant.params()
    }

    /// The current episode's kick, if any.
    pub fn impulse(&self) -> Option<&Impulse> {
        self.impulse.as_ref()
    }

    /// The current episode's standard deviation of the measurement noise per component:
    /// the config's `noise_std`, or the one drawn at reset from its `noise_std_range`.
    #[inline(always)]
    pub fn noise_std(&self, config: &EnvConfig) -> State {
        if config.noise_std_range.is_some() {
            self.noise_std
        } else {
            config.noise_std
        }
    }

    /// The current episode's bias on the measured φ, rad: the config's `phi_bias`, or the one
    /// drawn at reset from its `phi_bias_range`.
    #[inline(always)]
    pub fn phi_bias(&self, config: &EnvConfig) -> f64 {
        if config.phi_bias_range.is_some() {
            self.phi_bias
        } else {
            config.phi_bias
        }
    }

    /// `state` with this episode's bias on φ added: the whole measurement without noise.
    #[inline(always)]
    pub(crate) fn biased(&self, config: &EnvConfig, mut state: State) -> State {
        state[0] += self.phi_bias(config);
        state
    }

    /// The last observation this env handed out, in `episode`.
    pub fn observation(&self, config: &EnvConfig, episode: &Episode) -> State {
        if noisy(config) || config.sensor.active() {
            self.last_observation
        } else {
            self.biased(config, episode.state)
        }
    }

    /// The last observation and info this env handed out, in `episode`.
    pub fn last(&self, config: &EnvConfig, episode: &Episode) -> (State, StepInfo) {
        let PendingStep { current, force, diverged, .. } = episode.pending;
        let info = StepInfo { state: episode.state, current, force, time: episode.time(config), diverged };
        (self.observation(config, episode), info)
    }

    /// Under same-step autoreset: the ending observation and info, if the last step of
    /// `episode` ended one.
    pub fn final_transition(&self, episode: &Episode) -> Option<&(State, StepInfo)> {
        episode.has_final.then_some(&self.final_transition)
    }

    /// Starts a new episode in `episode` and returns its first observation and info.
    ///
    /// The draws always happen in the same order and number (parameters, starting state,
    /// kick, then the noise stds and the bias where the config has their ranges), whatever
    /// the overrides fix, so that an override never shifts the random stream of later
    /// episodes. A config without those ranges draws nothing more than before they existed,
    /// so its streams are unchanged.
    pub fn reset(
        &mut self,
        config: &EnvConfig,
        episode: &mut Episode,
        overrides: &ResetOverrides,
    ) -> (State, StepInfo) {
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
        if let Some(ranges) = &config.noise_std_range {
            for (std, &(low, high)) in self.noise_std.iter_mut().zip(ranges) {
                *std = uniform(&mut self.rng, low, high);
            }
        }
        if let Some((low, high)) = config.phi_bias_range {
            self.phi_bias = uniform(&mut self.rng, low, high);
        }
        self.reset_actuator(config);
        let width = self.draw_backlash(config);
        *self.plant = Plant::new(&overrides.params.unwrap_or(params));
        self.plant_version = self.plant_version.wrapping_add(1);
        self.impulse = overrides.impulse.unwrap_or(drawn_kick);
        *episode = Episode {
            state: overrides.initial_state.unwrap_or(state),
            periods: 0,
            steps: 0,
            pending: PendingStep::default(),
            done: false,
            has_final: episode.has_final,
            nominal_plant: overrides.params.is_none() && config.param_ranges.is_empty(),
        };
        self.gear = if config.backlash.is_on() {
            Gear::reset(width, self.plant.params(), &episode.state)
        } else {
            Gear::default()
        };
        let sample = if config.sensor.active() {
            self.sensors.reset(&config.sensor, self.wheel_radii(config), &episode.state)
        } else {
            episode.state
        };
        self.last_observation = self.measure(config, sample);
        self.last(config, episode)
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

    /// The plant and its version (bumped whenever the plant changes, so that a batch can
    /// cache its constants).
    #[inline(always)]
    pub(crate) fn plant(&self) -> (&Plant, u64) {
        (&self.plant, self.plant_version)
    }

    /// Integrates one control period of `episode` here (kick windows included) under
    /// `command`; returns whether the step goes on (see [`Episode::end_period`]).
    pub(crate) fn advance_period(&mut self, config: &EnvConfig, episode: &mut Episode, command: f64) -> bool {
        if !config.ideal_drive() {
            let transition = self.drive_period(config, &episode.state, command, episode.time(config));
            return episode.end_period(config, transition);
        }
        self.hold_period(config, episode, command)
    }

    /// [`EnvSlot::advance_period`] of the plain task: `command` held over the period, past
    /// any actuator (the batch's path for a command that [`EnvSlot::arriving_command`] gave).
    pub(crate) fn hold_period(&self, config: &EnvConfig, episode: &mut Episode, command: f64) -> bool {
        let transition = control_step(
            &self.plant,
            &config.stepper,
            config.max_current,
            &episode.state,
            command,
            episode.time(config),
            self.impulse.as_ref(),
        );
        episode.end_period(config, transition)
    }

    /// One control period from `state` at time `t0` under `command` through this env's
    /// actuator (the config has actuation options): the command saturated, delayed, tracked
    /// by the current loop and bounded by the bus. The transition's current is the one
    /// applied at the period's end.
    pub(crate) fn drive_period(&mut self, config: &EnvConfig, state: &State, command: f64, t0: f64) -> Transition {
        let held = self.actuator.push(saturate(command, config.max_current), config.stepper.control_period);
        let motor = self.actuator.motor(&config.actuation, self.plant.params());
        let (state, force, loop_current, current) = if config.backlash.is_on() {
            config.stepper.advance_geared(
                &self.plant,
                state,
                &mut self.gear,
                &held,
                motor.as_ref(),
                self.actuator.loop_current,
                t0,
                self.impulse.as_ref(),
            )
        } else {
            config.stepper.advance_driven(
                &self.plant,
                state,
                &held,
                motor.as_ref(),
                self.actuator.loop_current,
                t0,
                self.impulse.as_ref(),
            )
        };
        self.actuator.loop_current = loop_current;
        Transition { state, current, force }
    }

    /// The lane kernel's side of [`EnvSlot::drive_period`] (no backlash, no kick in the
    /// period): takes the `command` of a new period and returns what the period holds and the
    /// current loop's current at the start. The episode's motor is [`EnvSlot::motor`].
    #[inline(always)]
    pub(crate) fn drive_inputs(&mut self, config: &EnvConfig, command: f64) -> (Held, f64) {
        let held = self.actuator.push(saturate(command, config.max_current), config.stepper.control_period);
        (held, self.actuator.loop_current)
    }

    /// The episode's motor, if the task has one: its constants change only with the plant's
    /// version (a reset draws the bus voltage and the plant together, a restore sets both),
    /// so a batch may keep them per version as it keeps the plant's.
    pub(crate) fn motor(&self, config: &EnvConfig) -> Option<Motor> {
        self.actuator.motor(&config.actuation, self.plant.params())
    }

    /// Ends a period the lane kernel drove (see [`EnvSlot::drive_inputs`]): the loop's current
    /// at its end, as [`EnvSlot::drive_period`] keeps it.
    #[inline(always)]
    pub(crate) fn set_loop_current(&mut self, loop_current: f64) {
        self.actuator.loop_current = loop_current;
    }

    /// Under a whole-period latency alone ([`Actuation::whole_delay_only`]), takes the
    /// `command` of a new period and returns the saturated command that arrives in it: the
    /// period is then the plain task's under that command, to the bit (see
    /// [`Stepper::advance_driven`](crate::sim::integrate::Stepper::advance_driven)).
    ///
    /// [`Actuation::whole_delay_only`]: crate::plant::actuation::Actuation::whole_delay_only
    #[inline(always)]
    pub(crate) fn arriving_command(&mut self, config: &EnvConfig, command: f64) -> f64 {
        self.actuator.push(saturate(command, config.max_current), config.stepper.control_period).later
    }

    /// Draws the episode's latency and bus voltage where the config has their ranges (after
    /// every other draw, so that a task without them keeps its streams) and empties the
    /// actuator.
    fn reset_actuator(&mut self, config: &EnvConfig) {
        let a = &config.actuation;
        if a.is_ideal() {
            return;
        }
        let delay = a.delay_range.map_or(a.delay, |(low, high)| uniform(&mut self.rng, low, high));
        let voltage = a
            .supply_voltage_range
            .map_or(a.supply_voltage.unwrap_or(0.0), |(low, high)| uniform(&mut self.rng, low, high));
        self.actuator.reset(a, delay, voltage);
    }

    /// Draws the episode's dead band where the config has a `backlash_range`, after every
    /// other draw (the actuator's included), so that a task without it keeps its streams;
    /// returns the episode's width.
    fn draw_backlash(&mut self, config: &EnvConfig) -> f64 {
        let b = &config.backlash;
        // `min`: rounding never puts the width past the range's end, where a restore checks it.
        b.width_range.map_or(b.width, |(low, high)| uniform(&mut self.rng, low, high).min(high))
    }

    /// Whether `snapshot`'s gear fits `config`: no backlash where the config has none, else a
    /// width the config can give, or the idle gear of an env never reset (which its first
    /// step resets).
    pub(crate) fn gear_fits(config: &EnvConfig, snapshot: &SlotSnapshot) -> bool {
        let b = &config.backlash;
        let g = &snapshot.gear;
        let never_reset = snapshot.done && snapshot.periods == 0 && snapshot.steps == 0;
        match b.width_range {
            _ if never_reset && *g == Gear::default() => true,
            _ if !b.is_on() => *g == Gear::default(),
            None => g.width == b.width,
            Some((low, high)) => low <= g.width && g.width <= high,
        }
    }

    /// The current episode's dead band, rad (the config's `backlash`, or the one drawn from
    /// its `backlash_range`); 0 without backlash.
    pub fn backlash(&self, config: &EnvConfig) -> f64 {
        if config.backlash.width_range.is_some() {
            self.gear.width
        } else {
            config.backlash.width
        }
    }

    /// The gear's state: the gap, the rotor's speed and the contact (a default, idle gear
    /// without backlash).
    pub fn gear(&self) -> &Gear {
        &self.gear
    }

    /// Whether `snapshot`'s actuator fits `config` (its command history has the length the
    /// config's latency keeps), so that a restored env continues as it would have.
    pub(crate) fn actuator_fits(config: &EnvConfig, snapshot: &SlotSnapshot) -> bool {
        snapshot.actuator.history.len() == config.actuation.kept_commands()
    }

    /// Reserves this env's command history for `config`, so that its resets do not allocate.
    pub(crate) fn reserve_actuator(&mut self, config: &EnvConfig) -> crate::runtime::error::Result<()> {
        self.actuator.reserve(&config.actuation)
    }

    /// The current episode's latency, control periods (the config's `action_delay`, or the
    /// one drawn from its `action_delay_range`).
    pub fn action_delay(&self, config: &EnvConfig) -> f64 {
        if config.actuation.delay_range.is_some() {
            self.actuator.delay
        } else {
            config.actuation.delay
        }
    }

    /// The current episode's bus voltage, V (the config's `supply_voltage`, or the one drawn
    /// from its `supply_voltage_range`); `None` without a voltage limit.
    pub fn supply_voltage(&self, config: &EnvConfig) -> Option<f64> {
        if config.actuation.supply_voltage_range.is_some() {
            Some(self.actuator.voltage)
        } else {
            config.actuation.supply_voltage
        }
    }

    /// Same-step autoreset of an env whose step just ended its episode with `ending` (the
    /// observation and info it would have returned): keeps `ending` for
    /// [`EnvSlot::final_transition`], resets, and returns the new episode's observation and info.
    pub(crate) fn end_episode(
        &mut self,
        config: &EnvConfig,
        episode: &mut Episode,
        ending: (State, StepInfo),
    ) -> (State, StepInfo) {
        self.final_transition = ending;
        episode.has_final = true;
        self.reset(config, episode, &ResetOverrides::default())
    }

    /// The measured state: truth plus Gaussian noise (components with a non-zero std only, in
    /// index order) plus the bias on φ, with this episode's std and bias.
    #[inline(always)]
    pub(crate) fn measure(&mut self, config: &EnvConfig, state: State) -> State {
        let mut measured = state;
        for (m, std) in measured.iter_mut().zip(self.noise_std(config)) {
            if std > 0.0 {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *m += std * z;
            }
        }
        self.biased(config, measured)
    }

    /// Under a sensor model: samples `state`, the state at the end of the episode's
    /// `periods`-th control period, where that period ends on a sample.
    #[inline(always)]
    pub(crate) fn sense(&mut self, config: &EnvConfig, periods: u64, state: &State) {
        let model = &config.sensor;
        if model.samples_at(periods) {
            let interval = model.interval(config.stepper.control_period);
            self.sensors.sample(model, interval, self.wheel_radii(config), state);
        }
    }

    /// The episode's true wheel radius and the config's nominal one.
    #[inline(always)]
    fn wheel_radii(&self, config: &EnvConfig) -> WheelRadii {
        WheelRadii { actual: self.plant.params().wheel_radius, nominal: config.params.wheel_radius }
    }

    /// Under a sensor model: the observation at the end of a step, the newest sample measured
    /// (noise and bias on top, from the main generator as without sensors) where it is new,
    /// else the last observation held.
    #[inline(always)]
    pub(crate) fn sensed_observation(&mut self, config: &EnvConfig) -> State {
        let (sample, fresh) = self.sensors.take();
        if fresh {
            self.last_observation = self.measure(config, sample);
        }
        self.last_observation
    }

    /// Under measurement noise, records `observation` as the last one handed out (a batch that
    /// measured it itself).
    #[inline(always)]
    pub(crate) fn set_last_observation(&mut self, observation: State) {
        self.last_observation = observation;
    }
}

/// Whether the config measures with noise (then an observation must be stored, not
/// recomputed): a non-zero `noise_std`, or a `noise_std_range` that can draw one.
#[inline(always)]
pub(crate) fn noisy(config: &EnvConfig) -> bool {
    config.noise_std.iter().any(|&std| std > 0.0)
        || config.noise_std_range.is_some_and(|ranges| ranges.iter().any(|&(_, high)| high > 0.0))
}

/// [`EnvSlot::biased`] for the states of `L` envs at once, in place, where the config fixes
/// the bias (no `phi_bias_range`): one value for every lane.
#[inline(always)]
pub(crate) fn biased_lanes<const L: usize>(config: &EnvConfig, states: &mut LaneState<L>) {
    for phi in states[0].iter_mut() {
        *phi += config.phi_bias;
    }
}

/// [`EnvSlot::biased`] for the states of `slots` (lanes `0..slots.len()`), in place, each
/// with its own episode's bias: the measurement without noise under a `phi_bias_range`.
#[inline(always)]
pub(crate) fn biased_slots<const L: usize>(config: &EnvConfig, slots: &[EnvSlot], states: &mut LaneState<L>) {
    for (phi, slot) in states[0].iter_mut().zip(slots) {
        *phi += slot.phi_bias(config);
    }
}

/// A uniform draw on `[low, high]`; a degenerate range still consumes one draw so that the
/// stream stays aligned whatever the config.
fn uniform(rng: &mut Xoshiro256PlusPlus, low: f64, high: f64) -> f64 {
    let unit: f64 = StandardUniform.sample(rng);
    low + (high - low) * unit
}

impl EnvSlot {
    /// Everything this env carries from one step to the next, with its `episode` (see
    /// [`super::snapshot`]).
    pub fn snapshot(&self, config: &EnvConfig, episode: &Episode) -> SlotSnapshot {
        SlotSnapshot {
            rng: self.rng.state(),
            params: *self.plant.params(),
            state: episode.state,
            impulse: self.impulse,
            steps: episode.steps,
            periods: episode.periods,
            done: episode.done,
            last: self.last(config, episode),
            final_transition: self.final_transition(episode).copied(),
            noise_std: self.noise_std(config),
            phi_bias: self.phi_bias(config),
            sensors: self.sensors.snapshot(),
            actuator: self.actuator.clone(),
            gear: self.gear,
        }
    }

    /// Puts this env and its `episode` where `snapshot` was taken under `config`: they then
    /// continue bit-identically.
    pub fn restore(&mut self, config: &EnvConfig, episode: &mut Episode, snapshot: &SlotSnapshot) {
        self.rng = Xoshiro256PlusPlus::from_seed(snapshot.rng);
        *self.plant = Plant::new(&snapshot.params);
        // A new version, so that a batch recomputes its cached constants of this plant.
        self.plant_version = self.plant_version.wrapping_add(1);
        self.impulse = snapshot.impulse;
        (self.noise_std, self.phi_bias) = (snapshot.noise_std, snapshot.phi_bias);
        self.sensors = SensorState::restore(&snapshot.sensors);
        self.actuator.clone_from(&snapshot.actuator);
        self.gear = snapshot.gear;
        // What `last` reads back: the last period's current, force and divergence (the
        // reward and termination of a step are summed afresh by the next one).
        let (observation, info) = snapshot.last;
        self.last_observation = observation;
        self.final_transition = snapshot.final_transition.unwrap_or(([0.0; 4], StepInfo::default()));
        *episode = Episode {
            state: snapshot.state,
            periods: snapshot.periods,
            steps: snapshot.steps,
            pending: PendingStep {
                current: info.current,
                force: info.force,
                diverged: info.diverged,
                ..Default::default()
            },
            done: snapshot.done,
            has_final: snapshot.final_transition.is_some(),
            nominal_plant: snapshot.params == config.params,
        };
    }
}
