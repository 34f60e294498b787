//! The actuation between a command and the wheel torque, beyond the report's ideal current
//! source: a latency of the command, and a motor drive whose current loop has a finite
//! bandwidth and whose supply voltage bounds the current through the back-EMF.
//!
//! All of it is off by default ([`Actuation::default`]); then a period holds the saturated
//! command exactly as the report's model does, through the unchanged fast paths.
//!
//! The model, per control period `[t₀, t₀ + T)`:
//!
//! * **Latency** `d = n + f` periods (`n` integer, `0 ≤ f < 1`): the command issued at the
//!   start of period `k` acts from `t₀ + d T` on, so period `k` holds command `k − n − 1`
//!   over `[t₀, t₀ + f T)` and command `k − n` over the rest; commands before the episode
//!   are 0. The split is an edge of the period, integrated like a kick's edge.
//! * **Current loop**: the motor current `i_c` follows the (delayed, saturated) reference
//!   `u` as a first-order lag, `τ di_c/dt = u − i_c`, integrated exactly (`u` is constant
//!   between edges); `i_c = 0` at reset.
//! * **Supply voltage** `V` with winding resistance `R_m`: the bridge drives at most `±V`,
//!   so the current it reaches is bounded by `(−V − k_e ω_m)/R_m ≤ i ≤ (V − k_e ω_m)/R_m`
//!   (the upper bound falls with motor speed; braking has the wider bound), evaluated on
//!   the state at every RK4 stage. The applied current is `i_c` clipped to these bounds.
//!
//! The motor constants follow from the report's motor (section 3, listing of section 4):
//! `TorquePerAmp = 2 × 0.85 N·m/A` is the wheel torque per ampere of both wheels, one motor
//! per wheel through the gear `η = 15`, so one motor's torque constant is
//! `k_t = K_f / (2 η) ≈ 0.0567 N·m/A`, and in SI its back-EMF constant `k_e` [V·s/rad] equals
//! `k_t` [N·m/A]. The motor turns at `ω_m = η (ẋ / r − φ̇)`, the wheel's speed relative to
//! the body that carries the motor (the speed at which the motor torque does work in eq. 13
//! and 16). Both motors carry the current `u`.
//!
//! What the report does not give is assumed (the constants below state why).

// Why one long file: the model's bounds, its assumed constants, the per-env actuator and the
// motor's scalar and lane forms are one model, and must read the same constants alike.

use std::collections::VecDeque;

use crate::plant::dynamics::State;
use crate::plant::params::KrangParams;
use crate::runtime::error::{KrangError, Result};

/// Motors of the robot, one per wheel (the listing's `No. Of Wheels = 2`).
pub const MOTORS: f64 = 2.0;

/// Longest accepted latency, control periods: 250 (0.5 s at the report's 2 ms period), past
/// the 117 ms at which the report's delay study already loses a one-period-delayed LQR.
pub const MAX_ACTION_DELAY: f64 = 250.0;

/// Longest accepted current-loop time constant, s: a loop slower than this is no current
/// loop for a 2 ms control period.
pub const MAX_CURRENT_TIME_CONSTANT: f64 = 1.0;

/// Largest accepted supply voltage, V.
pub const MAX_SUPPLY_VOLTAGE: f64 = 1e4;

/// Accepted winding resistances, Ω: `(0, 100]`.
pub const MAX_WINDING_RESISTANCE: f64 = 100.0;

/// Assumed bus voltage of the drive, V (the report gives none): 24 V, the bus of two 12 V
/// batteries common on robots of this size. With the report's motor the no-load wheel speed
/// is then `V / (k_e η) = 28 rad/s` (7.2 m/s at `r = 0.254 m`): beyond balancing, within
/// reach of a hard recovery, so the bound bites only in the largest kicks.
pub const ASSUMED_SUPPLY_VOLTAGE: f64 = 24.0;

/// Assumed winding resistance of one motor, Ω (the report gives none; the default of
/// `winding_resistance`): 0.3 Ω puts the stall current at the assumed bus, `V / R_m = 80 A`,
/// above the report's 50 A limit (section 4.3), as a drive's current limit sits below its
/// motor's stall current; 50 A then leaves `24 − 15 = 9 V` for the back-EMF, so the full limit
/// holds up to 10.6 rad/s of relative wheel speed (2.7 m/s).
pub const DEFAULT_WINDING_RESISTANCE: f64 = 0.3;

/// Assumed time constant of the drive's current loop, s (the report gives none): 0.3 ms, a
/// closed-loop bandwidth of `1 / (2π τ) ≈ 530 Hz`, the lower end of brushed-DC servo drives'
/// current loops (0.5–2 kHz); a sixth of the control period.
pub const ASSUMED_CURRENT_TIME_CONSTANT: f64 = 3e-4;

/// The actuation keywords of a task (see the module's model). Each is off at its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// `action_delay`: latency of the command, control periods, in `[0, MAX_ACTION_DELAY]`;
    /// integer or fractional. 0: none.
    pub delay: f64,
    /// `action_delay_range`: per-episode latency drawn uniformly from `(low, high)` periods
    /// at every reset instead of `delay`; `None`: `delay` applies.
    pub delay_range: Option<(f64, f64)>,
    /// `current_time_constant`: `τ` of the current loop's first-order lag, s, in
    /// `[0, MAX_CURRENT_TIME_CONSTANT]`. 0: the current follows the reference at once.
    pub time_constant: f64,
    /// `supply_voltage`: the bridge's bus voltage `V`, V, in `(0, MAX_SUPPLY_VOLTAGE]`;
    /// `None`: no voltage limit.
    pub supply_voltage: Option<f64>,
    /// `supply_voltage_range`: per-episode bus voltage drawn uniformly from `(low, high)` V
    /// at every reset (a battery's state of charge) instead of `supply_voltage`.
    pub supply_voltage_range: Option<(f64, f64)>,
    /// `winding_resistance`: `R_m` of one motor, Ω, in `(0, MAX_WINDING_RESISTANCE]`; read
    /// only under a voltage limit.
    pub winding_resistance: f64,
}

impl Default for Actuation {
    fn default() -> Self {
        Actuation {
            delay: 0.0,
            delay_range: None,
            time_constant: 0.0,
            supply_voltage: None,
            supply_voltage_range: None,
            winding_resistance: DEFAULT_WINDING_RESISTANCE,
        }
    }
}

/// `Ok` if `ok`, else an error naming `name` with its valid `range` and the value `got`.
fn check(ok: bool, name: &str, range: &str, got: impl std::fmt::Debug) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(KrangError::invalid(name, format!("must be {range}, got {got:?}")))
    }
}

/// Checks a `(low, high)` range within `[lowest, highest]`.
fn check_range(name: &str, range: (f64, f64), lowest: f64, highest: f64, unit: &str) -> Result<()> {
    let (low, high) = range;
    check(
        lowest <= low && low <= high && high <= highest,
        name,
        &format!("a range {lowest} <= low <= high <= {highest} in {unit}"),
        format_args!("({low:?}, {high:?})"),
    )
}

impl Actuation {
    /// Whether every option is off, so that a period is the report's held current (the fast
    /// paths apply).
    #[inline(always)]
    pub fn is_ideal(&self) -> bool {
        self.delay == 0.0
            && self.delay_range.is_none()
            && self.time_constant == 0.0
            && self.supply_voltage.is_none()
            && self.supply_voltage_range.is_none()
    }

    /// Whether the only option on is a fixed latency of whole periods: then a period is the
    /// plain task's under the command that arrives in it, which the lane kernel integrates.
    #[inline(always)]
    pub fn whole_delay_only(&self) -> bool {
        self.delay > 0.0 && self.delay.fract() == 0.0 && self.delay_range.is_none() && !self.has_motor()
    }

    /// Whether a period needs the motor's integration (lag or voltage limit), not only the
    /// latency's split.
    #[inline(always)]
    pub fn has_motor(&self) -> bool {
        self.time_constant != 0.0 || self.supply_voltage.is_some() || self.supply_voltage_range.is_some()
    }

    /// Checks every field; errors name the keyword and its valid range. A range is exclusive
    /// of the fixed value it replaces, so that a task never silently ignores one of the two.
    pub fn validate(&self) -> Result<()> {
        check(
            (0.0..=MAX_ACTION_DELAY).contains(&self.delay),
            "action_delay",
            &format!("a number of control periods in [0, {MAX_ACTION_DELAY}]"),
            self.delay,
        )?;
        if let Some(range) = self.delay_range {
            check_range("action_delay_range", range, 0.0, MAX_ACTION_DELAY, "control periods")?;
            check(
                self.delay == 0.0,
                "action_delay_range",
                "None when action_delay is set (it replaces the fixed delay)",
                format_args!("a range with action_delay = {:?}", self.delay),
            )?;
        }
        check(
            (0.0..=MAX_CURRENT_TIME_CONSTANT).contains(&self.time_constant),
            "current_time_constant",
            &format!("a time in [0, {MAX_CURRENT_TIME_CONSTANT}] s"),
            self.time_constant,
        )?;
        if let Some(voltage) = self.supply_voltage {
            check(
                voltage > 0.0 && voltage <= MAX_SUPPLY_VOLTAGE,
                "supply_voltage",
                &format!("a voltage in (0, {MAX_SUPPLY_VOLTAGE:e}] V or None"),
                voltage,
            )?;
        }
        if let Some(range) = self.supply_voltage_range {
            check_range("supply_voltage_range", range, 0.0, MAX_SUPPLY_VOLTAGE, "V")?;
            check(range.0 > 0.0, "supply_voltage_range", "a range of voltages > 0 V", range)?;
            check(
                self.supply_voltage.is_none(),
                "supply_voltage_range",
                "None when supply_voltage is set (it replaces the fixed voltage)",
                format_args!("a range with supply_voltage = {:?}", self.supply_voltage),
            )?;
        }
        check(
            self.winding_resistance > 0.0 && self.winding_resistance <= MAX_WINDING_RESISTANCE,
            "winding_resistance",
            &format!("a resistance in (0, {MAX_WINDING_RESISTANCE}] ohm"),
            self.winding_resistance,
        )
    }

    /// Length of the command history a latency of up to the config's largest needs (the
    /// commands `n` and `n + 1` periods back, `n` the whole periods of the delay); 0 when
    /// every option is off (then no history is kept).
    pub fn kept_commands(&self) -> usize {
        if self.is_ideal() {
            return 0;
        }
        let most = self.delay_range.map_or(self.delay, |(_, high)| high);
        most.floor() as usize + 2
    }
}

/// One motor's back-EMF constant `k_e`, V·s/rad, equal in SI to its torque constant
/// `k_t = K_f / (2 η)`, N·m/A (see the module's model).
pub fn back_emf_constant(params: &KrangParams) -> f64 {
    params.torque_per_amp / (MOTORS * params.gear_ratio)
}

/// The motor's speed `ω_m = η (ẋ / r − φ̇)`, rad/s, in `state`.
pub fn motor_speed(params: &KrangParams, state: &State) -> f64 {
    params.gear_ratio * (state[3] / params.wheel_radius - state[1])
}

/// The bounds `(low, high)` on the current a bus of `voltage` V drives through a winding of
/// `resistance` Ω at the speed `speed` (rad/s) against a back-EMF of `emf_constant` V·s/rad
/// (`k_e` at the motor speed, or `k_e η` at the wheel's speed relative to the body).
#[inline(always)]
pub fn voltage_bounds(voltage: f64, resistance: f64, emf_constant: f64, speed: f64) -> (f64, f64) {
    let back_emf = emf_constant * speed;
    ((-voltage - back_emf) / resistance, (voltage - back_emf) / resistance)
}

/// The motor of an episode as a period's integration reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// `τ` of the current loop, s (0: none).
    pub time_constant: f64,
    /// The bus voltage, V, or `None`.
    pub voltage: Option<f64>,
    /// `R_m`, Ω.
    pub resistance: f64,
    /// `k_e η`: back-EMF per rad/s of wheel speed relative to the body, V·s/rad.
    pub emf_per_relative_speed: f64,
    /// `1 / r`, 1/m.
    pub inverse_radius: f64,
}

impl Motor {
    /// The current applied at a stage whose loop current is `loop_current` (A) and whose state
    /// is `state`: clipped to the voltage bounds, if any.
    #[inline(always)]
    pub fn applied(&self, loop_current: f64, state: &State) -> f64 {
        self.applied_at(loop_current, state[3] * self.inverse_radius - state[1])
    }

    /// [`Motor::applied`] with the rotor at `relative_speed` (rad/s at the wheel, relative to
    /// the body): the wheel's speed in the rigid drive train, the rotor's own across a gear's
    /// backlash.
    #[inline(always)]
    pub fn applied_at(&self, loop_current: f64, relative_speed: f64) -> f64 {
        match self.voltage {
            None => loop_current,
            Some(voltage) => {
                clip_to_bus(loop_current, voltage, self.resistance, self.emf_per_relative_speed, relative_speed)
            }
        }
    }
}

/// The current loop's decay over half an RK4 substep of `h` s, `e^{−h/2τ}` for a loop of time
/// constant `time_constant` = `τ` (0 without a loop: the current follows at once).
#[inline(always)]
pub fn half_step_decay(time_constant: f64, h: f64) -> f64 {
    if time_constant > 0.0 {
        (-0.5 * h / time_constant).exp()
    } else {
        0.0
    }
}

/// The last cut of each lane's two pieces of a period (before and after a latency's split):
/// for a piece's span and loop time constant, its substeps, their length and the loop's
/// [`half_step_decay`] over half of one. The lane kernel works them out again only when the
/// span or the constant changes, which under a task's fixed loop and period is rarely. A memo
/// of a pure function (`cut`), so the results do not change. One array per quantity and
/// piece, so that a period looks every lane up at once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PieceMemo<const L: usize> {
    /// The bits of `τ` and of the span of each piece's lanes; NaN's bits, which no input
    /// has, at first.
    tau_bits: [[u64; L]; 2],
    span_bits: [[u64; L]; 2],
    substeps: [[usize; L]; 2],
    step: [[f64; L]; 2],
    decay: [[f64; L]; 2],
}

impl<const L: usize> Default for PieceMemo<L> {
    fn default() -> Self {
        let none = [f64::NAN.to_bits(); L];
        PieceMemo {
            tau_bits: [none; 2],
            span_bits: [none; 2],
            substeps: [[0; L]; 2],
            step: [[0.0; L]; 2],
            decay: [[0.0; L]; 2],
        }
    }
}

impl<const L: usize> PieceMemo<L> {
    /// `cut(span[l])` and [`half_step_decay`]`(time_constant[l], h)` for the piece `piece`
    /// (0 or 1) of every lane, `cut` giving a span's substeps and their length `h`: the
    /// substeps, their lengths and the decays, lane by lane.
    #[inline(always)]
    pub fn get(
        &mut self,
        piece: usize,
        time_constant: &[f64; L],
        span: &[f64; L],
        cut: impl Fn(f64) -> (usize, f64),
    ) -> (&[usize; L], &[f64; L], &[f64; L]) {
        let mut stale = [false; L];
        for l in 0..L {
            stale[l] = (self.tau_bits[piece][l] != time_constant[l].to_bits())
                | (self.span_bits[piece][l] != span[l].to_bits());
        }
        if stale.iter().fold(false, |any, &s| any | s) {
            for l in 0..L {
                if stale[l] {
                    let (n, h) = cut(span[l]);
                    self.tau_bits[piece][l] = time_constant[l].to_bits();
                    self.span_bits[piece][l] = span[l].to_bits();
                    (self.substeps[piece][l], self.step[piece][l]) = (n, h);
                    self.decay[piece][l] = half_step_decay(time_constant[l], h);
                }
            }
        }
        (&self.substeps[piece], &self.step[piece], &self.decay[piece])
    }
}

/// `loop_current` (A) clipped to the [`voltage_bounds`] of a bus of `voltage` V through
/// `resistance` Ω against `emf_per_relative_speed` V·s/rad at the rotor's `relative_speed`
/// (rad/s at the wheel, relative to the body): the one rule of [`Motor::applied_at`] and
/// [`MotorLanes::applied`].
#[inline(always)]
fn clip_to_bus(
    loop_current: f64,
    voltage: f64,
    resistance: f64,
    emf_per_relative_speed: f64,
    relative_speed: f64,
) -> f64 {
    let (low, high) = voltage_bounds(voltage, resistance, emf_per_relative_speed, relative_speed);
    // max then min, not clamp: no panic on any input (low <= high for V > 0).
    loop_current.max(low).min(high)
}

/// The [`Motor`]s of `L` envs side by side, for the lane kernel: one array per constant. The
/// task decides whether there is a voltage limit, so `limited` is one flag for every lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorLanes<const L: usize> {
    /// `τ` of each lane's current loop, s (0: none).
    pub time_constant: [f64; L],
    /// The bus voltages bound the current ([`Motor::voltage`] is `Some` in every lane).
    pub limited: bool,
    /// Each lane's bus voltage, V (read only when `limited`).
    pub voltage: [f64; L],
    /// `R_m`, Ω.
    pub resistance: [f64; L],
    /// `V (1 − INSIDE_MARGIN)`, V: only for [`MotorLanes::applied`]'s test of whether every
    /// current is inside its bounds, never for the bounds it applies.
    pub inside_voltage: [f64; L],
    /// `k_e η`, V·s/rad.
    pub emf_per_relative_speed: [f64; L],
    /// `1 / r`, 1/m.
    pub inverse_radius: [f64; L],
}

/// How far inside the bus, as a fraction `δ` of its voltage, the drop `|i| R_m + |b|` (`b` the
/// back-EMF) of every lane must be for [`MotorLanes::applied`] to pass the currents unclipped
/// without dividing. Such a current lies inside the bounds `(±V − b)/R_m`, and the quotients
/// [`voltage_bounds`] rounds differ from those by at most `2ε |±V − b| / R_m ≤ 4ε V / R_m`,
/// which any `δ ≥ 7ε ≈ 8e-16` covers with the test's own roundings; 1e-12 leaves a factor of
/// 1,000 to spare.
const INSIDE_MARGIN: f64 = 1e-12;

impl<const L: usize> MotorLanes<L> {
    /// Every lane holds `motor`.
    pub fn splat(motor: &Motor) -> Self {
        MotorLanes {
            time_constant: [motor.time_constant; L],
            limited: motor.voltage.is_some(),
            voltage: [motor.voltage.unwrap_or(0.0); L],
            resistance: [motor.resistance; L],
            inside_voltage: [motor.voltage.unwrap_or(0.0) * (1.0 - INSIDE_MARGIN); L],
            emf_per_relative_speed: [motor.emf_per_relative_speed; L],
            inverse_radius: [motor.inverse_radius; L],
        }
    }

    /// Lane `l` holds `motor` (of the same task as the others: with a voltage limit exactly
    /// when they have one).
    #[inline(always)]
    pub fn set(&mut self, l: usize, motor: &Motor) {
        self.time_constant[l] = motor.time_constant;
        self.voltage[l] = motor.voltage.unwrap_or(0.0);
        self.resistance[l] = motor.resistance;
        self.inside_voltage[l] = motor.voltage.unwrap_or(0.0) * (1.0 - INSIDE_MARGIN);
        self.emf_per_relative_speed[l] = motor.emf_per_relative_speed;
        self.inverse_radius[l] = motor.inverse_radius;
    }

    /// [`Motor::applied`] lane by lane, from each lane's loop current and the stage's tilt
    /// rates and wheel speeds: the same values.
    ///
    /// A current inside its bounds is left as it is. Where every lane's drop across its
    /// winding and back-EMF together is well inside its bus (a test without a division: see
    /// `INSIDE_MARGIN`), as while balancing, the currents are returned untouched; otherwise
    /// every lane is clipped by [`Motor::applied`]'s own operations. Both give the same bits:
    /// the two divisions per lane are paid only near the bounds, or where braking against a
    /// large back-EMF.
    #[inline(always)]
    pub fn applied(&self, loop_current: &[f64; L], phi_rate: &[f64; L], x_rate: &[f64; L]) -> [f64; L] {
        if !self.limited {
            return *loop_current;
        }
        let mut inside = true;
        for l in 0..L {
            let back_emf = self.emf_per_relative_speed[l] * (x_rate[l] * self.inverse_radius[l] - phi_rate[l]);
            let drop = loop_current[l].abs() * self.resistance[l] + back_emf.abs();
            // False for a NaN anywhere, and for an infinity: those take the exact clip.
            inside &= drop < self.inside_voltage[l];
        }
        if inside {
            return *loop_current;
        }
        let mut out = [0.0; L];
        for l in 0..L {
            let speed = x_rate[l] * self.inverse_radius[l] - phi_rate[l];
            out[l] = clip_to_bus(
                loop_current[l],
                self.voltage[l],
                self.resistance[l],
                self.emf_per_relative_speed[l],
                speed,
            );
        }
        out
    }
}

/// What one period holds: the reference `earlier` over `[t₀, t₀ + split)` and `later` over
/// the rest (`split` in s from the period's start; 0 when the latency is whole periods).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// The reference before the split, A.
    pub earlier: f64,
    /// The reference from the split on, A.
    pub later: f64,
    /// Time from the period's start at which `later` takes over, s.
    pub split: f64,
}

/// One env's actuator between periods: its episode's latency and bus voltage (drawn at reset
/// under a range), the commands still on their way, and the current loop's current.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Actuator {
    /// The episode's latency, control periods.
    pub delay: f64,
    /// The episode's bus voltage, V (read only under a voltage limit).
    pub voltage: f64,
    /// The saturated commands of the last periods, newest first (0 before the episode).
    pub history: VecDeque<f64>,
    /// The current loop's current `i_c`, A.
    pub loop_current: f64,
}

impl Actuator {
    /// Reserves the history a task needs, so that a reset does not allocate, and fills it with
    /// the zeros of "no command yet": an env that was never reset then has the history of its
    /// task, so that its snapshot restores into a twin. Memory that cannot be had is
    /// [`KrangError::OutOfMemory`].
    pub fn reserve(&mut self, actuation: &Actuation) -> Result<()> {
        self.history
            .try_reserve_exact(actuation.kept_commands())
            .map_err(|_| KrangError::OutOfMemory("num_envs: no memory for the command histories".into()))?;
        self.history.resize(actuation.kept_commands(), 0.0);
        Ok(())
    }

    /// Starts an episode with latency `delay` and bus voltage `voltage`: no command on its
    /// way, no current.
    pub fn reset(&mut self, actuation: &Actuation, delay: f64, voltage: f64) {
        self.delay = delay;
        self.voltage = voltage;
        self.history.clear();
        self.history.resize(actuation.kept_commands(), 0.0);
        self.loop_current = 0.0;
    }

    /// Takes the saturated `command` of a new period of length `period` (s) and returns what
    /// the period holds.
    pub fn push(&mut self, command: f64, period: f64) -> Held {
        self.history.pop_back();
        self.history.push_front(command);
        let whole = self.delay.floor();
        let n = whole as usize;
        let at = |j: usize| self.history.get(j).copied().unwrap_or(0.0);
        let fraction = self.delay - whole;
        Held { earlier: at(n + 1), later: at(n), split: fraction * period }
    }

    /// The episode's motor on `params` under `actuation`, if the task has one.
    pub fn motor(&self, actuation: &Actuation, params: &KrangParams) -> Option<Motor> {
        actuation.has_motor().then(|| Motor {
            time_constant: actuation.time_constant,
            voltage: (actuation.supply_voltage.is_some() || actuation.supply_voltage_range.is_some())
                .then_some(self.voltage),
            resistance: actuation.winding_resistance,
            emf_per_relative_speed: back_emf_constant(params) * params.gear_ratio,
            inverse_radius: 1.0 / params.wheel_radius,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_back_emf_constant_is_the_reports_torque_constant_per_motor() {
        let p = KrangParams::default();
        // 0.85 N·m/A at each wheel through a 15:1 gear.
        assert!((back_emf_constant(&p) - 0.85 / 15.0).abs() < 1e-15);
        let s = [0.0, 0.5, 0.0, 0.254 * 2.0];
        assert!((motor_speed(&p, &s) - 15.0 * 1.5).abs() < 1e-12);
        let (low, high) = voltage_bounds(24.0, 0.3, back_emf_constant(&p), 0.0);
        assert!((high - 80.0).abs() < 1e-12 && (low + 80.0).abs() < 1e-12);
    }

    #[test]
    fn a_delay_holds_the_older_command_until_its_split() {
        let actuation = Actuation { delay: 1.25, ..Actuation::default() };
        let mut a = Actuator::default();
        a.reset(&actuation, 1.25, 0.0);
        let held: Vec<Held> = [1.0, 2.0, 3.0].iter().map(|&c| a.push(c, 0.002)).collect();
        assert_eq!((held[0].earlier, held[0].later), (0.0, 0.0));
        assert_eq!((held[1].earlier, held[1].later), (0.0, 1.0));
        assert_eq!((held[2].earlier, held[2].later), (1.0, 2.0));
        assert!((held[2].split - 0.0005).abs() < 1e-18);
    }

    use crate::env::batch::{AutoresetMode, Batch, StepArrays};
    use crate::env::config::EnvConfig;
    use crate::env::slot::ResetOverrides;
    use crate::plant::impulse::Impulse;
    use crate::sim::integrate::Stepper;

    /// `n` envs of `config` from the same tilts, each with a kick of its own inside the run.
    fn batch(config: &EnvConfig, n: usize) -> Batch {
        let mut batch = Batch::new(config.clone(), n, AutoresetMode::Disabled, 1).unwrap();
        let overrides: Vec<ResetOverrides> = (0..n)
            .map(|i| ResetOverrides {
                initial_state: Some([0.01 * i as f64 - 0.02, 0.1, 0.0, 0.0]),
                impulse: Some(Some(Impulse {
                    force: 200.0 + 30.0 * i as f64,
                    start: 0.0101 + 0.003 * i as f64,
                    duration: 0.0137,
                })),
                params: None,
            })
            .collect();
        batch.reset(None, &overrides).unwrap();
        batch
    }

    /// Steps `batch` under `commands[k]` at step `k`.
    fn run(batch: &mut Batch, commands: &[Vec<f64>]) -> Vec<StepArrays> {
        commands
            .iter()
            .map(|c| {
                let mut out = StepArrays::zeros(batch.num_envs());
                batch.step(c, out.outputs()).unwrap();
                out
            })
            .collect()
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// Commands of up to ±60 A (beyond the 50 A limit) per step and env.
    fn commands(steps: usize, n: usize) -> Vec<Vec<f64>> {
        (0..steps).map(|k| (0..n).map(|i| 60.0 * ((k * 7 + i * 3) as f64 * 0.37).sin()).collect()).collect()
    }

    #[test]
    fn a_whole_period_delay_is_the_shifted_command_sequence_bit_for_bit() {
        // Five envs: the undelayed batch steps its kick-free periods in the lane kernel, the
        // delayed one every period through the actuator; kicks fall inside the run.
        let (n, steps) = (5, 120);
        let plain = EnvConfig { max_episode_steps: None, ..EnvConfig::default() };
        let given = commands(steps, n);
        for delay in [1usize, 3, 17] {
            let delayed =
                EnvConfig { actuation: Actuation { delay: delay as f64, ..Actuation::default() }, ..plain.clone() };
            let mut shifted = vec![vec![0.0; n]; delay];
            shifted.extend(given[..steps - delay].iter().cloned());
            let a = run(&mut batch(&delayed, n), &given);
            let b = run(&mut batch(&plain, n), &shifted);
            // Env by env (a batch of one) as in the lane kernel (a batch of five).
            let alone = run(&mut batch(&delayed, 1), &given.iter().map(|c| vec![c[0]]).collect::<Vec<_>>());
            for (k, (one, all)) in alone.iter().zip(&a).enumerate() {
                assert_eq!(bits(&one.state), bits(&all.state[..4]), "delay {delay} step {k}");
                assert_eq!(bits(&one.current), bits(&all.current[..1]), "delay {delay} step {k}");
            }
            for (k, (a, b)) in a.iter().zip(&b).enumerate() {
                assert_eq!(bits(&a.state), bits(&b.state), "delay {delay} step {k}");
                assert_eq!(a.observation, b.observation, "delay {delay} step {k}");
                assert_eq!(bits(&a.reward), bits(&b.reward), "delay {delay} step {k}");
                assert_eq!((bits(&a.current), bits(&a.force)), (bits(&b.current), bits(&b.force)), "step {k}");
            }
            assert!(a.iter().any(|s| s.force.iter().any(|&f| f != 0.0)), "kicked periods are compared");
            assert!(a[delay + 2].current.iter().any(|&c| c == 50.0 || c == -50.0), "saturated commands too");
        }
    }

    #[test]
    fn a_fractional_delay_holds_the_older_command_until_the_split() {
        // The period cut by hand at f T into two shorter periods of the plain stepper.
        let (n, steps, delay) = (1, 60, 2.3);
        let config = EnvConfig {
            kick: None,
            max_episode_steps: None,
            actuation: Actuation { delay, ..Actuation::default() },
            ..EnvConfig::default()
        };
        let mut env = Batch::new(config.clone(), n, AutoresetMode::Disabled, 1).unwrap();
        let start = [0.03, -0.1, 0.0, 0.0];
        env.reset(None, &[ResetOverrides { initial_state: Some(start), impulse: Some(None), params: None }]).unwrap();
        let given = commands(steps, n);
        let got = run(&mut env, &given);
        let plant = crate::plant::dynamics::Plant::new(&config.params);
        let period = config.stepper.control_period;
        let (early, late) = (0.3 * period, 0.7 * period);
        let (first, second) = (Stepper::new(early, 1e-3).unwrap(), Stepper::new(late, 1e-3).unwrap());
        let command = |k: i64| if k < 0 { 0.0 } else { given[k as usize][0].clamp(-50.0, 50.0) };
        let mut s = start;
        // Agreement to rounding: the hand-cut pieces start from rounded times.
        const TOL: f64 = 1e-12;
        for (k, out) in got.iter().enumerate() {
            let k = k as i64;
            s = first.advance(&plant, &s, command(k - 3), 0.0, None).0;
            s = second.advance(&plant, &s, command(k - 2), 0.0, None).0;
            for j in 0..4 {
                assert!((out.state[j] - s[j]).abs() <= TOL * s[j].abs().max(1.0), "step {k}: {:?} vs {s:?}", out.state);
            }
            assert_eq!(out.current[0], command(k - 2), "the current at the period's end");
        }
    }

    #[test]
    fn the_current_loop_follows_a_step_as_one_minus_exp() {
        // No voltage limit: the applied current is the loop's, u (1 − e^{−t/τ}) after t.
        let tau = 3e-3;
        let config = EnvConfig {
            kick: None,
            max_episode_steps: None,
            actuation: Actuation { time_constant: tau, ..Actuation::default() },
            ..EnvConfig::default()
        };
        let mut env = Batch::new(config, 1, AutoresetMode::Disabled, 1).unwrap();
        env.reset(None, &[ResetOverrides::default()]).unwrap();
        let got = run(&mut env, &vec![vec![20.0]; 40]);
        // e^{−h/2τ} squared per substep: a few ulps per substep, 80 substeps.
        const TOL: f64 = 1e-12;
        for (k, out) in got.iter().enumerate() {
            let t = (k + 1) as f64 * 0.002;
            let exact = 20.0 * (1.0 - (-t / tau).exp());
            assert!((out.current[0] - exact).abs() < TOL * 20.0, "t = {t}: {} vs {exact}", out.current[0]);
        }
        assert!(got[0].current[0] < 0.5 * 20.0, "the lag is visible within a period");
    }

    #[test]
    fn the_driven_lane_kernel_steps_every_actuation_option_as_one_env_does_bit_for_bit() {
        // Eleven envs (a full chunk of eight in lanes, a tail of three) against each alone
        // (the one-env path), each seeded of its own, on every code path: kicks inside the
        // run, episodes that end and autoreset, per-episode plants, delays and voltages.
        use crate::env::config::{KickDistribution, ParamRange};
        use crate::sim::dispatch::tests::on_baseline;
        let (n, steps) = (11, 400);
        let base = EnvConfig {
            phi_limit: 1e3,
            max_episode_steps: Some(90),
            kick: Some(KickDistribution { start: (0.0, 0.15), duration: 0.0137, ..KickDistribution::default() }),
            param_ranges: vec![ParamRange { field: "body_mass".into(), low: 0.5, high: 2.0 }],
            ..EnvConfig::default()
        };
        let options = [
            Actuation { delay: 1.5, ..Actuation::default() },
            Actuation { delay: 0.9999999999, ..Actuation::default() },
            Actuation { time_constant: ASSUMED_CURRENT_TIME_CONSTANT, ..Actuation::default() },
            Actuation { supply_voltage: Some(12.0), ..Actuation::default() },
            Actuation { delay: 2.0, supply_voltage: Some(24.0), time_constant: 1e-3, ..Actuation::default() },
            Actuation {
                delay_range: Some((0.0, 3.0)),
                time_constant: ASSUMED_CURRENT_TIME_CONSTANT,
                supply_voltage_range: Some((10.0, 24.0)),
                ..Actuation::default()
            },
        ];
        let given = commands(steps, n);
        for actuation in options {
            let config = EnvConfig { actuation, ..base.clone() };
            assert!(config.lane_drive(), "{actuation:?} takes the driven lane kernel");
            let seeds: Vec<(usize, u64)> = (0..n).map(|i| (i, 100 + i as u64)).collect();
            let mut all = Batch::new(config.clone(), n, AutoresetMode::SameStep, 1).unwrap();
            all.seed(&seeds).unwrap();
            all.reset(None, &vec![ResetOverrides::default(); n]).unwrap();
            let together = run(&mut all, &given);
            let mut baseline = Batch::new(config.clone(), n, AutoresetMode::SameStep, 1).unwrap();
            baseline.seed(&seeds).unwrap();
            baseline.reset(None, &vec![ResetOverrides::default(); n]).unwrap();
            let on_sse2 = on_baseline(|| run(&mut baseline, &given));
            let (mut kicked, mut ended, mut clipped, mut inside) = (0, 0, 0, 0);
            for i in 0..n {
                let mut alone = Batch::new(config.clone(), 1, AutoresetMode::SameStep, 1).unwrap();
                alone.seed(&[(0, 100 + i as u64)]).unwrap();
                alone.reset(None, &[ResetOverrides::default()]).unwrap();
                let one = run(&mut alone, &given.iter().map(|c| vec![c[i]]).collect::<Vec<_>>());
                for (k, (one, (all, sse2))) in one.iter().zip(together.iter().zip(&on_sse2)).enumerate() {
                    for out in [all, sse2] {
                        let at = format!("{actuation:?}, env {i}, step {k}");
                        assert_eq!(bits(&one.state), bits(&out.state[4 * i..4 * i + 4]), "{at}");
                        assert_eq!(one.current[0].to_bits(), out.current[i].to_bits(), "{at}");
                        assert_eq!(one.reward[0].to_bits(), out.reward[i].to_bits(), "{at}");
                        assert_eq!(one.force[0].to_bits(), out.force[i].to_bits(), "{at}");
                        assert_eq!(
                            (one.terminated[0], one.truncated[0]),
                            (out.terminated[i], out.truncated[i]),
                            "{at}"
                        );
                    }
                    kicked += usize::from(one.force[0] != 0.0);
                    ended += usize::from(one.truncated[0] || one.terminated[0]);
                    // Under the 12 V bus, periods that end on the voltage bound and periods
                    // well inside it (the lanes' exact clip and their test without
                    // divisions) both occur.
                    if actuation.supply_voltage == Some(12.0) {
                        let p = &base.params;
                        let s: [f64; 4] = one.state[..4].try_into().unwrap();
                        let emf = back_emf_constant(p);
                        let (low, high) = voltage_bounds(12.0, actuation.winding_resistance, emf, motor_speed(p, &s));
                        let c = one.current[0];
                        clipped += usize::from((c - low).abs() < 1e-9 || (c - high).abs() < 1e-9);
                        inside += usize::from(c > low + 1.0 && c < high - 1.0);
                    }
                }
            }
            assert!(kicked > 0 && ended > n, "{actuation:?}: kicks {kicked}, ends {ended}");
            if actuation.supply_voltage == Some(12.0) {
                // 40 A at rest: below the ±60 A commands' 50 A limit.
                assert!(clipped > 50 && inside > 50, "{actuation:?}: {clipped} clipped, {inside} inside");
            }
        }
    }

    /// A plant at rest under a constant 50 A command, through the voltage limit at
    /// `voltage`, for `seconds`; returns the last state and applied current.
    fn hang_and_drive(params: KrangParams, voltage: f64, seconds: f64) -> ([f64; 4], f64) {
        let config = EnvConfig {
            params,
            kick: None,
            phi_limit: 1e3,
            max_episode_steps: None,
            actuation: Actuation {
                supply_voltage: Some(voltage),
                time_constant: ASSUMED_CURRENT_TIME_CONSTANT,
                ..Actuation::default()
            },
            ..EnvConfig::default()
        };
        let mut env = Batch::new(config, 1, AutoresetMode::Disabled, 1).unwrap();
        env.reset(None, &[ResetOverrides { initial_state: Some([0.0; 4]), impulse: Some(None), params: None }])
            .unwrap();
        let mut out = StepArrays::zeros(1);
        for _ in 0..(seconds / 0.002) as usize {
            out = StepArrays::zeros(1);
            env.step(&[50.0], out.outputs()).unwrap();
            assert!(!out.terminated[0]);
        }
        (out.state[..].try_into().unwrap(), out.current[0])
    }

    #[test]
    fn the_steady_speed_under_the_voltage_limit_is_the_closed_form() {
        // A load-free drive: no gravity (so the body has no pendulum mode that keeps it
        // swinging) and a body of 1e5 kg·m² (so that it stays a mount for the motor). Without
        // friction the motor runs up to its no-load speed ω_m = V / k_e, where the back-EMF
        // meets the bus and the current falls to 0. Under the listing's viscous load b,
        // K_f i = b ẋ with i = (V − k_e η (ẋ / r − φ̇)) / R_m at the body's residual spin φ̇:
        // ẋ = (V + k_e η φ̇) / R_m / (b / K_f + k_e η / (r R_m)). The mechanical time constant
        // is about 2 s; 60 s leave e^{−30}.
        // Relative: the body's residual spin (about 1e-3 rad/s from the start-up) leaves a
        // centrifugal torque `m r l φ̇² sin φ` that holds a few µA, 1e-7 of the speed.
        const SPEED_TOL: f64 = 1e-6;
        let voltage = 12.0;
        let mount = KrangParams { gravity: 0.0, body_inertia: 1e5, ..KrangParams::default() };
        let free = KrangParams { viscous_friction: 0.0, ..mount };
        let (s, current) = hang_and_drive(free, voltage, 60.0);
        let no_load = voltage / back_emf_constant(&free);
        let speed = motor_speed(&free, &s);
        assert!((speed / no_load - 1.0).abs() < SPEED_TOL, "{speed} vs {no_load} rad/s");
        assert!(current.abs() < 1e-4, "{current} A at no load");
        let (s, current) = hang_and_drive(mount, voltage, 60.0);
        let (r, ke_eta) = (DEFAULT_WINDING_RESISTANCE, back_emf_constant(&mount) * mount.gear_ratio);
        let x_rate = (voltage + ke_eta * s[1])
            / r
            / (mount.viscous_friction / mount.torque_per_amp + ke_eta / (mount.wheel_radius * r));
        assert!((s[3] / x_rate - 1.0).abs() < SPEED_TOL, "{} vs {x_rate} m/s", s[3]);
        let drive = current * mount.torque_per_amp / (mount.viscous_friction * s[3]);
        // The same centrifugal residue, against a friction torque of 2.7 N·m.
        assert!((drive - 1.0).abs() < 1e-5, "drive torque / friction torque = {drive}");
        assert!(motor_speed(&mount, &s) < 0.97 * no_load, "the load holds it below the no-load speed");
    }

    #[test]
    fn the_applied_current_stays_within_the_voltage_and_current_limits() {
        // A low bus, so that the bound binds near upright (20 A at rest).
        const VOLTAGE: f64 = 6.0;
        let config = EnvConfig {
            max_episode_steps: None,
            phi_limit: 1e3,
            actuation: Actuation {
                supply_voltage: Some(VOLTAGE),
                time_constant: 1e-3,
                delay: 1.5,
                ..Actuation::default()
            },
            ..EnvConfig::default()
        };
        let n = 4;
        let mut b = batch(&config, n);
        let p = config.params;
        let mut bound_hit = 0;
        for (k, out) in run(&mut b, &commands(3000, n)).iter().enumerate() {
            for i in 0..n {
                let s: [f64; 4] = out.state[4 * i..4 * i + 4].try_into().unwrap();
                let (low, high) =
                    voltage_bounds(VOLTAGE, DEFAULT_WINDING_RESISTANCE, back_emf_constant(&p), motor_speed(&p, &s));
                let c = out.current[i];
                // The bound as the stage computes it (through 1/r), to rounding.
                assert!(low - 1e-9 <= c && c <= high + 1e-9, "step {k} env {i}: {c} outside [{low}, {high}]");
                if low < -50.0 && high > 50.0 {
                    assert!(c.abs() <= 50.0, "step {k} env {i}: {c} beyond the current limit");
                }
                bound_hit += usize::from(c > high - 1e-6 || c < low + 1e-6);
            }
        }
        assert!(bound_hit > 100, "the voltage bound binds in {bound_hit} periods");
    }

    #[test]
    fn the_lane_clip_gives_the_scalar_clips_bits_inside_at_and_beyond_the_bounds() {
        // Loop currents inside the bounds, a few ulps from them, on them, beyond them, and
        // values no bound can order (NaN, infinities), at ordinary and extreme speeds: the
        // lanes' test without divisions must never pass a current the exact clip would change.
        let p = KrangParams::default();
        let base = Motor {
            time_constant: 0.0,
            voltage: Some(24.0),
            resistance: DEFAULT_WINDING_RESISTANCE,
            emf_per_relative_speed: back_emf_constant(&p) * p.gear_ratio,
            inverse_radius: 1.0 / p.wheel_radius,
        };
        let mut checked = 0;
        // Fixed motors, and 200 drawn log-uniformly over the accepted ranges.
        let mut motors = vec![(24.0, 0.3), (6.0, 0.3), (20.7, 0.173), (1e4, 100.0), (1e-3, 1e-3)];
        let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
        let mut draw = || {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200 {
            motors.push((10f64.powf(4.0 * draw()), 10f64.powf(-3.0 + 5.0 * draw())));
        }
        for (voltage, resistance) in motors {
            let m = Motor { voltage: Some(voltage), resistance, ..base };
            for speed in [0.0, 0.5, -3.0, 17.3, -250.0, 1e6, f64::NAN, f64::INFINITY] {
                let (phi_rate, x_rate) = (0.25 * speed, 1.25 * speed * p.wheel_radius);
                let relative = x_rate * m.inverse_radius - phi_rate;
                let (low, high) = voltage_bounds(voltage, resistance, m.emf_per_relative_speed, relative);
                let mut currents = vec![0.0, 1.0, -49.9, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
                for bound in [low, high] {
                    let mut c = bound;
                    for _ in 0..6 {
                        c = c.next_down();
                    }
                    for _ in 0..13 {
                        currents.push(c);
                        c = c.next_up();
                    }
                    currents.extend([bound * (1.0 - 1e-11), bound * (1.0 + 1e-11), bound * 0.5, bound * 2.0]);
                }
                for chunk in currents.chunks(4) {
                    // The chunk's currents in lanes 0..4, an ordinary current in the others, so
                    // that a lane near its bound sends the whole chunk through the exact clip
                    // and a chunk well inside passes untouched.
                    let mut lanes = MotorLanes::<8>::splat(&m);
                    lanes.set(7, &Motor { voltage: Some(24.0), ..base });
                    let mut loop_current = [3.0; 8];
                    loop_current[..chunk.len()].copy_from_slice(chunk);
                    let out = lanes.applied(&loop_current, &[phi_rate; 8], &[x_rate; 8]);
                    for l in 0..8 {
                        let motor = if l == 7 { Motor { voltage: Some(24.0), ..base } } else { m };
                        let expected = motor.applied_at(loop_current[l], relative);
                        assert_eq!(
                            out[l].to_bits(),
                            expected.to_bits(),
                            "V {voltage} R {resistance} speed {speed} i {}",
                            loop_current[l]
                        );
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 60_000, "{checked}");
    }

    #[test]
    fn explicitly_off_options_step_as_the_default_task_bit_for_bit() {
        let off = Actuation { winding_resistance: 7.0, ..Actuation::default() };
        assert!(off.is_ideal());
        let config = EnvConfig { noise_std: [0.01, 0.0, 0.0, 0.0], ..EnvConfig::default() };
        let explicit = EnvConfig { actuation: off, ..config.clone() };
        let given = commands(200, 9);
        let a = run(&mut batch(&config, 9), &given);
        let b = run(&mut batch(&explicit, 9), &given);
        assert_eq!(a, b);
    }

    #[test]
    fn invalid_fields_are_named() {
        let cases: Vec<(&str, Actuation)> = vec![
            ("action_delay", Actuation { delay: -1.0, ..Default::default() }),
            ("action_delay", Actuation { delay: f64::NAN, ..Default::default() }),
            ("action_delay", Actuation { delay: 251.0, ..Default::default() }),
            ("action_delay_range", Actuation { delay_range: Some((2.0, 1.0)), ..Default::default() }),
            ("action_delay_range", Actuation { delay: 1.0, delay_range: Some((0.0, 1.0)), ..Default::default() }),
            ("current_time_constant", Actuation { time_constant: -1e-3, ..Default::default() }),
            ("current_time_constant", Actuation { time_constant: f64::INFINITY, ..Default::default() }),
            ("supply_voltage", Actuation { supply_voltage: Some(0.0), ..Default::default() }),
            ("supply_voltage", Actuation { supply_voltage: Some(f64::NAN), ..Default::default() }),
            ("supply_voltage_range", Actuation { supply_voltage_range: Some((0.0, 24.0)), ..Default::default() }),
            (
                "supply_voltage_range",
                Actuation {
                    supply_voltage: Some(24.0),
                    supply_voltage_range: Some((20.0, 24.0)),
                    ..Default::default()
                },
            ),
            ("winding_resistance", Actuation { winding_resistance: 0.0, ..Default::default() }),
        ];
        for (name, actuation) in cases {
            match actuation.validate() {
                Err(KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(Actuation::default().validate().is_ok() && Actuation::default().is_ideal());
    }
}
