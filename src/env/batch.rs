//! N environments in one struct, stepped by one call, optionally over several threads.
//!
//! Each env owns its random generator, so a batch's trajectories are the same whatever the
//! thread count, and env `i` of a batch is bit-identical to a batch of one seeded the same.

use rayon::prelude::*;

use super::config::EnvConfig;
use super::slot::{EnvSlot, EnvStep, ResetOverrides, StepInfo};
use crate::dynamics::State;
use crate::error::{KrangError, Result};

/// What happens to an env whose episode ended (Gymnasium's `AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the end resets the env and returns its first observation, reward 0.
    NextStep,
    /// The step that ends an episode also resets the env; the ending observation and info
    /// travel in [`EnvStep::final_observation`] and [`EnvStep::final_info`].
    SameStep,
    /// Never: the caller resets ended envs with [`Batch::reset`] and a mask.
    Disabled,
}

/// Fewest envs a thread is handed: below this, spreading work costs more than it saves.
const MIN_ENVS_PER_THREAD: usize = 256;

/// N environments sharing one [`EnvConfig`].
pub struct Batch {
    config: EnvConfig,
    slots: Vec<EnvSlot>,
    autoreset: AutoresetMode,
    pool: Option<rayon::ThreadPool>,
}

impl Batch {
    /// `num_envs` envs (≥ 1) under `config`, stepped on `num_threads` threads (≥ 1). Env `i`'s
    /// generator starts seeded with `i`; reseed with [`Batch::seed`].
    pub fn new(config: EnvConfig, num_envs: usize, autoreset: AutoresetMode, num_threads: usize) -> Result<Self> {
        config.validate()?;
        if num_envs == 0 {
            return Err(KrangError::invalid("num_envs", "must be an integer >= 1, got 0"));
        }
        if num_threads == 0 {
            return Err(KrangError::invalid("num_threads", "must be an integer >= 1, got 0"));
        }
        let pool = if num_threads > 1 {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(num_threads)
                .build()
                .map_err(|e| KrangError::Numerical(format!("could not start {num_threads} threads: {e}")))?;
            Some(pool)
        } else {
            None
        };
        let slots = (0..num_envs as u64).map(EnvSlot::new).collect();
        Ok(Batch { config, slots, autoreset, pool })
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// The shared task config.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The autoreset mode.
    pub fn autoreset(&self) -> AutoresetMode {
        self.autoreset
    }

    /// Number of threads a step may use.
    pub fn num_threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
    }

    /// Env `index`, if it exists.
    pub fn slot(&self, index: usize) -> Option<&EnvSlot> {
        self.slots.get(index)
    }

    /// All envs.
    pub fn slots(&self) -> &[EnvSlot] {
        &self.slots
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

    /// Resets the envs where `mask` is true (all when `None`) with `overrides` (one for all
    /// envs, or one per env) and returns every env's current observation and info: the new
    /// ones where reset, the last ones elsewhere.
    pub fn reset(&mut self, mask: Option<&[bool]>, overrides: &[ResetOverrides]) -> Result<Vec<(State, StepInfo)>> {
        if let Some(mask) = mask {
            self.check_len("reset_mask", mask.len())?;
        }
        if overrides.len() != 1 {
            self.check_len("options", overrides.len())?;
        }
        let config = &self.config;
        Ok(self
            .slots
            .iter_mut()
            .enumerate()
            .map(|(i, slot)| {
                if mask.is_none_or(|m| m[i]) {
                    slot.reset(config, &overrides[i.min(overrides.len() - 1)])
                } else {
                    *slot.last()
                }
            })
            .collect())
    }

    /// Steps every env under its commanded current (A) and writes the transitions to `out`.
    /// The commands are checked (one per env, all finite) before any env moves.
    pub fn step(&mut self, commands: &[f64], out: &mut Vec<EnvStep>) -> Result<()> {
        self.check_len("actions", commands.len())?;
        if let Some((i, bad)) = commands.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            return Err(KrangError::invalid("actions", format!("must be finite currents in A; env {i} got {bad}")));
        }
        out.resize(self.slots.len(), EnvStep::default());
        let config = &self.config;
        let mode = self.autoreset;
        let work = |((slot, command), result): ((&mut EnvSlot, &f64), &mut EnvStep)| {
            *result = step_one(slot, config, mode, *command);
        };
        match &self.pool {
            Some(pool) if self.slots.len() >= 2 * MIN_ENVS_PER_THREAD => pool.install(|| {
                self.slots
                    .par_iter_mut()
                    .zip(commands.par_iter())
                    .zip(out.par_iter_mut())
                    .with_min_len(MIN_ENVS_PER_THREAD)
                    .for_each(work)
            }),
            _ => self.slots.iter_mut().zip(commands).zip(out.iter_mut()).for_each(work),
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

fn step_one(slot: &mut EnvSlot, config: &EnvConfig, mode: AutoresetMode, command: f64) -> EnvStep {
    if mode == AutoresetMode::NextStep && slot.is_done() {
        let (observation, info) = slot.reset(config, &ResetOverrides::default());
        return EnvStep { observation, info, ..EnvStep::default() };
    }
    let mut result = slot.step(config, command);
    if mode == AutoresetMode::SameStep && (result.terminated || result.truncated) {
        result.final_observation = Some(result.observation);
        result.final_info = Some(result.info);
        let (observation, info) = slot.reset(config, &ResetOverrides::default());
        result.observation = observation;
        result.info = info;
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noisy_config() -> EnvConfig {
        EnvConfig { noise_std: [0.01, 0.02, 0.0, 0.0], max_episode_steps: Some(300), ..EnvConfig::default() }
    }

    fn run(batch: &mut Batch, steps: usize) -> Vec<Vec<EnvStep>> {
        let mut out = Vec::new();
        let mut all = Vec::new();
        let commands: Vec<f64> = (0..batch.num_envs()).map(|i| (i as f64 * 0.7).sin() * 20.0).collect();
        for _ in 0..steps {
            batch.step(&commands, &mut out).unwrap();
            all.push(out.clone());
        }
        all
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
        let mut out = Vec::new();
        let command = (i as f64 * 0.7).sin() * 20.0;
        for (k, step) in a.iter().enumerate() {
            single.step(&[command], &mut out).unwrap();
            assert_eq!(out[0], step[i], "step {k}");
        }
        assert!(a.iter().any(|s| s[i].truncated || s[i].terminated), "an episode must end");
    }

    #[test]
    fn same_step_autoreset_reports_the_final_observation() {
        let config = EnvConfig { max_episode_steps: Some(5), kick: None, ..EnvConfig::default() };
        let mut batch = Batch::new(config, 2, AutoresetMode::SameStep, 1).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let steps = run(&mut batch, 5);
        let last = &steps[4][0];
        assert!(last.truncated);
        assert!(last.final_observation.is_some());
        assert_eq!(last.info.time, 0.0, "the returned observation belongs to the new episode");
        assert!((last.final_info.unwrap().time - 0.01).abs() < 1e-15);
    }

    #[test]
    fn bad_commands_leave_the_batch_untouched() {
        let mut batch = Batch::new(EnvConfig::default(), 2, AutoresetMode::Disabled, 1).unwrap();
        batch.reset(None, &[ResetOverrides::default()]).unwrap();
        let before: Vec<_> = batch.slots().iter().map(|s| *s.state()).collect();
        let mut out = Vec::new();
        assert!(batch.step(&[0.0, f64::NAN], &mut out).is_err());
        assert!(batch.step(&[0.0], &mut out).is_err());
        let after: Vec<_> = batch.slots().iter().map(|s| *s.state()).collect();
        assert_eq!(before, after);
    }
}
