//! Sensors as a robot has them, between the true state and the observation: sampled every
//! `period` control periods and held in between. Off by default ([`SensorModel::active`] is
//! false): then none of this runs and the task measures the true state as it always did.

use super::config::check;
use super::slot::DIVERGENCE_BOUND;
use crate::dynamics::State;
use crate::error::Result;

/// Most control periods per sensor sample: 1000 (2 s at the report's 2 ms); a slower sensor
/// leaves nothing to balance on.
pub const MAX_SENSOR_PERIOD: u64 = 1000;

/// How the state is measured (the `sensor_*` task keywords); the default measures it exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Control periods per sample (`sensor_period`), in [1, [`MAX_SENSOR_PERIOD`]]; between
    /// samples the observation holds the last one.
    pub period: u64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel { period: 1 }
    }
}

impl SensorModel {
    /// Whether any sensor is on, so that a step samples them; false for the default.
    #[inline(always)]
    pub fn active(&self) -> bool {
        self.period > 1
    }

    /// Whether the end of the episode's `periods`-th control period takes a sample.
    #[inline(always)]
    pub fn samples_at(&self, periods: u64) -> bool {
        self.period == 1 || periods % self.period == 0
    }

    /// Checks every field; errors name the keyword and its valid range.
    pub fn validate(&self) -> Result<()> {
        let most = MAX_SENSOR_PERIOD;
        check((1..=most).contains(&self.period), "sensor_period", &format!("an integer in [1, {most}]"), self.period)
    }
}

/// One env's sensors: the last sample, and whether it is new.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SensorState {
    /// The last sample `[φ, φ̇, x, ẋ]`, before the task's Gaussian noise and bias.
    sample: State,
    /// A sample was taken since the last observation was made of one.
    fresh: bool,
}

/// What [`SensorState`] carries from one step to the next, for snapshots.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSnapshot {
    /// Last sample.
    pub sample: State,
    /// A sample is pending observation.
    pub fresh: bool,
}

impl SensorState {
    /// Starts an episode at `state` and returns its first sample (already observed).
    pub fn reset(&mut self, model: &SensorModel, state: &State) -> State {
        self.sample(model, state);
        self.fresh = false;
        self.sample
    }

    /// Samples `state`.
    pub fn sample(&mut self, _model: &SensorModel, state: &State) {
        self.finish(*state);
    }

    /// Stores a sample, saturated at the divergence bound as a real sensor saturates at its
    /// range, so that noise and bias on top stay finite in float32.
    fn finish(&mut self, sample: State) {
        self.sample = sample.map(|v| v.clamp(-DIVERGENCE_BOUND, DIVERGENCE_BOUND));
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
        SensorSnapshot { sample: self.sample, fresh: self.fresh }
    }

    /// The sensors where `snapshot` was taken.
    pub fn restore(snapshot: &SensorSnapshot) -> Self {
        SensorState { sample: snapshot.sample, fresh: snapshot.fresh }
    }
}
