//! Sensors as a robot has them, between the true state and the observation: wheel encoders
//! with a finite count per revolution, sampled every `period` control periods and held in
//! between. Off by default ([`SensorModel::active`] is
//! false): then none of this runs and the task measures the true state as it always did.

use std::f64::consts::TAU;

use super::config::check;
use super::slot::DIVERGENCE_BOUND;
use crate::dynamics::State;
use crate::error::Result;

/// Most control periods per sensor sample: 1000 (2 s at the report's 2 ms); a slower sensor
/// leaves nothing to balance on.
pub const MAX_SENSOR_PERIOD: u64 = 1000;

/// Most encoder counts per wheel revolution, 2³⁰: far finer than any real encoder (a
/// 4096-count motor encoder behind a 20:1 gear gives 81,920), and small enough that counts
/// stay exact in float64 over any distance a robot travels.
pub const MAX_ENCODER_CPR: u64 = 1 << 30;

/// How the state is measured (the `sensor_*` task keywords); the default measures it exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Control periods per sample (`sensor_period`), in [1, [`MAX_SENSOR_PERIOD`]]; between
    /// samples the observation holds the last one.
    pub period: u64,
    /// Encoder counts per wheel revolution relative to the body (`sensor_encoder_cpr`), in
    /// [1, [`MAX_ENCODER_CPR`]]; an encoder of `c` counts on the motor shaft behind the gear
    /// `η` has `c·η`. `None`: x and ẋ exact.
    pub encoder_cpr: Option<u64>,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel { period: 1, encoder_cpr: None }
    }
}

impl SensorModel {
    /// Whether any sensor is on, so that a step samples them; false for the default.
    #[inline(always)]
    pub fn active(&self) -> bool {
        self.period > 1 || self.encoder_cpr.is_some()
    }

    /// The time between two samples under `control_period`, s.
    #[inline(always)]
    pub fn interval(&self, control_period: f64) -> f64 {
        self.period as f64 * control_period
    }

    /// Whether the end of the episode's `periods`-th control period takes a sample.
    #[inline(always)]
    pub fn samples_at(&self, periods: u64) -> bool {
        self.period == 1 || periods % self.period == 0
    }

    /// Checks every field; errors name the keyword and its valid range.
    pub fn validate(&self) -> Result<()> {
        let most = MAX_SENSOR_PERIOD;
        check((1..=most).contains(&self.period), "sensor_period", &format!("an integer in [1, {most}]"), self.period)?;
        if let Some(cpr) = self.encoder_cpr {
            check(
                (1..=MAX_ENCODER_CPR).contains(&cpr),
                "sensor_encoder_cpr",
                &format!("an integer in [1, {MAX_ENCODER_CPR}] or None"),
                cpr,
            )?;
        }
        Ok(())
    }
}

/// The true plant's wheel radius (what turns the wheel) and the nominal one (what the robot's
/// software believes, and converts counts to metres with), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelRadii {
    /// The true plant's radius, m.
    pub actual: f64,
    /// The nominal plant's radius, m.
    pub nominal: f64,
}

/// One env's sensors: the encoder's last count, the last sample, and whether it is new.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SensorState {
    /// The encoder's last count (a whole number, kept as a float: exact below 2⁵³).
    count: f64,
    /// The last sample `[φ, φ̇, x, ẋ]`, before the task's Gaussian noise and bias.
    sample: State,
    /// A sample was taken since the last observation was made of one.
    fresh: bool,
}

/// What [`SensorState`] carries from one step to the next, for snapshots.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSnapshot {
    /// The encoder's last count.
    pub count: f64,
    /// Last sample.
    pub sample: State,
    /// A sample is pending observation.
    pub fresh: bool,
}

impl SensorState {
    /// Starts an episode at `state` and returns its first sample (already observed). The
    /// encoder's first count has no earlier one to difference against: its share of ẋ is 0.
    pub fn reset(&mut self, model: &SensorModel, radii: WheelRadii, state: &State) -> State {
        self.count = encoder_count(model, radii, state);
        self.finish(model, radii, state, 0.0);
        self.fresh = false;
        self.sample
    }

    /// Samples `state`, `interval` s after the previous sample.
    pub fn sample(&mut self, model: &SensorModel, interval: f64, radii: WheelRadii, state: &State) {
        let count = encoder_count(model, radii, state);
        let counted = count - std::mem::replace(&mut self.count, count);
        self.finish(model, radii, state, counted / interval);
    }

    /// Stores the sample of `state`, with `count_rate` counts per second since the last one.
    /// Saturated at the divergence bound, as a real sensor saturates at its range, so that
    /// noise and bias on top stay finite in float32.
    fn finish(&mut self, model: &SensorModel, radii: WheelRadii, state: &State, count_rate: f64) {
        let [phi, phi_rate, mut x, mut x_rate] = *state;
        if let Some(cpr) = model.encoder_cpr {
            // The robot's wheel angle is the encoder's angle, relative to the body, plus the
            // body's tilt; its x is that angle times the radius it believes.
            let step = TAU / cpr as f64;
            x = radii.nominal * (self.count * step + phi);
            x_rate = radii.nominal * (count_rate * step + phi_rate);
        }
        self.sample = [phi, phi_rate, x, x_rate].map(|v| v.clamp(-DIVERGENCE_BOUND, DIVERGENCE_BOUND));
        self.fresh = true;
    }

    /// The last sample, and whether it is new since the last call (then the caller measures it
    /// afresh; otherwise it holds its last observation).
    #[inline(always)]
    pub fn take(&mut self) -> (State, bool) {
        (self.sample, std::mem::replace(&mut self.fresh, false))
    }

    /// Everything the sensors carry from one step to the next.
    pub fn snapshot(&self) -> SensorSnapshot {
        SensorSnapshot { count: self.count, sample: self.sample, fresh: self.fresh }
    }

    /// The sensors where `snapshot` was taken.
    pub fn restore(snapshot: &SensorSnapshot) -> Self {
        SensorState { count: snapshot.count, sample: snapshot.sample, fresh: snapshot.fresh }
    }
}

/// The encoder's count of `state`: the wheel's angle relative to the body, `x / r − φ` (the
/// report's kinematics, section 3.2: the wheel turns by `−x/r`, the motor on the body by
/// `−(x/r − φ)`; the sign is the count's direction), floored to whole counts as a counter of
/// passed edges does. 0 without an encoder.
fn encoder_count(model: &SensorModel, radii: WheelRadii, state: &State) -> f64 {
    model.encoder_cpr.map_or(0.0, |cpr| ((state[2] / radii.actual - state[0]) * (cpr as f64 / TAU)).floor())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The listing's radius (10 in), true and believed alike.
    const RADII: WheelRadii = WheelRadii { actual: 0.254, nominal: 0.254 };

    /// Room for the rounding of `x / r − φ` and back: a few ulp of the numbers involved.
    const ROUNDING: f64 = 1e-12;

    fn encoder(cpr: u64) -> SensorModel {
        SensorModel { encoder_cpr: Some(cpr), ..SensorModel::default() }
    }

    #[test]
    fn the_encoder_x_lies_within_one_count_below_the_true_x() {
        // Floored counts: the measured x is short of the true one by [0, one count's travel).
        for cpr in [1, 7, 1000, 81_920] {
            let model = encoder(cpr);
            let travel = RADII.nominal * TAU / cpr as f64;
            let mut sensors = SensorState::default();
            let mut largest: f64 = 0.0;
            for k in 0..2000 {
                let t = k as f64 * 0.37;
                let state = [0.3 * t.sin(), 0.1, 5.0 * (0.1 * t).cos() - 2.0, 0.0];
                let [_, _, x, _] = sensors.reset(&model, RADII, &state);
                let short = state[2] - x;
                assert!(-ROUNDING <= short && short < travel + ROUNDING, "cpr {cpr}: {short} of {travel}");
                largest = largest.max(short);
            }
            assert!(largest > 0.9 * travel, "cpr {cpr}: the bound is reached ({largest} of {travel})");
        }
    }

    #[test]
    fn the_encoder_speed_at_constant_speed_is_the_count_difference() {
        // x = v t with v T = 2.5 counts' travel per sample: the counts advance by 2 and 3 in
        // turn, so ẋ reads 2 or 3 counts' travel per sample period, half the samples each, and
        // its mean is v.
        let (cpr, period) = (2048, 0.002);
        let travel = RADII.nominal * TAU / cpr as f64;
        let speed = 2.5 * travel / period;
        let model = encoder(cpr);
        let mut sensors = SensorState::default();
        // Started a quarter count in, so that no sample falls on an edge.
        let at = |k: usize| [0.0, 0.0, (k as f64 + 0.1) * speed * period, speed];
        assert_eq!(sensors.reset(&model, RADII, &at(0))[3], 0.0, "no earlier count at reset");
        let mut readings = Vec::new();
        for k in 1..=1000 {
            sensors.sample(&model, period, RADII, &at(k));
            readings.push(sensors.take().0[3]);
        }
        let (low, high) = (2.0 * travel / period, 3.0 * travel / period);
        for (k, v) in readings.iter().enumerate() {
            let nearest = if (v - low).abs() < (v - high).abs() { low } else { high };
            assert!((v - nearest).abs() <= 1e-9 * high, "sample {k}: {v} is neither {low} nor {high}");
        }
        let lows = readings.iter().filter(|&&v| (v - low).abs() < (v - high).abs()).count();
        assert_eq!(lows, 500);
        let mean = readings.iter().sum::<f64>() / readings.len() as f64;
        assert!((mean - speed).abs() <= 1e-9 * speed, "{mean} vs {speed}");
    }

    #[test]
    fn the_encoder_counts_the_wheel_relative_to_the_body() {
        // A body tilting about a wheel at rest turns the motor relative to the body, and the
        // robot, adding its tilt back, still finds x = 0 (to within one count).
        let model = encoder(4096);
        let travel = RADII.nominal * TAU / 4096.0;
        let mut sensors = SensorState::default();
        for phi in [-0.3, -0.01, 0.0, 0.02, 0.4] {
            let [_, _, x, _] = sensors.reset(&model, RADII, &[phi, 0.0, 0.0, 0.0]);
            assert!((-travel..=ROUNDING).contains(&x), "phi {phi}: x {x}");
            assert_eq!(sensors.count, (-phi * 4096.0 / TAU).floor(), "phi {phi}");
        }
    }

    #[test]
    fn the_nominal_radius_converts_the_true_wheel_turn() {
        // A wheel 10 % larger than believed travels 10 % further per count.
        let model = encoder(1 << 20);
        let radii = WheelRadii { actual: 0.254 * 1.1, nominal: 0.254 };
        let [_, _, x, _] = SensorState::default().reset(&model, radii, &[0.0, 0.0, 1.1, 0.0]);
        assert!((x - 1.0).abs() < 1e-5, "{x}");
    }

    #[test]
    fn bad_values_are_named_with_their_range() {
        let cases = [
            ("sensor_period", SensorModel { period: 0, ..SensorModel::default() }),
            ("sensor_period", SensorModel { period: MAX_SENSOR_PERIOD + 1, ..SensorModel::default() }),
            ("sensor_encoder_cpr", encoder(0)),
            ("sensor_encoder_cpr", encoder(MAX_ENCODER_CPR + 1)),
        ];
        for (name, model) in cases {
            match model.validate() {
                Err(crate::error::KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(SensorModel::default().validate().is_ok() && !SensorModel::default().active());
    }
}
