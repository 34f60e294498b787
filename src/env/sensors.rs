//! Sensors as a robot has them, between the true state and the observation: wheel encoders
//! with a finite count per revolution, an IMU (a gyro with white noise and a random-walk bias,
//! an accelerometer) fused by a complementary filter, all sampled every `period` control
//! periods and held in between. Off by default ([`SensorModel::active`] is false): then none
//! of this runs and the task measures the true state as it always did.
//!
//! Each env draws its sensor errors from a generator of its own, its main generator jumped
//! 2¹²⁸ draws ahead (xoshiro's non-overlapping streams), so that turning a sensor on or off
//! changes no draw of the plant, the start, the kick or the task's Gaussian noise.

use std::f64::consts::TAU;

use rand::distr::{Distribution, StandardUniform};
use rand::SeedableRng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::config::check;
use super::slot::DIVERGENCE_BOUND;
use crate::plant::dynamics::{State, STATE_LIMITS};
use crate::runtime::error::Result;

/// Most control periods per sensor sample: 1000 (2 s at the report's 2 ms); a slower sensor
/// leaves nothing to balance on.
pub const MAX_SENSOR_PERIOD: u64 = 1000;

/// Most encoder counts per wheel revolution, 2³⁰: far finer than any real encoder (a
/// 4096-count motor encoder behind a 20:1 gear gives 81,920), and small enough that counts
/// stay exact in float64 over any distance a robot travels.
pub const MAX_ENCODER_CPR: u64 = 1 << 30;

/// Longest time constant of the complementary filter, s: beyond it the filter is a pure
/// integration of the gyro over any episode.
pub const MAX_TILT_TAU: f64 = 1e4;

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
    /// Time constant `τ` of the complementary filter, s (`sensor_tilt_tau`), in
    /// [0, [`MAX_TILT_TAU`]]; it switches the IMU on. `None`: φ and φ̇ exact.
    pub tilt_tau: Option<f64>,
    /// Std of the gyro's white noise per sample, rad/s (`sensor_gyro_noise`).
    pub gyro_noise: f64,
    /// Std of the gyro bias's random walk, rad/s per √s (`sensor_gyro_bias_walk`).
    pub gyro_bias_walk: f64,
    /// Uniform range of the gyro's bias at reset, rad/s (`sensor_gyro_bias_range`); `None`: 0.
    pub gyro_bias_range: Option<(f64, f64)>,
    /// Std of the accelerometer's tilt noise per sample, rad (`sensor_accel_noise`).
    pub accel_noise: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            period: 1,
            encoder_cpr: None,
            tilt_tau: None,
            gyro_noise: 0.0,
            gyro_bias_walk: 0.0,
            gyro_bias_range: None,
            accel_noise: 0.0,
        }
    }
}

impl SensorModel {
    /// Whether any sensor is on, so that a step samples them; false for the default.
    #[inline(always)]
    pub fn active(&self) -> bool {
        self.period > 1 || self.encoder_cpr.is_some() || self.tilt_tau.is_some()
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
        self.validate_imu()
    }

    /// Checks the IMU's keywords; without `tilt_tau` the others must be off, so that a task
    /// never silently ignores them.
    fn validate_imu(&self) -> Result<()> {
        if let Some(tau) = self.tilt_tau {
            let range = format!("a time in [0, {MAX_TILT_TAU:e}] s or None");
            check((0.0..=MAX_TILT_TAU).contains(&tau), "sensor_tilt_tau", &range, tau)?;
        }
        let rate = STATE_LIMITS[1];
        let within = |name: &str, value: f64, limit: f64, unit: &str| {
            check((0.0..=limit).contains(&value), name, &format!("in [0, {limit}] {unit}"), value)
        };
        within("sensor_gyro_noise", self.gyro_noise, rate, "rad/s")?;
        within("sensor_gyro_bias_walk", self.gyro_bias_walk, rate, "rad/s per sqrt(s)")?;
        within("sensor_accel_noise", self.accel_noise, std::f64::consts::PI, "rad")?;
        if let Some((low, high)) = self.gyro_bias_range {
            check(
                -rate <= low && low <= high && high <= rate,
                "sensor_gyro_bias_range",
                &format!("a range -{rate} <= low <= high <= {rate} in rad/s, or None"),
                format_args!("({low:?}, {high:?})"),
            )?;
        }
        if self.tilt_tau.is_none() {
            let set = [
                ("sensor_gyro_noise", self.gyro_noise != 0.0),
                ("sensor_gyro_bias_walk", self.gyro_bias_walk != 0.0),
                ("sensor_gyro_bias_range", self.gyro_bias_range.is_some()),
                ("sensor_accel_noise", self.accel_noise != 0.0),
            ];
            for (name, is_set) in set {
                check(!is_set, name, "0 (or None) unless sensor_tilt_tau switches the IMU on", "a value")?;
            }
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

/// One env's sensors: their generator, the gyro's bias, the filter's tilt, the encoder's last
/// count, the last sample, and whether it is new.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorState {
    rng: Xoshiro256PlusPlus,
    /// The gyro's current bias, rad/s.
    gyro_bias: f64,
    /// The complementary filter's tilt, rad.
    tilt: f64,
    /// The encoder's last count (a whole number, kept as a float: exact below 2⁵³).
    count: f64,
    /// The last sample `[φ, φ̇, x, ẋ]`, before the task's Gaussian noise and bias.
    sample: State,
    /// A sample was taken since the last observation was made of one.
    fresh: bool,
}

/// What [`SensorState`] carries from one step to the next, for snapshots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSnapshot {
    /// The sensors' xoshiro256++ state.
    pub rng: [u8; 32],
    /// The gyro's bias, rad/s.
    pub gyro_bias: f64,
    /// The filter's tilt, rad.
    pub tilt: f64,
    /// The encoder's last count.
    pub count: f64,
    /// Last sample.
    pub sample: State,
    /// A sample is pending observation.
    pub fresh: bool,
}

impl SensorState {
    /// The sensors of an env whose main generator is `main`: see [`SensorState::seed`].
    pub fn new(main: &Xoshiro256PlusPlus) -> Self {
        let mut sensors =
            SensorState { rng: main.clone(), gyro_bias: 0.0, tilt: 0.0, count: 0.0, sample: [0.0; 4], fresh: false };
        sensors.seed(main);
        sensors
    }

    /// Reseeds the generator from the env's freshly seeded main one: 2¹²⁸ draws ahead of it.
    pub fn seed(&mut self, main: &Xoshiro256PlusPlus) {
        self.rng = main.clone();
        self.rng.jump();
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// Starts an episode at `state` and returns its first sample (already observed). The IMU
    /// draws its bias (one draw even without a range, so that a range shifts no later draw),
    /// and its filter starts from the accelerometer. The encoder's first count has no earlier
    /// one to difference against: its share of ẋ is 0.
    pub fn reset(&mut self, model: &SensorModel, radii: WheelRadii, state: &State) -> State {
        if model.tilt_tau.is_some() {
            let (low, high) = model.gyro_bias_range.unwrap_or((0.0, 0.0));
            let unit: f64 = StandardUniform.sample(&mut self.rng);
            self.gyro_bias = low + (high - low) * unit;
        }
        let (tilt, rate) = self.imu(model, None, state);
        self.count = encoder_count(model, radii, state);
        self.finish(model, radii, state, (tilt, rate), 0.0);
        self.fresh = false;
        self.sample
    }

    /// Samples `state`, `interval` s after the previous sample.
    pub fn sample(&mut self, model: &SensorModel, interval: f64, radii: WheelRadii, state: &State) {
        let imu = self.imu(model, Some(interval), state);
        let count = encoder_count(model, radii, state);
        let counted = count - std::mem::replace(&mut self.count, count);
        self.finish(model, radii, state, imu, counted / interval);
    }

    /// The IMU's tilt and rate of `state` (the true ones without it), `interval` s after the
    /// last sample (`None` at reset, where the filter starts from the accelerometer). The
    /// draws, always in this order: the bias's step, the gyro's noise, the accelerometer's.
    fn imu(&mut self, model: &SensorModel, interval: Option<f64>, state: &State) -> (f64, f64) {
        let [phi, phi_rate, ..] = *state;
        let Some(tau) = model.tilt_tau else { return (phi, phi_rate) };
        if let Some(dt) = interval {
            self.gyro_bias += model.gyro_bias_walk * dt.sqrt() * self.normal();
        }
        let rate = phi_rate + self.gyro_bias + model.gyro_noise * self.normal();
        // The accelerometer's tilt is the true tilt plus white noise: the simplest honest
        // model. A real one also reads the body's own acceleration, which the filter's
        // low-pass on it is there to reject.
        let accel_tilt = phi + model.accel_noise * self.normal();
        self.tilt = match interval {
            None => accel_tilt,
            Some(dt) => {
                let alpha = tau / (tau + dt);
                alpha * (self.tilt + rate * dt) + (1.0 - alpha) * accel_tilt
            }
        };
        (self.tilt, rate)
    }

    /// Stores the sample of `state` as the IMU read it (`tilt`, `rate`), with `count_rate`
    /// counts per second since the last one. Saturated at the divergence bound, as a real
    /// sensor saturates at its range, so that noise and bias on top stay finite in float32.
    fn finish(&mut self, model: &SensorModel, radii: WheelRadii, state: &State, imu: (f64, f64), count_rate: f64) {
        let (phi, phi_rate) = imu;
        let [_, _, mut x, mut x_rate] = *state;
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
        SensorSnapshot {
            rng: self.rng.state(),
            gyro_bias: self.gyro_bias,
            tilt: self.tilt,
            count: self.count,
            sample: self.sample,
            fresh: self.fresh,
        }
    }

    /// The sensors where `snapshot` was taken.
    pub fn restore(snapshot: &SensorSnapshot) -> Self {
        SensorState {
            rng: Xoshiro256PlusPlus::from_seed(snapshot.rng),
            gyro_bias: snapshot.gyro_bias,
            tilt: snapshot.tilt,
            count: snapshot.count,
            sample: snapshot.sample,
            fresh: snapshot.fresh,
        }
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

    /// Sensors with a generator of their own.
    fn fresh() -> SensorState {
        SensorState::new(&Xoshiro256PlusPlus::seed_from_u64(1))
    }

    fn encoder(cpr: u64) -> SensorModel {
        SensorModel { encoder_cpr: Some(cpr), ..SensorModel::default() }
    }

    #[test]
    fn the_encoder_x_lies_within_one_count_below_the_true_x() {
        // Floored counts: the measured x is short of the true one by [0, one count's travel).
        for cpr in [1, 7, 1000, 81_920] {
            let model = encoder(cpr);
            let travel = RADII.nominal * TAU / cpr as f64;
            let mut sensors = fresh();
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
        let mut sensors = fresh();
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
        let mut sensors = fresh();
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
        let [_, _, x, _] = fresh().reset(&model, radii, &[0.0, 0.0, 1.1, 0.0]);
        assert!((x - 1.0).abs() < 1e-5, "{x}");
    }

    fn imu(tau: f64) -> SensorModel {
        SensorModel { tilt_tau: Some(tau), ..SensorModel::default() }
    }

    #[test]
    fn without_noise_or_bias_the_filter_tracks_the_tilt_exactly() {
        // A constant tilt, and a tilt ramping at the rate the gyro reads: the filter's error
        // e obeys e ← α e from e = 0 at reset (the accelerometer's tilt), so it stays 0 up to
        // rounding.
        let dt = 0.002;
        for (phi0, rate) in [(0.1, 0.0), (-0.05, 0.3), (0.0, -1.0)] {
            let mut sensors = fresh();
            let at = |k: usize| [phi0 + rate * k as f64 * dt, rate, 0.0, 0.0];
            let model = imu(0.2);
            assert_eq!(sensors.reset(&model, RADII, &at(0))[..2], at(0)[..2]);
            for k in 1..=2000 {
                sensors.sample(&model, dt, RADII, &at(k));
                let [tilt, measured_rate, ..] = sensors.take().0;
                assert!((tilt - at(k)[0]).abs() <= 1e-12, "step {k}: {tilt} vs {}", at(k)[0]);
                assert_eq!(measured_rate, rate);
            }
        }
    }

    #[test]
    fn a_constant_gyro_bias_leaves_the_steady_tilt_error_b_tau() {
        // φ_est = α(φ_est + b Δt) at rest: the error approaches b α Δt / (1 − α) = b τ as
        // b τ (1 − αᵏ).
        let (dt, tau, b) = (0.002, 0.1, 0.02);
        let model = SensorModel { gyro_bias_range: Some((b, b)), ..imu(tau) };
        let mut sensors = fresh();
        sensors.reset(&model, RADII, &[0.0; 4]);
        let alpha = tau / (tau + dt);
        for k in 1..=2000 {
            sensors.sample(&model, dt, RADII, &[0.0; 4]);
            let [tilt, rate, ..] = sensors.take().0;
            let closed = b * tau * (1.0 - alpha.powi(k));
            assert!((tilt - closed).abs() <= 1e-14, "step {k}: {tilt} vs {closed}");
            assert_eq!(rate, b);
        }
    }

    #[test]
    fn the_encoder_x_adds_the_filters_tilt() {
        // The robot adds its own tilt estimate back to the encoder's relative angle.
        let model = SensorModel { encoder_cpr: Some(1 << 24), gyro_bias_range: Some((0.05, 0.05)), ..imu(0.5) };
        let mut sensors = fresh();
        sensors.reset(&model, RADII, &[0.0; 4]);
        sensors.sample(&model, 0.01, RADII, &[0.0; 4]);
        let [tilt, _, x, _] = sensors.take().0;
        assert!(tilt > 0.0);
        assert!((x - RADII.nominal * tilt).abs() < 1e-6, "{x} vs {}", RADII.nominal * tilt);
    }

    #[test]
    fn seeded_sensors_repeat_and_differ_from_the_main_stream() {
        let model = SensorModel { gyro_noise: 0.1, accel_noise: 0.01, gyro_bias_walk: 0.01, ..imu(0.3) };
        let main = Xoshiro256PlusPlus::seed_from_u64(9);
        let readings = |mut sensors: SensorState| {
            (0..50)
                .map(|_| {
                    sensors.sample(&model, 0.002, RADII, &[0.0; 4]);
                    sensors.take().0[1]
                })
                .collect::<Vec<_>>()
        };
        let a = readings(SensorState::new(&main));
        assert_eq!(a, readings(SensorState::new(&main)));
        assert_ne!(a, readings(SensorState::new(&Xoshiro256PlusPlus::seed_from_u64(10))));
        let mut unjumped = main.clone();
        let first: f64 = StandardNormal.sample(&mut unjumped);
        assert_ne!(a[0], 0.1 * first, "not the main stream's first draw");
    }

    #[test]
    fn bad_values_are_named_with_their_range() {
        let cases = [
            ("sensor_period", SensorModel { period: 0, ..SensorModel::default() }),
            ("sensor_period", SensorModel { period: MAX_SENSOR_PERIOD + 1, ..SensorModel::default() }),
            ("sensor_encoder_cpr", encoder(0)),
            ("sensor_encoder_cpr", encoder(MAX_ENCODER_CPR + 1)),
            ("sensor_tilt_tau", imu(-0.1)),
            ("sensor_tilt_tau", imu(f64::NAN)),
            ("sensor_tilt_tau", imu(2e4)),
            ("sensor_gyro_noise", SensorModel { gyro_noise: -1.0, ..imu(0.1) }),
            ("sensor_gyro_noise", SensorModel { gyro_noise: 1e3, ..imu(0.1) }),
            ("sensor_gyro_bias_walk", SensorModel { gyro_bias_walk: f64::INFINITY, ..imu(0.1) }),
            ("sensor_gyro_bias_range", SensorModel { gyro_bias_range: Some((0.1, -0.1)), ..imu(0.1) }),
            ("sensor_gyro_bias_range", SensorModel { gyro_bias_range: Some((f64::NAN, 0.1)), ..imu(0.1) }),
            ("sensor_accel_noise", SensorModel { accel_noise: 4.0, ..imu(0.1) }),
            // The IMU's errors without its filter.
            ("sensor_gyro_noise", SensorModel { gyro_noise: 0.1, ..SensorModel::default() }),
            ("sensor_gyro_bias_range", SensorModel { gyro_bias_range: Some((0.0, 0.0)), ..SensorModel::default() }),
            ("sensor_accel_noise", SensorModel { accel_noise: 0.1, ..SensorModel::default() }),
        ];
        for (name, model) in cases {
            match model.validate() {
                Err(crate::runtime::error::KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(SensorModel::default().validate().is_ok() && !SensorModel::default().active());
    }
}
