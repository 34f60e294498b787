//! How a batch steps: the chunks of envs in lanes, the ideal drive and the rigid drive train's
//! actuators through the lane kernels and the gear's backlash env by env, split over the
//! pool's threads, and each chunk's plant cache.

// Why one long file: a chunk's period picks one of three paths (the held current's lanes, the
// driven lanes, one by one) per env, and the three must share its readiness and its cache.

use std::sync::atomic::{AtomicBool, Ordering};

use super::config::EnvConfig;
use super::drive::{drive_lanes, DriveCache};
use super::lanes::{all, any, EpisodeLanes};
use super::slot::{
    biased_lanes, biased_slots, period_time_lanes, AutoresetMode, EnvSlot, EnvStep, ResetOverrides, StepInfo,
};
use super::step_outputs::StepOutputs;
use crate::kernel::lanes::{column, set_column, PlantLanes};
use crate::plant::saturation::{saturate, saturate_lanes};
use crate::sim::dispatch::{advance_lanes, with_avx2, LANES};

/// Fewest envs a thread is handed: below this, spreading work costs more than it saves.
pub(super) const MIN_ENVS_PER_THREAD: usize = 256;

/// What every env of a step shares.
#[derive(Clone, Copy)]
pub(super) struct Task<'a> {
    pub(super) config: &'a EnvConfig,
    pub(super) mode: AutoresetMode,
    pub(super) nominal_plants: &'a PlantLanes<LANES>,
    /// The config measures with noise: worked out once per step, not once per env.
    pub(super) noisy: bool,
    /// Each env's bias on φ is its episode's own (a `phi_bias_range`), not the config's.
    pub(super) drawn_bias: bool,
    /// Set from another thread to stop the step (see [`Batch::step_interruptible`](super::batch::Batch::step_interruptible)).
    pub(super) stop: &'a AtomicBool,
    /// The config has sensors on: every period may take a sample, env by env.
    pub(super) sensing: bool,
    /// No actuation option and no backlash: a period is the held current the lane kernel
    /// integrates.
    /// Otherwise each env steps through its own actuator: under `whole_delay` and
    /// `lane_drive` in lanes, under backlash one by one.
    pub(super) ideal_drive: bool,
    /// The only actuation option is a fixed whole-period latency: the delayed commands go
    /// through the lane kernel like the plain task's.
    pub(super) whole_delay: bool,
    /// Any other actuation options on a rigid drive train (no backlash): kick-free periods
    /// go through the driven lane kernel
    /// ([`Stepper::advance_driven_lanes`](crate::sim::integrate::Stepper::advance_driven_lanes)).
    pub(super) lane_drive: bool,
}

impl Task<'_> {
    /// Steps `slots` (with their `episodes`, a chunk of [`LANES`] each), writing to `out`;
    /// when `parallel`, halves are stepped on the pool's threads down to
    /// `MIN_ENVS_PER_THREAD` envs, so results are written in place by whichever thread steps
    /// the env and never depend on the thread count.
    pub(super) fn step_range(
        self,
        slots: &mut [EnvSlot],
        episodes: &mut [EpisodeLanes],
        caches: &mut [PlantCache],
        commands: &[f64],
        out: StepOutputs<'_>,
        parallel: bool,
    ) -> usize {
        if parallel && slots.len() >= 2 * MIN_ENVS_PER_THREAD {
            // Split on a chunk boundary, so that each chunk keeps its lanes and plant cache.
            let mid = slots.len() / 2 / LANES * LANES;
            let (left, right) = slots.split_at_mut(mid);
            let (episodes_left, episodes_right) = episodes.split_at_mut(mid / LANES);
            let (caches_left, caches_right) = caches.split_at_mut(mid / LANES);
            let (commands_left, commands_right) = commands.split_at(mid);
            let (out_left, out_right) = out.split_at(mid);
            let (a, b) = rayon::join(
                || self.step_range(left, episodes_left, caches_left, commands_left, out_left, true),
                || self.step_range(right, episodes_right, caches_right, commands_right, out_right, true),
            );
            return a + b;
        }
        with_avx2(
            #[inline(always)]
            || {
                let mut out = out;
                let mut finals = 0;
                let chunks = slots.chunks_mut(LANES).zip(episodes.iter_mut()).zip(caches.iter_mut());
                for (c, ((chunk, lanes), cache)) in chunks.enumerate() {
                    if self.stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let base = c * LANES;
                    let chunk_commands = &commands[base..base + chunk.len()];
                    finals += self.step_chunk(chunk, lanes, cache, chunk_commands, &mut out, base);
                }
                finals
            },
        )
    }

    /// Steps up to [`LANES`] envs (`slots` with `lanes`) through `action_repeat` control
    /// periods each and writes their transitions to `out` from env `base` on; returns how
    /// many ended an episode under same-step autoreset.
    #[inline(always)]
    pub(super) fn step_chunk(
        self,
        slots: &mut [EnvSlot],
        lanes: &mut EpisodeLanes,
        cache: &mut PlantCache,
        commands: &[f64],
        out: &mut StepOutputs<'_>,
        base: usize,
    ) -> usize {
        let config = self.config;
        let len = slots.len();
        // Every step's totals start afresh, and no ending is reported until one happens.
        (lanes.reward, lanes.current, lanes.force) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        (lanes.terminated, lanes.diverged, lanes.has_final) = ([false; LANES], [false; LANES], [false; LANES]);
        let mut stepping = [false; LANES];
        stepping[..len].fill(true);
        if self.mode == AutoresetMode::NextStep && any(&lanes.done) {
            // An env whose episode ended on the last step is reset instead of stepped, and
            // its reset is its transition (reward 0).
            for (l, slot) in slots.iter_mut().enumerate() {
                if lanes.done[l] {
                    let (observation, info) =
                        lanes.with_episode(l, slot, |slot, e| slot.reset(config, e, &ResetOverrides::default()));
                    out.write(base + l, &EnvStep { observation, info, ..EnvStep::default() });
                    stepping[l] = false;
                }
            }
        }
        // The envs still running: a period that terminates the episode ends the env's step.
        let mut running = stepping;
        for _ in 0..config.action_repeat {
            if !running.iter().any(|&r| r) {
                break;
            }
            if self.stop.load(Ordering::Relaxed) {
                // The step is refused as a whole; nothing of this chunk is written.
                return 0;
            }
            let ran = running;
            self.chunk_period(slots, lanes, cache, commands, &mut running);
            if self.sensing {
                for (l, slot) in slots.iter_mut().enumerate() {
                    if ran[l] {
                        slot.sense(config, lanes.periods[l], &column(&lanes.state, l));
                    }
                }
            }
        }
        self.finish_chunk(slots, lanes, out, base, &stepping)
    }

    /// One control period of the chunk's `running` envs: those whose period is kick-free
    /// together through a lane kernel (the held current's, or the driven one through
    /// actuators), the others (kicked during this period, or geared) one by one;
    /// clears `running` for those whose period terminates the episode.
    #[inline(always)]
    pub(super) fn chunk_period(
        self,
        slots: &mut [EnvSlot],
        lanes: &mut EpisodeLanes,
        cache: &mut PlantCache,
        commands: &[f64],
        running: &mut [bool; LANES],
    ) {
        let config = self.config;
        let len = slots.len();
        let mut ready = [false; LANES];
        // Under a whole-period latency alone each running env's actuator hands out the
        // command that arrives now, and the period is the plain task's under that command.
        let mut arriving = [0.0; LANES];
        let commands = if self.whole_delay {
            for (l, slot) in slots.iter_mut().enumerate() {
                if running[l] {
                    arriving[l] = slot.arriving_command(config, commands[l]);
                }
            }
            &arriving[..len]
        } else {
            commands
        };
        // A chunk of one or two envs (a single env, a batch's tail) is cheaper one by one;
        // both ways give the same results.
        if len > 2 && (self.ideal_drive || self.whole_delay || self.lane_drive) {
            let kick_free = lanes.kick_free(config);
            for l in 0..LANES {
                ready[l] = running[l] & kick_free[l];
            }
        }
        let all_ready = all(&ready);
        if self.lane_drive && any(&ready) {
            self.drive_lanes(slots, lanes, cache, commands, &ready, running);
        } else if all_ready || any(&ready) {
            // Every lane runs its own plant and state; lanes that are not ready (and those
            // past the chunk's end, at rest on the cache's initial plant) are integrated too
            // and their results dropped.
            let mut currents = [0.0; LANES];
            if let (true, Ok(commands)) = (all_ready, <&[f64; LANES]>::try_from(commands)) {
                currents = saturate_lanes(commands, config.max_current);
            } else {
                for l in 0..len {
                    if ready[l] {
                        currents[l] = saturate(commands[l], config.max_current);
                    }
                }
            }
            let plants = lane_plants(self.nominal_plants, slots, lanes, &mut cache.plants, &mut cache.versions);
            let reached = advance_lanes(&config.stepper, plants, &lanes.state, &currents);
            lanes.end_period(config, &reached, &currents, &ready, running);
        }
        if all_ready {
            return;
        }
        for (l, slot) in slots.iter_mut().enumerate() {
            if running[l] && !ready[l] {
                running[l] = if self.whole_delay {
                    lanes.with_episode(l, slot, |slot, e| slot.hold_period(config, e, commands[l]))
                } else {
                    lanes.with_episode(l, slot, |slot, e| slot.advance_period(config, e, commands[l]))
                };
            }
        }
    }

    /// One kick-free control period of the chunk's `ready` envs through their actuators on a
    /// rigid drive train, together in the driven lane kernel ([`drive_lanes`]); the period's
    /// end is [`EpisodeLanes::end_period`] under the currents applied at its end. Clears
    /// `running` for those whose period terminates the episode.
    #[inline(always)]
    fn drive_lanes(
        self,
        slots: &mut [EnvSlot],
        lanes: &mut EpisodeLanes,
        cache: &mut PlantCache,
        commands: &[f64],
        ready: &[bool; LANES],
        running: &mut [bool; LANES],
    ) {
        let config = self.config;
        let t0 = period_time_lanes(&lanes.periods, config);
        let plants = lane_plants(self.nominal_plants, slots, lanes, &mut cache.plants, &mut cache.versions);
        let (reached, applied) =
            drive_lanes(config, slots, ready, commands, plants, &lanes.state, &t0, &mut cache.drive);
        lanes.end_period(config, &reached, &applied, ready, running);
    }

    /// Ends the step of the chunk's `stepping` envs, whose control periods have run: counts
    /// the decision, checks truncation, measures the state once (with noise, from the env's
    /// own generator), writes the transitions to `out` and, under same-step autoreset,
    /// resets the envs whose episode ended (keeping the ending transition for
    /// [`EnvView::final_transition`](super::batch::EnvView::final_transition)). Returns how many did.
    #[inline(always)]
    pub(super) fn finish_chunk(
        self,
        slots: &mut [EnvSlot],
        lanes: &mut EpisodeLanes,
        out: &mut StepOutputs<'_>,
        base: usize,
        stepping: &[bool; LANES],
    ) -> usize {
        let config = self.config;
        // No limit is one that no count reaches; compared as i64 (a vector instruction, where
        // u64 has none), which keeps every order as the counts stay below 2⁵³.
        let limit = config.max_episode_steps.map_or(i64::MAX, |m| m.min(i64::MAX as u64) as i64);
        let mut truncated = [false; LANES];
        let all_stepping = all(stepping);
        for l in 0..LANES {
            lanes.steps[l] += u64::from(stepping[l]);
            truncated[l] = stepping[l] & (lanes.steps[l] as i64 >= limit);
        }
        let time = period_time_lanes(&lanes.periods, config);
        if all_stepping {
            for ((done, terminated), truncated) in lanes.done.iter_mut().zip(&lanes.terminated).zip(&truncated) {
                *done = terminated | truncated;
            }
        } else {
            // A lane that did not step (reset, or past the chunk's end) keeps its flag.
            for l in 0..LANES {
                if stepping[l] {
                    lanes.done[l] = lanes.terminated[l] | truncated[l];
                }
            }
        }
        let mut observation = lanes.state;
        if self.sensing {
            for (l, slot) in slots.iter_mut().enumerate() {
                if stepping[l] {
                    set_column(&mut observation, l, &slot.sensed_observation(config));
                }
            }
        } else if self.noisy {
            for (l, slot) in slots.iter_mut().enumerate() {
                if stepping[l] {
                    let measured = slot.measure(config, column(&lanes.state, l));
                    slot.set_last_observation(measured);
                    set_column(&mut observation, l, &measured);
                }
            }
        } else if self.drawn_bias {
            biased_slots(config, slots, &mut observation);
        } else {
            biased_lanes(config, &mut observation);
        }
        let info = |lanes: &EpisodeLanes, l: usize| StepInfo {
            state: column(&lanes.state, l),
            current: lanes.current[l],
            force: lanes.force[l],
            time: time[l],
            diverged: lanes.diverged[l],
        };
        if all_stepping {
            out.write_lanes(base, lanes, &observation, &truncated, &time);
        } else {
            for l in 0..slots.len() {
                if stepping[l] {
                    let step = EnvStep {
                        observation: column(&observation, l),
                        reward: lanes.reward[l],
                        terminated: lanes.terminated[l],
                        truncated: truncated[l],
                        info: info(lanes, l),
                    };
                    out.write(base + l, &step);
                }
            }
        }
        let mut finals = 0;
        if self.mode == AutoresetMode::SameStep {
            for (l, slot) in slots.iter_mut().enumerate() {
                if stepping[l] && lanes.done[l] {
                    let ending = (column(&observation, l), info(lanes, l));
                    let (observation, info) =
                        lanes.with_episode(l, slot, |slot, e| slot.end_episode(config, e, ending));
                    out.write_start(base + l, &observation, &info);
                    finals += 1;
                }
            }
        }
        finals
    }
}

/// The plants of a chunk's `slots` for the lane kernel: the task's nominal plant in every
/// lane when each env has it, else the cache's `plants` (of `versions`), refreshed where an
/// env's plant changed.
#[inline(always)]
fn lane_plants<'p>(
    nominal: &'p PlantLanes<LANES>,
    slots: &[EnvSlot],
    lanes: &EpisodeLanes,
    plants: &'p mut PlantLanes<LANES>,
    versions: &mut [Option<u64>; LANES],
) -> &'p PlantLanes<LANES> {
    if lanes.nominal_plant[..slots.len()].iter().all(|&n| n) {
        return nominal;
    }
    for (l, slot) in slots.iter().enumerate() {
        let (plant, version) = slot.plant();
        if versions[l] != Some(version) {
            plants.set(l, plant);
            versions[l] = Some(version);
        }
    }
    plants
}

/// The constants of one chunk's plants, refreshed lane by lane when an env's plant changes,
/// and what its driven periods keep.
#[derive(Clone)]
pub(super) struct PlantCache {
    pub(super) plants: PlantLanes<LANES>,
    /// The `plant_version` of each lane's env when its constants were copied.
    pub(super) versions: [Option<u64>; LANES],
    pub(super) drive: DriveCache,
}
