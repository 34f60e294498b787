//! N environments in one struct, stepped by one call, optionally over several threads.
//!
//! Each env owns its random generator, so a batch's trajectories are the same whatever the
//! thread count, and env `i` of a batch is bit-identical to a batch of one seeded the same.

use std::sync::atomic::{AtomicBool, Ordering};

use super::config::{check_env_count, EnvConfig};
use super::drive::DriveCache;
use super::gymnasium_seed;
use super::lanes::EpisodeLanes;
pub use super::slot::AutoresetMode;
use super::slot::{EnvSlot, Episode, ResetOverrides, StepInfo};
use super::snapshot::SlotSnapshot;
use crate::kernel::lanes::PlantLanes;
use crate::plant::dynamics::{check_state, Plant, State};
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::runtime::alloc::{try_filled, try_with_capacity};
use crate::runtime::error::{KrangError, Result};
use crate::runtime::pool::WorkerPool;
use crate::sim::backlash::Gear;
use crate::sim::dispatch::LANES;

use super::step_engine::{PlantCache, Task, MIN_ENVS_PER_THREAD};
pub use super::step_outputs::{StepArrays, StepBuffers, StepOutputs};

/// N environments sharing one [`EnvConfig`].
///
/// Env `i` is `slots[i]` (its generator, plant and kick) with lane `i % LANES` of
/// `episodes[i / LANES]` (its state, clocks and step totals): what a step touches lies in
/// contiguous arrays in the lane kernel's layout, and the slots are read only where an env
/// needs them (resets, kicks, noise, changed plants).
pub struct Batch {
    config: EnvConfig,
    slots: Vec<EnvSlot>,
    episodes: Vec<EpisodeLanes>,
    /// The plant constants of each chunk of [`LANES`] envs, as the lane kernel reads them.
    plant_caches: Vec<PlantCache>,
    /// The config's nominal plant in every lane: what a chunk whose envs all have the nominal
    /// plant reads instead of its cache, so that the common case reads one copy from L1.
    nominal_plants: PlantLanes<LANES>,
    autoreset: AutoresetMode,
    pool: WorkerPool,
    /// A step stopped part-way (see [`Batch::step_interruptible`]): some envs ran fewer control
    /// periods than others and no transition was written, so the envs must be reset (or a
    /// snapshot restored) before the next step.
    interrupted: bool,
}

/// One env of a batch, read-only: its slot and its episode.
#[derive(Clone, Copy)]
pub struct EnvView<'a> {
    slot: &'a EnvSlot,
    episode: Episode,
}

impl EnvView<'_> {
    /// The true plant state `[φ, φ̇, x, ẋ]`.
    pub fn state(&self) -> &State {
        self.episode.state()
    }

    /// The true parameters of the current episode.
    pub fn params(&self) -> &KrangParams {
        self.slot.params()
    }

    /// The current episode's kick, if any.
    pub fn impulse(&self) -> Option<&Impulse> {
        self.slot.impulse()
    }

    /// Time since the episode started, s.
    pub fn time(&self, config: &EnvConfig) -> f64 {
        self.episode.time(config)
    }

    /// The current episode's noise std per component (see [`EnvSlot::noise_std`]).
    pub fn noise_std(&self, config: &EnvConfig) -> State {
        self.slot.noise_std(config)
    }

    /// The current episode's bias on the measured φ, rad (see [`EnvSlot::phi_bias`]).
    pub fn phi_bias(&self, config: &EnvConfig) -> f64 {
        self.slot.phi_bias(config)
    }

    /// The current episode's latency, control periods (see [`EnvSlot::action_delay`]).
    pub fn action_delay(&self, config: &EnvConfig) -> f64 {
        self.slot.action_delay(config)
    }

    /// The current episode's bus voltage, V, if any (see [`EnvSlot::supply_voltage`]).
    pub fn supply_voltage(&self, config: &EnvConfig) -> Option<f64> {
        self.slot.supply_voltage(config)
    }

    /// The current episode's dead band, rad (see [`EnvSlot::backlash`]).
    pub fn backlash(&self, config: &EnvConfig) -> f64 {
        self.slot.backlash(config)
    }

    /// The gear's state (see [`EnvSlot::gear`]).
    pub fn gear(&self) -> &Gear {
        self.slot.gear()
    }

    /// The last observation and info this env handed out.
    pub fn last(&self, config: &EnvConfig) -> (State, StepInfo) {
        self.slot.last(config, &self.episode)
    }

    /// Under same-step autoreset: the ending observation and info, if the last step ended an
    /// episode.
    pub fn final_transition(&self) -> Option<(State, StepInfo)> {
        self.slot.final_transition(&self.episode).copied()
    }

    /// Everything this env carries from one step to the next (see [`super::snapshot`]).
    pub fn snapshot(&self, config: &EnvConfig) -> SlotSnapshot {
        self.slot.snapshot(config, &self.episode)
    }
}

impl Batch {
    /// `num_envs` envs (1 to [`MAX_NUM_ENVS`](super::config::MAX_NUM_ENVS)) under `config`,
    /// stepped on `num_threads` threads (1 to [`MAX_NUM_THREADS`](crate::runtime::pool::MAX_NUM_THREADS)).
    /// Env `i`'s generator starts seeded with `i`; reseed with [`Batch::seed`]. Memory that
    /// cannot be had is [`KrangError::OutOfMemory`], never an abort.
    pub fn new(config: EnvConfig, num_envs: usize, autoreset: AutoresetMode, num_threads: usize) -> Result<Self> {
        config.validate()?;
        check_env_count("num_envs", num_envs)?;
        let pool = WorkerPool::new(num_threads)?;
        let mut slots = try_with_capacity("num_envs", num_envs)?;
        slots.extend((0..num_envs as u64).map(EnvSlot::new));
        for slot in slots.iter_mut() {
            slot.reserve_actuator(&config)?;
        }
        let chunks = num_envs.div_ceil(LANES);
        let episodes = try_filled("num_envs", chunks, EpisodeLanes::default())?;
        let nominal_plants = PlantLanes::splat(&Plant::new(&config.params));
        let cache = PlantCache { plants: nominal_plants, versions: [None; LANES], drive: DriveCache::default() };
        let plant_caches = try_filled("num_envs", chunks, cache)?;
        Ok(Batch { config, slots, episodes, plant_caches, nominal_plants, autoreset, pool, interrupted: false })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// The shared task config.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// Number of threads a step may use.
    pub fn num_threads(&self) -> usize {
        self.pool.threads()
    }

    /// Env `index`, if it exists.
    pub fn env(&self, index: usize) -> Option<EnvView<'_>> {
        (index < self.slots.len()).then(|| self.view(index))
    }

    /// Every env, in order.
    pub fn envs(&self) -> impl ExactSizeIterator<Item = EnvView<'_>> + '_ {
        (0..self.slots.len()).map(|i| self.view(i))
    }

    /// Env `i` (< N): its slot with its lane's episode.
    fn view(&self, i: usize) -> EnvView<'_> {
        EnvView { slot: &self.slots[i], episode: self.episodes[i / LANES].get(i % LANES) }
    }

    /// What happens to an env whose episode ended.
    pub fn autoreset(&self) -> AutoresetMode {
        self.autoreset
    }

    /// The snapshot of every env, a versioned byte string (see [`super::snapshot`]).
    pub fn snapshot(&self) -> Vec<u8> {
        super::snapshot::encode(self)
    }

    /// Puts every env where the snapshot `bytes` of a batch of as many envs was taken; a
    /// corrupt or foreign snapshot is refused and nothing changes.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let snapshots = super::snapshot::decode(bytes, self.slots.len())?;
        let config = &self.config;
        if !snapshots.iter().all(|s| EnvSlot::actuator_fits(config, s) && EnvSlot::gear_fits(config, s)) {
            return Err(KrangError::invalid(
                "state",
                "was taken under another action_delay, actuation or backlash setting: restore it into a batch of the \
                 same task",
            ));
        }
        for (i, (slot, s)) in self.slots.iter_mut().zip(&snapshots).enumerate() {
            self.episodes[i / LANES].with_episode(i % LANES, slot, |slot, episode| slot.restore(config, episode, s));
        }
        // Every env is where the snapshot was taken, so an interrupted step left nothing behind.
        self.interrupted = false;
        Ok(())
    }

    /// Reseeds env `index` with `seed` for each pair; indices are checked before any change.
    pub fn seed(&mut self, seeds: &[(usize, u64)]) -> Result<()> {
        let n = self.slots.len();
        if let Some((bad, _)) = seeds.iter().find(|(i, _)| *i >= n) {
            return Err(KrangError::invalid("seed", format!("env index must be in 0..{n}, got {bad}")));
        }
        for (index, seed) in seeds {
            self.slots[*index].seed(*seed);
        }
        Ok(())
    }

    /// Reseeds env `i` where `mask` is true (every env when `None`) as the single env reset
    /// with the Gymnasium seed `seeds[i]` seeds its own (see [`gymnasium_seed`]); lengths are
    /// checked before any change.
    pub fn seed_gymnasium(&mut self, seeds: &[u64], mask: Option<&[bool]>) -> Result<()> {
        self.check_len("seed", seeds.len())?;
        if let Some(mask) = mask {
            self.check_len("reset_mask", mask.len())?;
        }
        for (i, (slot, seed)) in self.slots.iter_mut().zip(seeds).enumerate() {
            if mask.is_none_or(|m| m[i]) {
                slot.seed(gymnasium_seed::native_seed(*seed));
            }
        }
        Ok(())
    }

    /// Resets the envs where `mask` is true (all when `None`) with `overrides` (one for all
    /// envs, or one per env) and returns every env's current observation and info: the new
    /// ones where reset, the last ones elsewhere.
    pub fn reset(&mut self, mask: Option<&[bool]>, overrides: &[ResetOverrides]) -> Result<Vec<(State, StepInfo)>> {
        self.check_reset(mask, overrides)?;
        if mask.is_none_or(|m| m.iter().all(|&r| r)) {
            // Every env starts afresh, whatever an interrupted step left.
            self.interrupted = false;
        }
        let config = &self.config;
        let episodes = &mut self.episodes;
        Ok(self
            .slots
            .iter_mut()
            .enumerate()
            .map(|(i, slot)| {
                let lanes = &mut episodes[i / LANES];
                if mask.is_none_or(|m| m[i]) {
                    let o = &overrides[i.min(overrides.len() - 1)];
                    lanes.with_episode(i % LANES, slot, |slot, episode| slot.reset(config, episode, o))
                } else {
                    slot.last(config, &lanes.get(i % LANES))
                }
            })
            .collect())
    }

    /// Steps every env under its commanded current (A) and writes the transitions to `out`;
    /// returns how many envs ended an episode under same-step autoreset (their ending
    /// transitions are in [`EnvSlot::final_transition`]). The commands and the output sizes
    /// are checked before any env moves.
    pub fn step(&mut self, commands: &[f64], out: StepOutputs<'_>) -> Result<usize> {
        self.step_interruptible(commands, out, &AtomicBool::new(false))
    }

    /// [`Batch::step`], stopping with [`KrangError::Interrupted`] soon after `stop` becomes
    /// true (set from another thread): each chunk of envs looks at it before every control
    /// period. A stopped step leaves the envs part-way through it, so the batch then refuses
    /// to step ([`KrangError::NeedsReset`]) until every env is reset or a snapshot restored.
    pub fn step_interruptible(&mut self, commands: &[f64], out: StepOutputs<'_>, stop: &AtomicBool) -> Result<usize> {
        self.check_whole()?;
        self.check_commands(commands)?;
        self.check_len("outputs", out.len())?;
        let task = Task {
            config: &self.config,
            mode: self.autoreset,
            nominal_plants: &self.nominal_plants,
            noisy: super::slot::noisy(&self.config),
            drawn_bias: self.config.phi_bias_range.is_some(),
            stop,
            sensing: self.config.sensor.active(),
            ideal_drive: self.config.ideal_drive(),
            whole_delay: self.config.whole_delay_only(),
            lane_drive: self.config.lane_drive(),
        };
        // Handing work to the pool costs tens of µs: below two threads' worth of envs one
        // thread steps them all.
        let (slots, episodes, caches) = (&mut self.slots, &mut self.episodes, &mut self.plant_caches);
        let finals = match self.pool.get()? {
            Some(pool) if slots.len() >= 2 * MIN_ENVS_PER_THREAD => {
                pool.install(|| task.step_range(slots, episodes, caches, commands, out, true))
            }
            _ => task.step_range(slots, episodes, caches, commands, out, false),
        };
        // A flag raised after the last chunk's last period costs a reset too: the chunks do
        // not say whether they finished, and a step is whole or refused.
        if stop.load(Ordering::Relaxed) {
            self.interrupted = true;
            return Err(KrangError::Interrupted);
        }
        Ok(finals)
    }

    /// [`KrangError::NeedsReset`] if an interrupted step left the envs part-way through it
    /// (until every env is reset or a snapshot restored), else nothing.
    pub fn check_whole(&self) -> Result<()> {
        if self.interrupted {
            return Err(KrangError::NeedsReset(
                "the last step was interrupted part-way, so the envs are not where a step left them; reset every \
                 env (or restore a snapshot) first"
                    .into(),
            ));
        }
        Ok(())
    }

    /// Checks a reset's arguments as [`Batch::reset`] does: see [`check_reset`].
    pub fn check_reset(&self, mask: Option<&[bool]>, overrides: &[ResetOverrides]) -> Result<()> {
        check_reset(self.slots.len(), mask, overrides)
    }

    /// Checks commanded currents as [`Batch::step`] does: one per env, all finite.
    pub fn check_commands(&self, commands: &[f64]) -> Result<()> {
        self.check_len("actions", commands.len())?;
        // One pass without an early exit (so that it vectorises), then the search for the
        // culprit only where there is one.
        if !commands.iter().fold(true, |finite, c| finite & c.is_finite()) {
            if let Some((i, bad)) = commands.iter().enumerate().find(|(_, c)| !c.is_finite()) {
                return Err(KrangError::invalid("actions", format!("must be finite currents in A; env {i} got {bad}")));
            }
        }
        Ok(())
    }

    fn check_len(&self, name: &str, len: usize) -> Result<()> {
        if len == self.slots.len() {
            Ok(())
        } else {
            Err(KrangError::shape(name, format!("{} entries (one per env)", self.slots.len()), len.to_string()))
        }
    }
}

/// Checks a reset's arguments for a batch of `num_envs` envs, before any env changes: the
/// mask and the overrides one per env (or one override for all), fixed parameters and kicks
/// valid, fixed starting states finite.
pub fn check_reset(num_envs: usize, mask: Option<&[bool]>, overrides: &[ResetOverrides]) -> Result<()> {
    let check_len = |name: &str, len: usize| {
        if len == num_envs {
            Ok(())
        } else {
            Err(KrangError::shape(name, format!("{num_envs} entries (one per env)"), len.to_string()))
        }
    };
    if let Some(mask) = mask {
        check_len("reset_mask", mask.len())?;
    }
    if overrides.len() != 1 {
        check_len("initial_state", overrides.len())?;
    }
    for o in overrides {
        if let Some(params) = &o.params {
            params.validate()?;
        }
        if let Some(Some(impulse)) = &o.impulse {
            impulse.validate()?;
        }
        if let Some(state) = &o.initial_state {
            check_state("initial_state", state)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::{KickDistribution, ParamRange};
    use crate::plant::impulse::Impulse;

    fn noisy_config() -> EnvConfig {
        EnvConfig { noise_std: [0.01, 0.02, 0.0, 0.0], max_episode_steps: Some(300), ..EnvConfig::default() }
    }

    fn run(batch: &mut Batch, steps: usize) -> Vec<StepArrays> {
        let commands: Vec<f64> = (0..batch.num_envs()).map(|i| (i as f64 * 0.7).sin() * 20.0).collect();
        (0..steps)
            .map(|_| {
                let mut out = StepArrays::zeros(batch.num_envs());
                batch.step(&commands, out.outputs()).unwrap();
                out
            })
            .collect()
    }

    #[test]
    fn env_i_of_a_batch_equals_a_batch_of_one_and_threads_do_not_matter() {
        let n = 600;
        let seeds: Vec<(usize, u64)> = (0..n).map(|i| (i, 1000 + i as u64)).collect();
        let mut one_thread = Batch::new(noisy_config(), n, AutoresetMode::NextStep, 1).unwrap();
        let mut two_threads = Batch::new(noisy_config(), n, AutoresetMode::NextStep, 2).unwrap();
        for b in [&mut one_thread, &mut two_threads] {
            b.seed(&seeds).unwrap();
            b.reset(None, &[ResetOverrides::default()]).unwrap();
        }
        let a = run(&mut one_thread, 400);
        let b = run(&mut two_threads, 400);
        assert_eq!(a, b);
        let i = 37;
        let mut single = Batch::new(noisy_config(), 1, AutoresetMode::NextStep, 1).unwrap();
        single.seed(&[(0, seeds[i].1)]).unwrap();
        single.reset(None, &[ResetOverrides::default()]).unwrap();
        let command = (i as f64 * 0.7).sin() * 20.0;
        for (k, step) in a.iter().enumerate() {
            let mut out = StepArrays::zeros(1);
            single.step(&[command], out.outputs()).unwrap();
            assert_eq!(out.state[..], step.state[4 * i..4 * i + 4], "step {k}");
            assert_eq!(out.observation[..], step.observation[4 * i..4 * i + 4], "step {k}");
            assert_eq!(out.reward[0], step.reward[i], "step {k}");
            assert_eq!((out.terminated[0], out.truncated[0]), (step.terminated[i], step.truncated[i]));
        }
        assert!(a.iter().any(|s| s.truncated[i] || s.terminated[i]), "an episode must end");
    }

    /// Per-episode noise std and bias drawn from their ranges, with kicks and falls.
    fn drawn_config() -> EnvConfig {
        EnvConfig {
            noise_std_range: Some([(0.0, 0.05), (0.0, 0.1), (0.001, 0.002), (0.0, 0.0)]),
            phi_bias_range: Some((-0.05, 0.05)),
            initial_state_range: [0.4, 0.0, 0.0, 0.0],
            max_episode_steps: Some(200),
            ..EnvConfig::default()
        }
    }

    #[test]
    fn drawn_noise_and_bias_agree_across_batch_sizes_and_threads() {
        // Both ranges, and a bias range alone (measured lane-wise with each env's own bias).
        let bias_only = EnvConfig { noise_std_range: None, ..drawn_config() };
        for config in [drawn_config(), bias_only] {
            let n = 600;
            let seeds: Vec<(usize, u64)> = (0..n).map(|i| (i, 3000 + i as u64)).collect();
            let mut one_thread = Batch::new(config.clone(), n, AutoresetMode::NextStep, 1).unwrap();
            let mut two_threads = Batch::new(config.clone(), n, AutoresetMode::NextStep, 2).unwrap();
            for b in [&mut one_thread, &mut two_threads] {
                b.seed(&seeds).unwrap();
                b.reset(None, &[ResetOverrides::default()]).unwrap();
            }
            let a = run(&mut one_thread, 450);
            assert_eq!(a, run(&mut two_threads, 450));
            for i in [0, 37, 599] {
                let mut single = Batch::new(config.clone(), 1, AutoresetMode::NextStep, 1).unwrap();
                single.seed(&[(0, seeds[i].1)]).unwrap();
                single.reset(None, &[ResetOverrides::default()]).unwrap();
                let command = (i as f64 * 0.7).sin() * 20.0;
                for (k, step) in a.iter().enumerate() {
                    let mut out = StepArrays::zeros(1);
                    single.step(&[command], out.outputs()).unwrap();
                    assert_eq!(out.observation[..], step.observation[4 * i..4 * i + 4], "env {i} step {k}");
                    assert_eq!(out.state[..], step.state[4 * i..4 * i + 4], "env {i} step {k}");
                }
                let (view, alone) = (one_thread.env(i).unwrap(), single.env(0).unwrap());
                assert_eq!(view.noise_std(&config), alone.noise_std(&config));
                assert_eq!(view.phi_bias(&config), alone.phi_bias(&config));
            }
            let ended =
                a.iter().map(|s| s.terminated.iter().chain(&s.truncated).filter(|&&d| d).count()).sum::<usize>();
            assert!(ended > n, "{ended} endings: the draws of later episodes are compared too");
        }
    }

    #[test]
    fn drawn_noise_and_bias_lie_in_their_ranges_and_change_per_episode() {
        let config = drawn_config();
        let ranges = config.noise_std_range.unwrap();
        let (bias_low, bias_high) = config.phi_bias_range.unwrap();
        let mut batch = Batch::new(config.clone(), 1, AutoresetMode::Disabled, 1).unwrap();
        batch.seed(&[(0, 11)]).unwrap();
        let mut draws = Vec::new();
        for _ in 0..400 {
            batch.reset(None, &[ResetOverrides::default()]).unwrap();
            let env = batch.env(0).unwrap();
            draws.push((env.noise_std(&config), env.phi_bias(&config)));
        }
        for (std, bias) in &draws {
            for (s, (low, high)) in std.iter().zip(ranges) {
                assert!((low..=high).contains(s), "{s} outside [{low}, {high}]");
            }
            assert!((bias_low..=bias_high).contains(bias), "{bias}");
        }
        // Uniform over each range: 400 draws cover it to within a few percent of either end.
        let phi_stds: Vec<f64> = draws.iter().map(|(s, _)| s[0]).collect();
        let biases: Vec<f64> = draws.iter().map(|(_, b)| *b).collect();
        let spread = |v: &[f64]| {
            (v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max))
        };
        let (lo, hi) = spread(&phi_stds);
        assert!(lo < 0.05 * 0.05 && hi > 0.95 * 0.05, "phi std spans [{lo}, {hi}]");
        let (lo, hi) = spread(&biases);
        assert!(lo < -0.045 && hi > 0.045, "bias spans [{lo}, {hi}]");
        let mut distinct = biases.clone();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        assert_eq!(distinct.len(), draws.len(), "every episode draws its own bias");
        assert!(draws.iter().all(|(s, _)| s[3] == 0.0), "a (0, 0) range draws 0");
    }

    #[test]
    fn the_measurement_draws_come_after_the_others_and_only_with_a_range() {
        // The plant, the start and the kick of an episode are those of the same task without
        // the ranges: their draws come first, and a task without ranges draws nothing more.
        let ranged = EnvConfig {
            param_ranges: vec![ParamRange { field: "body_mass".into(), low: 0.5, high: 2.0 }],
            ..drawn_config()
        };
        let plain = EnvConfig { noise_std_range: None, phi_bias_range: None, ..ranged.clone() };
        let mut batches = [&ranged, &plain].map(|c| Batch::new(c.clone(), 1, AutoresetMode::Disabled, 1).unwrap());
        let mut biases = Vec::new();
        for episode in 0..20 {
            let seed = 90 + episode;
            let starts: Vec<_> = batches
                .iter_mut()
                .map(|b| {
                    b.seed(&[(0, seed)]).unwrap();
                    b.reset(None, &[ResetOverrides::default()]).unwrap();
                    let env = b.env(0).unwrap();
                    (*env.state(), *env.params(), env.impulse().copied())
                })
                .collect();
            assert_eq!(starts[0], starts[1], "episode {episode}");
            biases.push(batches[0].env(0).unwrap().phi_bias(&ranged));
            let plain_env = batches[1].env(0).unwrap();
            assert_eq!((plain_env.noise_std(&plain), plain_env.phi_bias(&plain)), ([0.0; 4], 0.0));
        }
        assert!(biases.iter().any(|&b| b != biases[0]));
    }

    #[test]
    fn same_step_autoreset_reports_the_final_observation() {
        let config = EnvConfig { max_episode_steps: Some(5), kick: None, ..EnvConfig::default() };
        let mut batch = Batch::new(config, 2, AutoresetMode::SameStep, 1).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let steps = run(&mut batch, 5);
        let last = &steps[4];
        assert!(last.truncated[0]);
        let (_, final_info) = batch.env(0).and_then(|e| e.final_transition()).unwrap();
        assert_eq!(last.time[0], 0.0, "the returned observation belongs to the new episode");
        assert!((final_info.time - 0.01).abs() < 1e-15);
        let mut out = StepArrays::zeros(2);
        assert_eq!(batch.step(&[0.0, 0.0], out.outputs()).unwrap(), 0);
        assert!(batch.env(0).unwrap().final_transition().is_none(), "cleared on the next step");
    }

    #[test]
    fn the_baseline_and_the_avx2_builds_step_a_batch_identically() {
        // Noise, random kicks, randomised plants with Coulomb friction in some episodes,
        // repeated periods, falls, truncations and both kinds of autoreset: every path of
        // the step, once compiled for the baseline x86-64 and once as the CPU picks.
        let config = EnvConfig {
            noise_std: [0.01, 0.02, 0.001, 0.0],
            phi_bias: 0.003,
            max_episode_steps: Some(150),
            action_repeat: 2,
            initial_state_range: [0.4, 0.5, 0.0, 0.1],
            kick: Some(KickDistribution { start: (0.0, 0.3), ..KickDistribution::default() }),
            param_ranges: vec![ParamRange { field: "body_mass".into(), low: 0.7, high: 1.3 }],
            ..EnvConfig::default()
        };
        let params = KrangParams { coulomb_kinetic: 0.02, coulomb_static: 0.03, ..config.params };
        let coulomb = EnvConfig {
            params,
            param_ranges: vec![ParamRange { field: "coulomb_kinetic".into(), low: 0.5, high: 1.5 }],
            ..config.clone()
        };
        // Per-episode noise and bias (the env-by-env measurement), and a drawn bias alone
        // (the lane-wise measurement with each env's own bias).
        let drawn = EnvConfig {
            noise_std: [0.0; 4],
            phi_bias: 0.0,
            noise_std_range: Some([(0.0, 0.05), (0.01, 0.02), (0.0, 0.0), (0.0, 0.1)]),
            phi_bias_range: Some((-0.05, 0.05)),
            ..config.clone()
        };
        let drawn_bias = EnvConfig { noise_std_range: None, ..drawn.clone() };
        let cases = [
            (&config, AutoresetMode::NextStep),
            (&config, AutoresetMode::SameStep),
            (&coulomb, AutoresetMode::NextStep),
            (&drawn, AutoresetMode::SameStep),
            (&drawn_bias, AutoresetMode::NextStep),
        ];
        for (config, mode) in cases {
            let n = 203;
            let seeds: Vec<(usize, u64)> = (0..n).map(|i| (i, 77 + i as u64)).collect();
            let batches = [0, 1].map(|_| {
                let mut b = Batch::new(config.clone(), n, mode, 1).unwrap();
                b.seed(&seeds).unwrap();
                b.reset(None, &[ResetOverrides::default()]).unwrap();
                b
            });
            let [mut picked, mut baseline] = batches;
            let a = run(&mut picked, 300);
            let b = crate::sim::dispatch::tests::on_baseline(|| run(&mut baseline, 300));
            for (step, (a, b)) in a.iter().zip(&b).enumerate() {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let obs_bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a.state), bits(&b.state), "{mode:?} step {step}");
                assert_eq!(obs_bits(&a.observation), obs_bits(&b.observation), "{mode:?} step {step}");
                assert_eq!(bits(&a.reward), bits(&b.reward), "{mode:?} step {step}");
                assert_eq!((&a.terminated, &a.truncated), (&b.terminated, &b.truncated), "{mode:?} step {step}");
                assert_eq!(
                    (bits(&a.current), bits(&a.force)),
                    (bits(&b.current), bits(&b.force)),
                    "{mode:?} step {step}"
                );
            }
            let ended =
                a.iter().map(|s| s.terminated.iter().chain(&s.truncated).filter(|&&d| d).count()).sum::<usize>();
            let kicked = a.iter().map(|s| s.force.iter().filter(|&&f| f != 0.0).count()).sum::<usize>();
            assert!(ended > 100 && kicked > 100, "{mode:?}: {ended} endings, {kicked} kicked steps");
        }
    }

    /// `n` envs under `config` (kicks fixed at 20 ms so that some periods are kicked), reset
    /// from the same tilts.
    fn fixed_batch(config: EnvConfig, n: usize) -> Batch {
        let mut batch = Batch::new(config, n, AutoresetMode::Disabled, 1).unwrap();
        let overrides: Vec<ResetOverrides> = (0..n)
            .map(|i| ResetOverrides {
                initial_state: Some([0.02 * i as f64 - 0.05, 0.0, 0.0, 0.0]),
                impulse: Some(Some(Impulse { force: 300.0 + 50.0 * i as f64, start: 0.021, duration: 0.01 })),
                params: None,
            })
            .collect();
        batch.reset(None, &overrides).unwrap();
        batch
    }

    #[test]
    fn a_repeated_step_is_that_many_periods_of_the_held_current() {
        let k = 7;
        let n = 5;
        let base = EnvConfig { max_episode_steps: None, ..EnvConfig::default() };
        let mut repeated = fixed_batch(EnvConfig { action_repeat: k, ..base.clone() }, n);
        let mut periods = fixed_batch(base, n);
        let commands: Vec<f64> = (0..n).map(|i| 4.0 * i as f64 - 9.0).collect();
        for step in 0..10 {
            let mut out = StepArrays::zeros(n);
            repeated.step(&commands, out.outputs()).unwrap();
            let mut reward = vec![0.0; n];
            let mut last = StepArrays::zeros(n);
            for _ in 0..k {
                last = StepArrays::zeros(n);
                periods.step(&commands, last.outputs()).unwrap();
                for (r, got) in reward.iter_mut().zip(&last.reward) {
                    *r += got;
                }
            }
            assert_eq!(out.state, last.state, "step {step}");
            assert_eq!(out.observation, last.observation, "step {step}");
            assert_eq!((&out.current, &out.force, &out.time), (&last.current, &last.force, &last.time), "step {step}");
            assert_eq!(out.reward, reward, "step {step}");
            assert!(out.terminated.iter().all(|t| !t), "step {step}");
        }
        assert!((repeated.env(0).unwrap().time(repeated.config()) - 10.0 * 7.0 * 0.002).abs() < 1e-12);
    }

    #[test]
    fn a_repeated_step_stops_at_the_period_that_terminates() {
        let config = EnvConfig { kick: None, action_repeat: 50, max_episode_steps: Some(3), ..EnvConfig::default() };
        let mut batch = Batch::new(config, 1, AutoresetMode::Disabled, 1).unwrap();
        let overrides = ResetOverrides { initial_state: Some([0.45, 1.0, 0.0, 0.0]), ..ResetOverrides::default() };
        batch.reset(None, &[overrides]).unwrap();
        let mut out = StepArrays::zeros(1);
        batch.step(&[0.0], out.outputs()).unwrap();
        assert!(out.terminated[0] && !out.truncated[0]);
        assert!(out.state[0] > 0.5, "stopped past phi_limit");
        let periods = (out.time[0] / 0.002).round();
        assert!((2.0..50.0).contains(&periods), "stopped after {periods} periods");
        // Each period's reward is in [0, 1] and close to 1 this near upright: the step's is
        // their sum.
        assert!(
            out.reward[0] > periods - 1.0 && out.reward[0] <= periods,
            "reward {} over {periods} periods",
            out.reward[0]
        );
    }

    #[test]
    fn a_diverging_period_terminates_with_reward_zero_and_keeps_the_last_state() {
        // Without saturation, 1e36 A drives the state past DIVERGENCE_BOUND and 1e300 A to
        // infinities and NaN, all within one period; 10 A is an ordinary step.
        let config = EnvConfig { kick: None, max_current: None, action_repeat: 3, ..EnvConfig::default() };
        let mut batch = Batch::new(config, 3, AutoresetMode::SameStep, 1).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let before: Vec<State> = batch.envs().map(|e| *e.state()).collect();
        let mut out = StepArrays::zeros(3);
        batch.step(&[1e36, 1e300, 10.0], out.outputs()).unwrap();
        assert_eq!(out.diverged, [false, false, false], "the new episodes have not diverged");
        assert_eq!(out.terminated, [true, true, false]);
        assert_eq!(out.reward[..2], [0.0, 0.0]);
        assert!(out.reward[2] > 2.0);
        for (i, state) in before.iter().enumerate().take(2) {
            let (observation, info) = batch.env(i).and_then(|e| e.final_transition()).unwrap();
            assert!(info.diverged);
            assert_eq!(info.state, *state, "env {i} keeps its last state within bounds");
            assert!(observation.iter().all(|v| (*v as f32).is_finite()));
            assert!((info.time - 0.002).abs() < 1e-15, "env {i} stopped at the first period");
        }
        assert!(batch.env(2).unwrap().final_transition().is_none());
    }

    #[test]
    fn bad_commands_leave_the_batch_untouched() {
        let mut batch = Batch::new(EnvConfig::default(), 2, AutoresetMode::Disabled, 1).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let before: Vec<_> = batch.envs().map(|e| *e.state()).collect();
        let mut out = StepArrays::zeros(2);
        assert!(batch.step(&[0.0, f64::NAN], out.outputs()).is_err());
        assert!(batch.step(&[0.0], out.outputs()).is_err());
        let mut short = StepArrays::zeros(1);
        assert!(batch.step(&[0.0, 0.0], short.outputs()).is_err());
        let after: Vec<_> = batch.envs().map(|e| *e.state()).collect();
        assert_eq!(before, after);
    }
}
