//! Snapshots of envs: everything a [`Batch`] needs to continue bit-identically (plant, state,
//! clock, the episode's kick and measurement errors, the random stream), as a versioned byte
//! string.
//!
//! The format is little-endian: a magic, a version, the env count, one fixed-size record per
//! env, and an FNV-1a checksum of everything before it. A snapshot is checked whole before
//! anything changes, so that a corrupt or foreign one is refused with the batch untouched.

use super::batch::Batch;
use super::config::MAX_PHI_BIAS;
use super::sensors::SensorSnapshot;
use super::slot::{diverged, StepInfo, DIVERGENCE_BOUND};
use crate::plant::actuation::{Actuator, MAX_ACTION_DELAY};
use crate::plant::dynamics::State;
use crate::plant::dynamics::STATE_LIMITS;
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::runtime::error::{KrangError, Result};
use crate::sim::backlash::{Contact, Gear};

/// First bytes of every snapshot.
const MAGIC: &[u8; 8] = b"KRANGENV";

/// Version of the format; bumped whenever a record changes (2: the episode's noise std and
/// bias on φ, which a reset may draw; 3: the sensors' state after them, ending each record;
/// 4: then the actuator's latency, bus voltage, loop current and commands on their way; 5: then
/// the gear's width, gap, rotor speed and contact).
pub const SNAPSHOT_VERSION: u32 = 5;

/// Bytes of the header: magic, version, env count.
const HEADER_LEN: usize = 8 + 4 + 8;

/// Bytes of the checksum at the end.
const CHECKSUM_LEN: usize = 8;

/// Period counts from here on are refused: 2⁵³ periods is far past any episode, and below it
/// the counts can be incremented without overflow and the time is exact.
const MAX_PERIODS: u64 = 1 << 53;

/// Everything an env (its [`EnvSlot`](super::slot::EnvSlot) and its
/// [`Episode`](super::slot::Episode)) carries from one step to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct SlotSnapshot {
    /// The state of the env's xoshiro256++ generator, as `Xoshiro256PlusPlus::state` gives it.
    pub rng: [u8; 32],
    /// The true plant parameters of the episode.
    pub params: KrangParams,
    /// The true plant state `[φ, φ̇, x, ẋ]`.
    pub state: State,
    /// The episode's kick.
    pub impulse: Option<Impulse>,
    /// Env steps of the episode so far.
    pub steps: u64,
    /// Control periods of the episode so far.
    pub periods: u64,
    /// The episode has ended.
    pub done: bool,
    /// The last observation and info handed out.
    pub last: (State, StepInfo),
    /// The ending transition of the last step under same-step autoreset, if it ended one.
    pub final_transition: Option<(State, StepInfo)>,
    /// The episode's noise std per component (the config's, or the one its reset drew).
    pub noise_std: State,
    /// The episode's bias on the measured φ, rad (the config's, or the one its reset drew).
    pub phi_bias: f64,
    /// The sensors' state (a default one where the task has none on).
    pub sensors: SensorSnapshot,
    /// The actuator: the episode's latency and bus voltage, the loop current and the commands
    /// on their way (empty where the task has no actuation options).
    pub actuator: Actuator,
    /// The gear: the episode's dead band, the gap, the rotor's speed and the contact (a
    /// default one where the task has no backlash).
    pub gear: Gear,
}

/// A writer of little-endian fields.
struct Writer(Vec<u8>);

impl Writer {
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn flag(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }

    fn floats(&mut self, values: &[f64]) {
        values.iter().for_each(|&v| self.f64(v));
    }

    fn transition(&mut self, (observation, info): &(State, StepInfo)) {
        self.floats(observation);
        self.floats(&info.state);
        self.floats(&[info.current, info.force, info.time]);
        self.flag(info.diverged);
    }
}

/// A reader of the fields [`Writer`] wrote; running out of bytes is a corrupt snapshot.
struct Reader<'a>(&'a [u8]);

fn corrupt(why: impl Into<String>) -> KrangError {
    KrangError::invalid("state", format!("is not a valid env snapshot: {}", why.into()))
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        if self.0.len() < N {
            return Err(corrupt("it ends early"));
        }
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        Ok(head.try_into().expect("split at N"))
    }

    fn u64(&mut self) -> Result<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }

    /// A float that must be finite: no snapshot of a working env holds anything else.
    fn f64(&mut self, what: &str) -> Result<f64> {
        let v = f64::from_le_bytes(self.take::<8>()?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(corrupt(format!("its {what} is not finite")))
        }
    }

    fn flag(&mut self) -> Result<bool> {
        match self.take::<1>()? {
            [0] => Ok(false),
            [1] => Ok(true),
            [b] => Err(corrupt(format!("a flag byte is {b}, not 0 or 1"))),
        }
    }

    /// A state or observation within [`DIVERGENCE_BOUND`]: a batch never keeps one beyond it
    /// (see [`diverged`]), and one beyond it would reach a user as an infinite float32.
    fn four(&mut self, what: &str) -> Result<State> {
        let values = [self.f64(what)?, self.f64(what)?, self.f64(what)?, self.f64(what)?];
        if diverged(&values) {
            return Err(corrupt(format!("its {what} {values:?} is beyond {DIVERGENCE_BOUND:e}")));
        }
        Ok(values)
    }

    fn transition(&mut self) -> Result<(State, StepInfo)> {
        let observation = self.four("observation")?;
        let state = self.four("info state")?;
        let (current, force, time) = (self.f64("current")?, self.f64("force")?, self.f64("time")?);
        let diverged = self.flag()?;
        Ok((observation, StepInfo { state, current, force, time, diverged }))
    }
}

impl SlotSnapshot {
    fn write(&self, w: &mut Writer) {
        w.0.extend_from_slice(&self.rng);
        for name in KrangParams::field_names() {
            w.f64(self.params.get(name).unwrap_or(f64::NAN));
        }
        w.floats(&self.state);
        w.flag(self.impulse.is_some());
        let kick = self.impulse.unwrap_or(Impulse { force: 0.0, start: 0.0, duration: 0.0 });
        w.floats(&[kick.force, kick.start, kick.duration]);
        w.u64(self.steps);
        w.u64(self.periods);
        w.flag(self.done);
        w.transition(&self.last);
        w.flag(self.final_transition.is_some());
        w.transition(&self.final_transition.unwrap_or_default());
        w.floats(&self.noise_std);
        w.f64(self.phi_bias);
        let sensors = &self.sensors;
        w.0.extend_from_slice(&sensors.rng);
        w.floats(&[sensors.gyro_bias, sensors.tilt]);
        w.f64(sensors.count);
        w.floats(&sensors.sample);
        w.flag(sensors.fresh);
        let a = &self.actuator;
        w.floats(&[a.delay, a.voltage, a.loop_current]);
        w.u64(a.history.len() as u64);
        a.history.iter().for_each(|&c| w.f64(c));
        let g = &self.gear;
        w.floats(&[g.width, g.gap, g.rotor_rate]);
        w.u64(match g.contact {
            Contact::Free => 0,
            Contact::Low => 1,
            Contact::High => 2,
        });
    }

    fn read(r: &mut Reader<'_>) -> Result<Self> {
        let rng = r.take::<32>()?;
        if rng.iter().all(|&b| b == 0) {
            // xoshiro never reaches the all-zero state.
            return Err(corrupt("its generator state is all zeros"));
        }
        let mut params = KrangParams::default();
        for name in KrangParams::field_names() {
            let value = r.f64("plant")?;
            params.set(name, value)?;
        }
        params.validate().map_err(|e| corrupt(format!("its plant is invalid ({e})")))?;
        let state = r.four("state")?;
        let has_kick = r.flag()?;
        let (force, start, duration) = (r.f64("kick")?, r.f64("kick")?, r.f64("kick")?);
        if duration < 0.0 {
            return Err(corrupt("its kick has a negative duration"));
        }
        let impulse = has_kick.then_some(Impulse { force, start, duration });
        if let Some(kick) = &impulse {
            kick.validate().map_err(|e| corrupt(format!("its kick is invalid ({e})")))?;
        }
        let steps = r.u64()?;
        let periods = r.u64()?;
        // Every step runs at least one period.
        if steps > periods || periods >= MAX_PERIODS {
            return Err(corrupt(format!("its counts ({steps} steps, {periods} periods) are no episode's")));
        }
        let done = r.flag()?;
        let last = r.transition()?;
        let has_final = r.flag()?;
        let final_transition = r.transition()?;
        // Within the ranges a config accepts, so that a restored episode measures as one of
        // them would.
        let noise_std = [r.f64("noise std")?, r.f64("noise std")?, r.f64("noise std")?, r.f64("noise std")?];
        if !noise_std.iter().zip(STATE_LIMITS).all(|(std, limit)| (0.0..=limit).contains(std)) {
            return Err(corrupt(format!("its noise std {noise_std:?} is outside [0, {STATE_LIMITS:?}]")));
        }
        let phi_bias = r.f64("phi bias")?;
        if phi_bias.abs() > MAX_PHI_BIAS {
            return Err(corrupt(format!("its phi bias {phi_bias:?} is beyond {MAX_PHI_BIAS} rad")));
        }
        // The sample is a reading within the bound the sensors saturate at.
        let sensor_rng = r.take::<32>()?;
        if sensor_rng.iter().all(|&b| b == 0) {
            return Err(corrupt("its sensors' generator state is all zeros"));
        }
        let (gyro_bias, tilt, count) = (r.f64("gyro bias")?, r.f64("filter tilt")?, r.f64("encoder count")?);
        let (sample, fresh) = (r.four("sensor sample")?, r.flag()?);
        let sensors = SensorSnapshot { rng: sensor_rng, gyro_bias, tilt, count, sample, fresh };
        let (delay, voltage, loop_current) = (r.f64("delay")?, r.f64("voltage")?, r.f64("loop current")?);
        if !(0.0..=MAX_ACTION_DELAY).contains(&delay) || voltage < 0.0 {
            return Err(corrupt(format!("its actuator (delay {delay:?}, voltage {voltage:?}) is no task's")));
        }
        let len = r.u64()?;
        // The longest history a task keeps: the commands of the largest delay and one more.
        if len > MAX_ACTION_DELAY as u64 + 2 {
            return Err(corrupt(format!("its command history of {len} entries is longer than any task's")));
        }
        let history = (0..len).map(|_| r.f64("command history")).collect::<Result<_>>()?;
        let actuator = Actuator { delay, voltage, history, loop_current };
        let (width, gap, rotor_rate) = (r.f64("gear width")?, r.f64("gap")?, r.f64("rotor speed")?);
        let contact = match r.u64()? {
            0 => Contact::Free,
            1 => Contact::Low,
            2 => Contact::High,
            other => return Err(corrupt(format!("its gear's contact is {other}, not 0, 1 or 2"))),
        };
        let gear = Gear { width, gap, rotor_rate, contact };
        if !gear.is_valid() {
            return Err(corrupt(format!("its gear {gear:?} is no task's")));
        }
        Ok(SlotSnapshot {
            actuator,
            gear,
            rng,
            params,
            state,
            impulse,
            steps,
            periods,
            done,
            last,
            final_transition: has_final.then_some(final_transition),
            noise_std,
            phi_bias,
            sensors,
        })
    }
}

/// FNV-1a, 64 bits: enough to tell a damaged snapshot from a good one.
fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &b| (hash ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// The snapshot of every env of `batch`.
pub fn encode(batch: &Batch) -> Vec<u8> {
    let mut w = Writer(Vec::new());
    w.0.extend_from_slice(MAGIC);
    w.0.extend_from_slice(&SNAPSHOT_VERSION.to_le_bytes());
    w.u64(batch.num_envs() as u64);
    for env in batch.envs() {
        env.snapshot(batch.config()).write(&mut w);
    }
    let sum = checksum(&w.0);
    w.u64(sum);
    w.0
}

/// The env records of `bytes`, checked whole: the magic, the version, the checksum, the env
/// count against `num_envs` and every field.
pub fn decode(bytes: &[u8], num_envs: usize) -> Result<Vec<SlotSnapshot>> {
    if bytes.len() < HEADER_LEN + CHECKSUM_LEN || &bytes[..8] != MAGIC {
        return Err(corrupt("it does not start as one (wrong magic)"));
    }
    let (body, sum) = bytes.split_at(bytes.len() - CHECKSUM_LEN);
    if checksum(body) != u64::from_le_bytes(sum.try_into().expect("8 bytes")) {
        return Err(corrupt("its checksum does not match (damaged)"));
    }
    let mut r = Reader(&body[8..]);
    let version = u32::from_le_bytes(r.take::<4>()?);
    if version != SNAPSHOT_VERSION {
        return Err(corrupt(format!("it has format version {version}, this build reads {SNAPSHOT_VERSION}")));
    }
    let count = r.u64()?;
    if count != num_envs as u64 {
        return Err(KrangError::invalid(
            "state",
            format!("holds {count} envs, this batch has {num_envs}: restore it into a batch of the same size"),
        ));
    }
    let slots = (0..num_envs).map(|_| SlotSnapshot::read(&mut r)).collect::<Result<Vec<_>>>()?;
    if !r.0.is_empty() {
        return Err(corrupt(format!("{} bytes are left over", r.0.len())));
    }
    Ok(slots)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::EnvConfig;
    use crate::env::slot::AutoresetMode;

    fn stepped_batch(n: usize, steps: usize) -> Batch {
        let config = EnvConfig { noise_std: [0.01, 0.0, 0.0, 0.0], ..EnvConfig::default() };
        let mut batch = Batch::new(config, n, AutoresetMode::SameStep, 1).unwrap();
        batch.seed(&(0..n).map(|i| (i, 7 + i as u64)).collect::<Vec<_>>()).unwrap();
        batch.reset(None, &[Default::default()]).unwrap();
        for k in 0..steps {
            step(&mut batch, k);
        }
        batch
    }

    fn step(batch: &mut Batch, k: usize) -> Vec<f64> {
        let n = batch.num_envs();
        let commands: Vec<f64> = (0..n).map(|i| ((k * 7 + i) % 11) as f64 * 9.0 - 45.0).collect();
        let mut out = crate::env::batch::StepArrays::zeros(n);
        batch.step(&commands, out.outputs()).unwrap();
        out.observation.iter().map(|&v| f64::from(v)).chain(out.reward.iter().copied()).collect()
    }

    #[test]
    fn a_restored_batch_continues_bit_identically() {
        let mut original = stepped_batch(5, 300);
        let bytes = encode(&original);
        let mut restored = Batch::new(original.config().clone(), 5, AutoresetMode::SameStep, 1).unwrap();
        restored.restore(&bytes).unwrap();
        assert_eq!(encode(&restored), bytes);
        for k in 0..3000 {
            let a = step(&mut original, k);
            let b = step(&mut restored, k);
            assert_eq!(
                a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn a_restored_batch_keeps_its_episodes_drawn_noise_and_bias() {
        let config = EnvConfig {
            noise_std_range: Some([(0.0, 0.02), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)]),
            phi_bias_range: Some((-0.05, 0.05)),
            max_episode_steps: Some(100),
            ..EnvConfig::default()
        };
        let n = 4;
        let mut original = Batch::new(config.clone(), n, AutoresetMode::SameStep, 1).unwrap();
        original.seed(&(0..n).map(|i| (i, 70 + i as u64)).collect::<Vec<_>>()).unwrap();
        original.reset(None, &[Default::default()]).unwrap();
        for k in 0..150 {
            step(&mut original, k);
        }
        let bytes = encode(&original);
        // A fresh batch, whose own episodes drew other values.
        let mut restored = Batch::new(config.clone(), n, AutoresetMode::SameStep, 1).unwrap();
        restored.reset(None, &[Default::default()]).unwrap();
        restored.restore(&bytes).unwrap();
        for (a, b) in original.envs().zip(restored.envs()) {
            assert_eq!((a.noise_std(&config), a.phi_bias(&config)), (b.noise_std(&config), b.phi_bias(&config)));
        }
        for k in 0..300 {
            assert_eq!(step(&mut original, k), step(&mut restored, k), "step {k}");
        }
    }

    #[test]
    fn damaged_or_foreign_snapshots_are_refused_and_change_nothing() {
        let mut batch = stepped_batch(2, 10);
        let good = encode(&batch);
        let mut bad = vec![good[..good.len() - 1].to_vec(), b"not a snapshot".to_vec(), Vec::new()];
        for i in [0, 9, 13, 40, good.len() - 1] {
            let mut flipped = good.clone();
            flipped[i] ^= 0x10;
            bad.push(flipped);
        }
        for bytes in &bad {
            assert!(matches!(batch.restore(bytes), Err(KrangError::InvalidArgument { .. })), "{bytes:?}");
            assert_eq!(encode(&batch), good);
        }
        let mut other = stepped_batch(3, 1);
        assert!(other.restore(&good).is_err());
    }

    /// Bytes of the sensors' record at the end of an env's record.
    const SENSOR_RECORD_LEN: usize = 32 + 3 * 8 + 4 * 8 + 1;

    /// `good` with the 8 bytes at `offset` replaced by `value` and the checksum redone.
    fn patched(good: &[u8], offset: usize, value: [u8; 8]) -> Vec<u8> {
        let mut bytes = good[..good.len() - CHECKSUM_LEN].to_vec();
        bytes[offset..offset + 8].copy_from_slice(&value);
        let sum = checksum(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        bytes
    }

    /// Found while writing the `cargo fuzz` targets (fuzz/): a snapshot with a valid checksum
    /// and a finite state far beyond the divergence bound was accepted, and the next step
    /// reported that state as an infinite float32 observation; a huge kick or exhausted counts
    /// were accepted too.
    #[test]
    fn a_snapshot_with_finite_but_impossible_fields_is_refused() {
        let mut batch = stepped_batch(1, 1);
        let good = encode(&batch);
        let state = HEADER_LEN + 32 + 8 * KrangParams::field_names().count();
        let kick = state + 4 * 8 + 1;
        let steps = kick + 3 * 8;
        let periods = steps + 8;
        let observation = periods + 8 + 1;
        let info_state = observation + 4 * 8;
        let mut bad = Vec::new();
        for i in 0..4 {
            for at in [state, observation, info_state] {
                bad.push(patched(&good, at + 8 * i, 1e300_f64.to_le_bytes()));
            }
        }
        bad.push(patched(&good, kick, 1e300_f64.to_le_bytes()));
        bad.push(patched(&good, steps, u64::MAX.to_le_bytes()));
        bad.push(patched(&good, periods, u64::MAX.to_le_bytes()));
        // The record's last fields: the episode's noise std per component, its bias, the
        // sensors' record, then the actuator (delay, voltage, loop current, history length
        // and an empty history), then the gear (width, gap, rotor speed, contact).
        let gear = good.len() - CHECKSUM_LEN - 4 * 8;
        let actuator = gear - 4 * 8;
        bad.push(patched(&good, gear, (-0.01_f64).to_le_bytes()));
        bad.push(patched(&good, gear, 0.2_f64.to_le_bytes()));
        bad.push(patched(&good, gear + 8, 0.01_f64.to_le_bytes()));
        bad.push(patched(&good, gear + 24, 3_u64.to_le_bytes()));
        bad.push(patched(&good, gear + 24, 1_u64.to_le_bytes()));
        let bias = actuator - SENSOR_RECORD_LEN - 8;
        bad.push(patched(&good, actuator, (-1.0_f64).to_le_bytes()));
        bad.push(patched(&good, actuator + 8, (-24.0_f64).to_le_bytes()));
        bad.push(patched(&good, actuator + 24, 1000_u64.to_le_bytes()));
        let noise_std = bias - 4 * 8;
        bad.push(patched(&good, noise_std, (-0.1_f64).to_le_bytes()));
        bad.push(patched(&good, noise_std + 8, 1e300_f64.to_le_bytes()));
        bad.push(patched(&good, bias, 4.0_f64.to_le_bytes()));
        for bytes in &bad {
            assert!(matches!(batch.restore(bytes), Err(KrangError::InvalidArgument { .. })));
            assert_eq!(encode(&batch), good);
        }
        // The same fields at values a batch can reach are accepted.
        let reachable = [(state + 16, 1e29_f64.to_le_bytes()), (kick, 1e4_f64.to_le_bytes())];
        for (at, value) in reachable {
            let mut other = stepped_batch(1, 1);
            other.restore(&patched(&good, at, value)).unwrap();
            let mut out = crate::env::batch::StepArrays::zeros(1);
            other.step(&[0.0], out.outputs()).unwrap();
            assert!(out.observation.iter().all(|v| v.is_finite()), "{:?}", out.observation);
        }
    }

    #[test]
    fn a_snapshot_with_a_valid_checksum_but_bad_fields_is_refused() {
        let mut batch = stepped_batch(1, 1);
        let good = encode(&batch);
        // The first float of the state: after the header, the generator and the plant.
        let offset = HEADER_LEN + 32 + 8 * KrangParams::field_names().count();
        let mut bytes = good[..good.len() - CHECKSUM_LEN].to_vec();
        bytes[offset..offset + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        let sum = checksum(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        assert!(batch.restore(&bytes).is_err());
        assert_eq!(encode(&batch), good);
    }
}
