//! The task an environment poses: plant, control period, limits, disturbances, noise, model
//! randomisation and reward. One config is shared by every env of a batch.

// Why one long file: every task keyword with its range and check: the one place a task is
// defined.

use crate::kernel::lanes::LaneState;
use crate::plant::actuation::Actuation;
use crate::plant::dynamics::STATE_LIMITS;
use crate::plant::impulse::MAX_KICK_FORCE;
use crate::plant::params::KrangParams;
use crate::plant::saturation::DEFAULT_MAX_CURRENT;
use crate::runtime::error::{KrangError, Result};
use crate::sim::backlash::Backlash;
use crate::sim::integrate::{Stepper, MAX_SUBSTEPS_PER_STEP};

use super::sensors::SensorModel;

/// Default termination tilt, rad (0.5 rad ≈ 28.6°): past the report's largest recoverable
/// tilt (21.8°, section 4.7), so an episode ends only once the body is beyond saving.
pub const DEFAULT_PHI_LIMIT: f64 = 0.5;

/// Default half-width of the uniform starting tilt, rad (≈ 2.9°).
pub const DEFAULT_INITIAL_TILT: f64 = 0.05;

/// Default control periods per env step: one, the report's 2 ms decision rate.
pub const DEFAULT_ACTION_REPEAT: u64 = 1;

pub use crate::runtime::alloc::{check_env_count, MAX_NUM_ENVS};

/// Largest `|phi_bias|` accepted, rad: a half turn. The COM-estimation errors of section
/// 4.8.4 are a few degrees; an angle error beyond a half turn is no longer an angle.
pub const MAX_PHI_BIAS: f64 = std::f64::consts::PI;

/// Bound of the action space, A, of a task without saturation (`max_current = None`): twice
/// the ~100 A the report's 9000 N kick calls for without a limit (section 4.2), so that a
/// learner is never boxed in. Commands beyond it act as if clipped to it (Gymnasium's
/// convention for actions outside the space).
pub const UNSATURATED_ACTION_LIMIT: f64 = 200.0;

/// A random kick per episode: a force at the centre of mass along the body's normal
/// (section 4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KickDistribution {
    /// Probability that an episode has a kick at all, in [0, 1].
    pub probability: f64,
    /// Uniform range of the force magnitude, N.
    pub magnitude: (f64, f64),
    /// Uniform range of the start time, s.
    pub start: (f64, f64),
    /// Duration, s (0.1 s in the report).
    pub duration: f64,
    /// Whether the sign is drawn at random (else the force is positive).
    pub random_sign: bool,
}

impl Default for KickDistribution {
    /// One kick per episode of up to 2000 N (the force of the report's sections 4.4–4.5),
    /// either sign, for 0.1 s, starting between 1 s and 8 s.
    fn default() -> Self {
        KickDistribution {
            probability: 1.0,
            magnitude: (0.0, 2000.0),
            start: (1.0, 8.0),
            duration: 0.1,
            random_sign: true,
        }
    }
}

/// A per-episode factor on one physical parameter: the true value is the nominal one times
/// a factor drawn uniformly from `[low, high]` (the modelling errors of section 4.8).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamRange {
    /// A [`KrangParams`] field name, e.g. `"body_mass"`.
    pub field: String,
    /// Lowest factor, > 0.
    pub low: f64,
    /// Highest factor, ≥ `low`.
    pub high: f64,
}

/// The per-step reward `r = 1 − min(c / cost_scale, 1)` with `c = sᵀQs + R u²`.
///
/// `r ∈ [0, 1]`: the constant 1 is the survival term, so falling (which ends the episode) is
/// never better than staying up; in the linear, unsaturated regime the clip is inactive and
/// maximising the return minimises the quadratic cost that LQR minimises (Q = I, R = 1,
/// section 4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// Diagonal of `Q`, per component of `[φ, φ̇, x, ẋ]` in SI units (`reward_state_weights`).
    pub state_weights: [f64; 4],
    /// `R`, per A² (`reward_current_weight`).
    pub current_weight: f64,
    /// Cost at which the reward reaches 0. Default `R · (50 A)²`: full saturation.
    pub cost_scale: f64,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            state_weights: [1.0; 4],
            current_weight: 1.0,
            cost_scale: DEFAULT_MAX_CURRENT * DEFAULT_MAX_CURRENT,
        }
    }
}

impl RewardWeights {
    /// Checks the weights: finite and ≥ 0, the scale finite and > 0; errors carry the env
    /// keyword names.
    pub fn validate(&self) -> Result<()> {
        finite_non_negative("reward_state_weights", &self.state_weights)?;
        finite_non_negative("reward_current_weight", &[self.current_weight])?;
        check(
            self.cost_scale.is_finite() && self.cost_scale > 0.0,
            "reward_cost_scale",
            "finite and > 0",
            self.cost_scale,
        )
    }

    /// The reward for the state reached and the current applied.
    #[inline(always)]
    pub fn reward(&self, state: &[f64; 4], current: f64) -> f64 {
        let mut cost = self.current_weight * current * current;
        for (weight, s) in self.state_weights.iter().zip(state) {
            cost += weight * s * s;
        }
        1.0 - (cost / self.cost_scale).min(1.0)
    }

    /// [`RewardWeights::reward`] for `L` envs at once (states component-major, as the lane
    /// kernel returns them): lane `l` gets exactly the reward of its state and current, the
    /// lanes' divisions side by side instead of one after another.
    #[inline(always)]
    pub fn reward_lanes<const L: usize>(&self, state: &LaneState<L>, current: &[f64; L]) -> [f64; L] {
        // Component by component over all lanes (so that each line is one vector operation),
        // in the order `reward` adds them.
        let mut cost = [0.0; L];
        for l in 0..L {
            cost[l] = self.current_weight * current[l] * current[l];
        }
        for (weight, s) in self.state_weights.iter().zip(state) {
            for l in 0..L {
                cost[l] += weight * s[l] * s[l];
            }
        }
        let mut reward = [0.0; L];
        for l in 0..L {
            reward[l] = 1.0 - (cost[l] / self.cost_scale).min(1.0);
        }
        reward
    }
}

/// Everything that defines the task, shared by all envs of a batch.
///
/// Its fields are the envs' task keywords (`TaskConfig(...)` in Python, the same names): each
/// keyword is a field of the same name, except that the grouped ones are a field of a group
/// named by their prefix — `kick_probability` is `kick.probability`, `reward_cost_scale` is
/// `reward.cost_scale` — and `control_period` / `max_substep` are `stepper`'s, and the
/// actuation keywords (`action_delay`, `current_time_constant`, `supply_voltage`, …) are
/// `actuation`'s (see [`Actuation`]), and `backlash` / `backlash_range` are `backlash`'s
/// (`width`, `width_range`: see [`Backlash`]). The Python
/// binding always sets `kick` (probability 0 disables kicks, keeping the random stream of an
/// episode independent of the probability); `None` is for Rust callers that want no kick
/// draws at all.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvConfig {
    /// Nominal plant; the true plant of an episode is this times the `param_ranges` factors.
    pub params: KrangParams,
    /// Control period and integration substep (`control_period`, `max_substep`).
    pub stepper: Stepper,
    /// Current limit, A; `None` disables saturation.
    pub max_current: Option<f64>,
    /// Termination when `|φ| > phi_limit`, rad.
    pub phi_limit: f64,
    /// Termination when `|x| > x_limit`, m; `None`: never.
    pub x_limit: Option<f64>,
    /// Truncation after this many env steps (decisions, not control periods); `None`: never
    /// (a wrapper may truncate instead).
    pub max_episode_steps: Option<u64>,
    /// Control periods each env step holds the commanded current for (≥ 1). The step's reward
    /// is the sum over those periods, so that a return stays comparable across repeats.
    pub action_repeat: u64,
    /// Half-widths of the uniform starting state around 0, in SI units per component.
    pub initial_state_range: [f64; 4],
    /// Standard deviation of the Gaussian measurement noise per component (section 4.9).
    pub noise_std: [f64; 4],
    /// Constant error added to the measured φ, rad: the COM-estimation error of section 4.8.4.
    pub phi_bias: f64,
    /// Per-episode noise std instead of the fixed `noise_std`: each component's std is drawn
    /// uniformly from its `(low, high)` at every reset; `None`: `noise_std` applies.
    pub noise_std_range: Option<[(f64, f64); 4]>,
    /// Per-episode bias on the measured φ instead of the fixed `phi_bias`: drawn uniformly
    /// from `(low, high)` rad at every reset; `None`: `phi_bias` applies.
    pub phi_bias_range: Option<(f64, f64)>,
    /// Random kicks (`kick_*`); `None`: no kicks and no kick draws.
    pub kick: Option<KickDistribution>,
    /// Per-episode randomisation of the true parameters.
    pub param_ranges: Vec<ParamRange>,
    /// Reward weights (`reward_*`).
    pub reward: RewardWeights,
    /// How the state is measured (`sensor_*`); the default measures it exactly.
    pub sensor: SensorModel,
    /// Latency, current loop and supply voltage between the command and the wheels; all
    /// off by default.
    pub actuation: Actuation,
    /// The gear's dead band between motor and wheel; off by default.
    pub backlash: Backlash,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            params: KrangParams::default(),
            stepper: Stepper::default(),
            max_current: Some(DEFAULT_MAX_CURRENT),
            phi_limit: DEFAULT_PHI_LIMIT,
            x_limit: None,
            max_episode_steps: None,
            action_repeat: DEFAULT_ACTION_REPEAT,
            initial_state_range: [DEFAULT_INITIAL_TILT, 0.0, 0.0, 0.0],
            noise_std: [0.0; 4],
            phi_bias: 0.0,
            noise_std_range: None,
            phi_bias_range: None,
            kick: Some(KickDistribution::default()),
            param_ranges: Vec::new(),
            reward: RewardWeights::default(),
            sensor: SensorModel::default(),
            actuation: Actuation::default(),
            backlash: Backlash::default(),
        }
    }
}

/// `Ok` if `ok`, else an error naming `name` with its valid `range` and the value `got`
/// (shown by `Debug`, which writes 1e300 as `1e300`; pass text as `format_args!`).
pub(crate) fn check(ok: bool, name: &str, range: &str, got: impl std::fmt::Debug) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(KrangError::invalid(name, format!("must be {range}, got {got:?}")))
    }
}

/// `value` as a count of at least 1, for front ends whose integers are signed; errors name
/// `name` and the valid range.
pub fn positive_count(name: &str, value: i64) -> Result<u64> {
    u64::try_from(value)
        .ok()
        .filter(|&count| count >= 1)
        .ok_or_else(|| KrangError::invalid(name, format!("must be an integer >= 1, got {value}")))
}

/// Checks per-component magnitudes of the state (half-widths, standard deviations): each in
/// `[0, STATE_LIMITS[i]]`, so that no drawn or measured state leaves the range a given state
/// may have by more than a few of them.
fn within_state_limits(name: &str, values: &[f64; 4]) -> Result<()> {
    for (v, limit) in values.iter().zip(STATE_LIMITS) {
        check((0.0..=limit).contains(v), name, &format!("4 numbers in [0, {STATE_LIMITS:?}] per component"), v)?;
    }
    Ok(())
}

fn finite_non_negative(name: &str, values: &[f64]) -> Result<()> {
    for v in values {
        check(v.is_finite() && *v >= 0.0, name, "finite and >= 0", v)?;
    }
    Ok(())
}

impl EnvConfig {
    /// Whether a period is the report's held current through its rigid drive train (no
    /// actuation option, no backlash): the path of the lane kernel.
    #[inline(always)]
    pub fn ideal_drive(&self) -> bool {
        self.actuation.is_ideal() && !self.backlash.is_on()
    }

    /// Whether the only option on is a fixed whole-period latency
    /// ([`Actuation::whole_delay_only`]), the drive train rigid: the delayed commands then go
    /// through the lane kernel.
    #[inline(always)]
    pub fn whole_delay_only(&self) -> bool {
        self.actuation.whole_delay_only() && !self.backlash.is_on()
    }

    /// Whether a period goes through actuators on a rigid drive train other than by a whole
    /// latency alone: the path of the driven lane kernel.
    #[inline(always)]
    pub fn lane_drive(&self) -> bool {
        !self.actuation.is_ideal() && !self.actuation.whole_delay_only() && !self.backlash.is_on()
    }

    /// Checks every field; errors name the field and its valid range.
    pub fn validate(&self) -> Result<()> {
        self.params.validate()?;
        Stepper::new(self.stepper.control_period, self.stepper.max_substep)?;
        if let Some(limit) = self.max_current {
            check(limit.is_finite() && limit > 0.0, "max_current", "a finite current > 0 A or None", limit)?;
        }
        check(
            self.phi_limit.is_finite() && self.phi_limit > 0.0,
            "phi_limit",
            "a finite angle > 0 rad",
            self.phi_limit,
        )?;
        if let Some(limit) = self.x_limit {
            check(limit.is_finite() && limit > 0.0, "x_limit", "a finite distance > 0 m or None", limit)?;
        }
        if let Some(steps) = self.max_episode_steps {
            check(steps >= 1, "max_episode_steps", "an integer >= 1 or None", steps)?;
        }
        check(self.action_repeat >= 1, "action_repeat", "an integer >= 1", self.action_repeat)?;
        // One env step integrates action_repeat periods: bound the step's work, not the
        // period's alone.
        let most = MAX_SUBSTEPS_PER_STEP / self.stepper.substeps_per_period();
        check(
            self.action_repeat <= most,
            "action_repeat",
            &format!("at most {most} (at most {MAX_SUBSTEPS_PER_STEP} RK4 substeps per env step)"),
            self.action_repeat,
        )?;
        if let Some(kick) = &self.kick {
            kick.validate()?;
        }
        within_state_limits("initial_state_range", &self.initial_state_range)?;
        within_state_limits("noise_std", &self.noise_std)?;
        check(
            self.phi_bias.abs() <= MAX_PHI_BIAS,
            "phi_bias",
            &format!("an angle in [-{MAX_PHI_BIAS}, {MAX_PHI_BIAS}] rad"),
            self.phi_bias,
        )?;
        self.validate_measurement_ranges()?;
        for range in &self.param_ranges {
            if self.params.get(&range.field).is_err() {
                let valid: Vec<&str> = KrangParams::field_names().collect();
                return Err(KrangError::invalid(
                    "param_ranges",
                    format!("unknown KrangParams field {:?}; valid fields: {}", range.field, valid.join(", ")),
                ));
            }
            let ok = range.low.is_finite() && range.high.is_finite() && range.low > 0.0 && range.high >= range.low;
            check(
                ok,
                "param_ranges",
                "factor ranges with 0 < low <= high",
                format_args!("{}: ({:?}, {:?})", range.field, range.low, range.high),
            )?;
            // The true plant of an episode must itself be an accepted plant.
            let nominal = self.params.get(&range.field)?;
            let (low, high) = KrangParams::field_range(&range.field)?;
            let (lowest, highest) = (nominal * range.low, nominal * range.high);
            if !(low <= lowest && highest <= high) {
                return Err(KrangError::invalid(
                    "param_ranges",
                    format!(
                        "{}: factors ({}, {}) give values [{lowest:e}, {highest:e}] outside its range \
                         [{low:e}, {high:e}]",
                        range.field, range.low, range.high
                    ),
                ));
            }
        }
        self.sensor.validate()?;
        self.reward.validate()?;
        self.actuation.validate()?;
        self.backlash.validate()
    }
}

impl EnvConfig {
    /// Checks `noise_std_range` and `phi_bias_range`: finite, `low <= high`, within the limits
    /// of `noise_std` and `phi_bias`, and each exclusive of the fixed value it replaces (so
    /// that a task never silently ignores one of the two).
    fn validate_measurement_ranges(&self) -> Result<()> {
        if let Some(ranges) = &self.noise_std_range {
            for (&(low, high), limit) in ranges.iter().zip(STATE_LIMITS) {
                check(
                    0.0 <= low && low <= high && high <= limit,
                    "noise_std_range",
                    &format!("4 ranges (low, high) with 0 <= low <= high <= {STATE_LIMITS:?} per component"),
                    format_args!("({low:?}, {high:?})"),
                )?;
            }
            check(
                self.noise_std == [0.0; 4],
                "noise_std_range",
                "None when noise_std is set (it replaces the fixed std)",
                format_args!("a range with noise_std = {:?}", self.noise_std),
            )?;
        }
        if let Some((low, high)) = self.phi_bias_range {
            check(
                -MAX_PHI_BIAS <= low && low <= high && high <= MAX_PHI_BIAS,
                "phi_bias_range",
                &format!("a range -{MAX_PHI_BIAS} <= low <= high <= {MAX_PHI_BIAS} in rad"),
                format_args!("({low:?}, {high:?})"),
            )?;
            check(
                self.phi_bias == 0.0,
                "phi_bias_range",
                "None when phi_bias is set (it replaces the fixed bias)",
                format_args!("a range with phi_bias = {:?}", self.phi_bias),
            )?;
        }
        Ok(())
    }

    /// Whether a reset draws the episode's noise std or bias, so that the measurement of an
    /// env reads its own values rather than the config's.
    #[inline(always)]
    pub fn draws_measurement(&self) -> bool {
        self.noise_std_range.is_some() || self.phi_bias_range.is_some()
    }
}

impl KickDistribution {
    /// Checks the ranges: probability in [0, 1], magnitudes non-negative, ranges ordered,
    /// duration non-negative, all finite.
    pub fn validate(&self) -> Result<()> {
        check((0.0..=1.0).contains(&self.probability), "kick_probability", "in [0, 1]", self.probability)?;
        let (m0, m1) = self.magnitude;
        check(
            0.0 <= m0 && m0 <= m1 && m1 <= MAX_KICK_FORCE,
            "kick_magnitude",
            &format!("a range 0 <= low <= high <= {MAX_KICK_FORCE:e} in N"),
            format_args!("({m0:?}, {m1:?})"),
        )?;
        let (s0, s1) = self.start;
        check(
            s0.is_finite() && s1.is_finite() && 0.0 <= s0 && s0 <= s1,
            "kick_start",
            "a range 0 <= low <= high in s",
            format_args!("({s0:?}, {s1:?})"),
        )?;
        check(self.duration.is_finite() && self.duration >= 0.0, "kick_duration", "finite and >= 0 s", self.duration)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::batch::{AutoresetMode, Batch, StepArrays};
    use crate::env::slot::ResetOverrides;
    use crate::sim::integrate::MAX_SUBSTEP;
    use proptest::prelude::*;

    /// A value in `[0, limit]`, either end included.
    fn up_to(limit: f64) -> impl Strategy<Value = f64> {
        prop_oneof![Just(0.0), Just(limit), 0.0..=limit]
    }

    /// Configs anywhere in the accepted ranges of the task fields, on `plants`.
    fn configs(plants: impl Strategy<Value = KrangParams>) -> impl Strategy<Value = EnvConfig> {
        // Substeps of up to MAX_SUBSTEP, at most 200 a period (to keep the test short).
        let stepper = (-4.0..=0.0_f64, 0.0..=1.0_f64).prop_map(|(log_period, u)| {
            let control_period = 10_f64.powf(log_period);
            let finest = control_period / 200.0;
            let max_substep = if finest >= MAX_SUBSTEP { MAX_SUBSTEP } else { finest + u * (MAX_SUBSTEP - finest) };
            Stepper { control_period, max_substep }
        });
        let kick = (up_to(1.0), up_to(MAX_KICK_FORCE), up_to(MAX_KICK_FORCE), up_to(2.0), up_to(1.0)).prop_map(
            |(probability, a, b, start, duration)| KickDistribution {
                probability,
                magnitude: (a.min(b), a.max(b)),
                start: (0.0, start),
                duration,
                random_sign: true,
            },
        );
        let state_range =
            |_| (up_to(STATE_LIMITS[0]), up_to(STATE_LIMITS[1]), up_to(STATE_LIMITS[2]), up_to(STATE_LIMITS[3]));
        (
            plants,
            stepper,
            prop::option::of(1.0..=1e3_f64),
            1u64..=4,
            state_range(()),
            state_range(()),
            -MAX_PHI_BIAS..=MAX_PHI_BIAS,
            kick,
            0.01..=10.0_f64,
            any::<bool>(),
        )
            .prop_map(
                |(params, stepper, max_current, action_repeat, range, noise, phi_bias, kick, phi_limit, drawn)| {
                    let noise = [noise.0, noise.1, noise.2, noise.3];
                    let config = EnvConfig {
                        params,
                        stepper,
                        max_current,
                        phi_limit,
                        action_repeat,
                        initial_state_range: [range.0, range.1, range.2, range.3],
                        noise_std: noise,
                        phi_bias,
                        kick: Some(kick),
                        max_episode_steps: Some(20),
                        ..EnvConfig::default()
                    };
                    if drawn {
                        // The same magnitudes drawn per episode, up to the fixed ones.
                        EnvConfig {
                            noise_std: [0.0; 4],
                            phi_bias: 0.0,
                            noise_std_range: Some(noise.map(|std| (0.0, std))),
                            phi_bias_range: Some((-phi_bias.abs(), phi_bias.abs())),
                            ..config
                        }
                    } else {
                        config
                    }
                },
            )
    }

    /// The listing's plant with field `i` scaled by `2^u[i]`, `u[i]` in [−1, 1]; a friction
    /// coefficient (nominally 0) becomes `0.3 u[i]⁺`.
    fn perturbed(u: Vec<f64>) -> KrangParams {
        let mut p = KrangParams::default();
        for (name, u) in KrangParams::field_names().zip(u) {
            let nominal = p.get(name).unwrap();
            let value = if nominal == 0.0 { 0.3 * u.max(0.0) } else { nominal * 2_f64.powf(u) };
            p.set(name, value).unwrap();
        }
        p
    }

    /// Steps 8 envs of `config` for 40 steps under currents of up to twice the limit (or
    /// ±100 A unsaturated) and asserts that every output is finite.
    fn assert_steps_finite(config: EnvConfig, seed: u64) -> std::result::Result<(), TestCaseError> {
        prop_assert!(config.validate().is_ok(), "{config:?}: {:?}", config.validate());
        let n = 8;
        let mut batch = Batch::new(config.clone(), n, AutoresetMode::NextStep, 1).unwrap();
        batch.seed(&(0..n).map(|i| (i, seed + i as u64)).collect::<Vec<_>>()).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let scale = 2.0 * config.max_current.unwrap_or(50.0);
        for k in 0..40 {
            let commands: Vec<f64> = (0..n).map(|i| scale * ((k * n + i) as f64 * 0.37).sin()).collect();
            let mut out = StepArrays::zeros(n);
            batch.step(&commands, out.outputs()).unwrap();
            prop_assert!(out.observation.iter().all(|v| v.is_finite()), "step {k}: {:?}\n{config:?}", out.observation);
            prop_assert!(out.state.iter().chain(&out.reward).chain(&out.time).all(|v| v.is_finite()), "step {k}");
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// 300 cases: any config within the accepted ranges (the nominal plant) steps to finite
        /// observations, states and rewards, whatever the task fields.
        #[test]
        fn accepted_task_fields_give_finite_steps(config in configs(Just(KrangParams::default())), seed in 0u64..1000) {
            assert_steps_finite(config, seed)?;
        }

        /// 300 cases: the same on plants whose every field is the listing's value times a
        /// factor in [0.5, 2] (friction coefficients from 0 to 0.3), wider than the modelling
        /// errors the tasks randomise (section 4.8). Plants far from the listing can be stiff
        /// enough that a 10 ms substep no longer resolves them; the dynamics stay finite
        /// there (`dynamics.rs`), a fixed-step integration need not.
        #[test]
        fn perturbed_plants_give_finite_steps(
            config in configs(proptest::collection::vec(-1.0..=1.0_f64, 13).prop_map(perturbed)),
            seed in 0u64..1000,
        ) {
            assert_steps_finite(config, seed)?;
        }
    }

    #[test]
    fn default_config_is_valid() {
        assert!(EnvConfig::default().validate().is_ok());
    }

    #[test]
    fn invalid_fields_are_named() {
        type Mutation = Box<dyn Fn(&mut EnvConfig)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("max_current", Box::new(|c| c.max_current = Some(-1.0))),
            ("phi_limit", Box::new(|c| c.phi_limit = f64::NAN)),
            ("noise_std", Box::new(|c| c.noise_std[0] = -0.1)),
            ("control_period", Box::new(|c| c.stepper.control_period = 0.0)),
            (
                "kick_probability",
                Box::new(|c| c.kick = Some(KickDistribution { probability: 2.0, ..Default::default() })),
            ),
            (
                "param_ranges",
                Box::new(|c| c.param_ranges = vec![ParamRange { field: "body_mass".into(), low: 1.2, high: 0.8 }]),
            ),
            (
                "param_ranges",
                Box::new(|c| c.param_ranges = vec![ParamRange { field: "mass".into(), low: 0.8, high: 1.2 }]),
            ),
            ("action_repeat", Box::new(|c| c.action_repeat = 0)),
            ("reward_state_weights", Box::new(|c| c.reward.state_weights[2] = -1.0)),
            ("reward_current_weight", Box::new(|c| c.reward.current_weight = f64::INFINITY)),
            ("reward_cost_scale", Box::new(|c| c.reward.cost_scale = 0.0)),
            ("phi_bias", Box::new(|c| c.phi_bias = 1e300)),
            ("initial_state_range", Box::new(|c| c.initial_state_range[2] = 1e39)),
            ("noise_std", Box::new(|c| c.noise_std[1] = 1e300)),
            (
                "kick_magnitude",
                Box::new(|c| c.kick = Some(KickDistribution { magnitude: (0.0, 1e12), ..Default::default() })),
            ),
            ("max_substep", Box::new(|c| c.stepper.max_substep = 1e-300)),
            ("control_period", Box::new(|c| c.stepper.control_period = 1e300)),
            ("action_repeat", Box::new(|c| c.action_repeat = u64::MAX)),
            (
                "param_ranges",
                Box::new(|c| c.param_ranges = vec![ParamRange { field: "gear_ratio".into(), low: 1.0, high: 1e6 }]),
            ),
            ("body_mass", Box::new(|c| c.params.body_mass = 1e300)),
            (
                "noise_std_range",
                Box::new(|c| c.noise_std_range = Some([(0.2, 0.1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)])),
            ),
            (
                "noise_std_range",
                Box::new(|c| c.noise_std_range = Some([(-0.1, 0.1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)])),
            ),
            (
                "noise_std_range",
                Box::new(|c| c.noise_std_range = Some([(0.0, f64::NAN), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)])),
            ),
            (
                "noise_std_range",
                Box::new(|c| c.noise_std_range = Some([(0.0, 0.1), (0.0, 1e300), (0.0, 0.0), (0.0, 0.0)])),
            ),
            (
                "noise_std_range",
                Box::new(|c| {
                    c.noise_std = [0.01, 0.0, 0.0, 0.0];
                    c.noise_std_range = Some([(0.0, 0.1); 4]);
                }),
            ),
            ("phi_bias_range", Box::new(|c| c.phi_bias_range = Some((0.1, -0.1)))),
            ("phi_bias_range", Box::new(|c| c.phi_bias_range = Some((0.0, 4.0)))),
            ("phi_bias_range", Box::new(|c| c.phi_bias_range = Some((f64::NEG_INFINITY, 0.0)))),
            (
                "phi_bias_range",
                Box::new(|c| {
                    c.phi_bias = 0.01;
                    c.phi_bias_range = Some((-0.05, 0.05));
                }),
            ),
        ];
        for (name, mutate) in cases {
            let mut config = EnvConfig::default();
            mutate(&mut config);
            match config.validate() {
                Err(KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }

    #[test]
    fn reward_is_bounded_and_survival_positive() {
        let w = RewardWeights::default();
        assert_eq!(w.reward(&[0.0; 4], 0.0), 1.0);
        assert_eq!(w.reward(&[0.0; 4], 50.0), 0.0);
        assert_eq!(w.reward(&[10.0; 4], 500.0), 0.0);
        let r = w.reward(&[0.1, 0.0, 0.0, 0.0], 10.0);
        assert!((r - (1.0 - (0.01 + 100.0) / 2500.0)).abs() < 1e-15);
    }
}
