//! A batch's episodes lane by lane: the [`Episode`] of [`LANES`] envs as one array per field,
//! component-major like the lane kernel's states, so that a step reads and writes contiguous
//! arrays, and the common case of a period (every env kick-free, none ended) is worked out for
//! all lanes at once.
//!
//! Every lane-wise rule here performs, lane by lane, the operations of its one-env form in
//! [`super::slot`] ([`period_end`](super::slot::period_end), [`Episode::end_period`],
//! [`Stepper::active_kick`](crate::sim::integrate::Stepper::active_kick)), so that both give the
//! same bits.

use super::config::EnvConfig;
use super::slot::{period_time_lanes, EnvSlot, Episode, PendingStep, DIVERGENCE_BOUND};
use crate::kernel::lanes::{column, set_column, LaneState};
use crate::plant::impulse::Impulse;
use crate::sim::dispatch::LANES;

/// The [`Episode`]s of up to [`LANES`] envs, one array per field. Lanes past a batch's end
/// hold an env at rest that never steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EpisodeLanes {
    /// True plant states, component-major: `state[j][l]` is component `j` of lane `l`.
    pub state: LaneState<LANES>,
    pub periods: [u64; LANES],
    pub steps: [u64; LANES],
    /// The pending step's totals ([`PendingStep`]'s fields).
    pub reward: [f64; LANES],
    pub current: [f64; LANES],
    pub force: [f64; LANES],
    pub terminated: [bool; LANES],
    pub diverged: [bool; LANES],
    pub done: [bool; LANES],
    pub has_final: [bool; LANES],
    pub nominal_plant: [bool; LANES],
    /// The window `[start, end)` of each lane's kick, as [`Impulse::start`] and
    /// [`Impulse::end`] give it; `(+∞, −∞)`, a window no period meets, where there is no kick
    /// or its force is zero. A copy of the slot's kick, refreshed by [`EpisodeLanes::set`].
    kick_start: [f64; LANES],
    kick_end: [f64; LANES],
}

impl Default for EpisodeLanes {
    fn default() -> Self {
        let mut lanes = EpisodeLanes {
            state: [[0.0; LANES]; 4],
            periods: [0; LANES],
            steps: [0; LANES],
            reward: [0.0; LANES],
            current: [0.0; LANES],
            force: [0.0; LANES],
            terminated: [false; LANES],
            diverged: [false; LANES],
            done: [false; LANES],
            has_final: [false; LANES],
            nominal_plant: [false; LANES],
            kick_start: [f64::INFINITY; LANES],
            kick_end: [f64::NEG_INFINITY; LANES],
        };
        for l in 0..LANES {
            lanes.set(l, &Episode::default(), None);
        }
        lanes
    }
}

impl EpisodeLanes {
    /// Lane `l`'s episode.
    #[inline(always)]
    pub fn get(&self, l: usize) -> Episode {
        Episode {
            state: column(&self.state, l),
            periods: self.periods[l],
            steps: self.steps[l],
            pending: PendingStep {
                reward: self.reward[l],
                current: self.current[l],
                force: self.force[l],
                terminated: self.terminated[l],
                diverged: self.diverged[l],
            },
            done: self.done[l],
            has_final: self.has_final[l],
            nominal_plant: self.nominal_plant[l],
        }
    }

    /// Puts `episode` in lane `l`, with its env's kick `impulse`.
    #[inline(always)]
    pub fn set(&mut self, l: usize, episode: &Episode, impulse: Option<&Impulse>) {
        set_column(&mut self.state, l, &episode.state);
        self.periods[l] = episode.periods;
        self.steps[l] = episode.steps;
        let p = &episode.pending;
        (self.reward[l], self.current[l], self.force[l]) = (p.reward, p.current, p.force);
        (self.terminated[l], self.diverged[l]) = (p.terminated, p.diverged);
        self.done[l] = episode.done;
        self.has_final[l] = episode.has_final;
        self.nominal_plant[l] = episode.nominal_plant;
        (self.kick_start[l], self.kick_end[l]) = match impulse {
            Some(k) if k.force != 0.0 => (k.start, k.end()),
            _ => (f64::INFINITY, f64::NEG_INFINITY),
        };
    }

    /// Runs `f` on lane `l`'s episode and its env `slot`, then puts the episode back: the
    /// one-env paths (a reset, a kicked period, a noisy measurement) of a batch.
    #[inline(always)]
    pub fn with_episode<R>(
        &mut self,
        l: usize,
        slot: &mut EnvSlot,
        f: impl FnOnce(&mut EnvSlot, &mut Episode) -> R,
    ) -> R {
        let mut episode = self.get(l);
        let result = f(slot, &mut episode);
        self.set(l, &episode, slot.impulse());
        result
    }

    /// Whether each lane's coming control period is kick-free, so that the lane kernel may
    /// integrate it: lane by lane the negation of [`Stepper::active_kick`] at the lane's time.
    ///
    /// [`Stepper::active_kick`]: crate::sim::integrate::Stepper::active_kick
    #[inline(always)]
    pub fn kick_free(&self, config: &EnvConfig) -> [bool; LANES] {
        let period = config.stepper.control_period;
        let start = period_time_lanes(&self.periods, config);
        let mut free = [true; LANES];
        for l in 0..LANES {
            let (t0, t1) = (start[l], start[l] + period);
            free[l] = !((self.kick_start[l] < t1) & (self.kick_end[l] > t0));
        }
        free
    }

    /// [`Episode::end_period`] for the lanes where `ready` holds, which reached `reached`
    /// under `currents` (A) and no force: the same values, with the divisions of all lanes'
    /// rewards side by side instead of one after another. Clears `running` where the period
    /// terminated the episode.
    #[inline(always)]
    pub fn end_period(
        &mut self,
        config: &EnvConfig,
        reached: &LaneState<LANES>,
        currents: &[f64; LANES],
        ready: &[bool; LANES],
        running: &mut [bool; LANES],
    ) {
        let diverged = diverged_lanes(reached);
        if all(ready) && !any(&diverged) {
            // The common case, whole arrays at a time: every lane keeps the state it reached,
            // none is skipped, no reward is dropped.
            self.state = *reached;
            let terminated = terminated_lanes(config, &self.state, &diverged);
            let rewards = config.reward.reward_lanes(&self.state, currents);
            for l in 0..LANES {
                self.periods[l] += 1;
                self.reward[l] += rewards[l];
                running[l] = !terminated[l];
            }
            self.current = *currents;
            self.force = [0.0; LANES];
            self.terminated = terminated;
            self.diverged = diverged;
            return;
        }
        let end = period_end_lanes(config, &self.state, reached);
        let rewards = config.reward.reward_lanes(&end.state, currents);
        for l in 0..LANES {
            if ready[l] {
                for j in 0..4 {
                    self.state[j][l] = end.state[j][l];
                }
                self.periods[l] += 1;
                self.reward[l] += if end.diverged[l] { 0.0 } else { rewards[l] };
                self.current[l] = currents[l];
                self.force[l] = 0.0;
                self.terminated[l] = end.terminated[l];
                self.diverged[l] = end.diverged[l];
                running[l] = !end.terminated[l];
            }
        }
    }
}

/// Whether every lane's flag is set (a fold without an early exit, so that it vectorises).
#[inline(always)]
pub(crate) fn all<const L: usize>(flags: &[bool; L]) -> bool {
    flags.iter().fold(true, |acc, &f| acc & f)
}

/// Whether some lane's flag is set (a fold without an early exit, so that it vectorises).
#[inline(always)]
pub(crate) fn any<const L: usize>(flags: &[bool; L]) -> bool {
    flags.iter().fold(false, |acc, &f| acc | f)
}

/// How the control periods of `L` envs end: [`PeriodEnd`](super::slot::PeriodEnd) lane by lane.
pub(crate) struct PeriodEndLanes<const L: usize> {
    pub state: LaneState<L>,
    pub terminated: [bool; L],
    pub diverged: [bool; L],
}

/// [`period_end`](super::slot::period_end) for `L` envs at once: lane `l` ends exactly as
/// `period_end` ends it, without a branch per env.
#[inline(always)]
pub(crate) fn period_end_lanes<const L: usize>(
    config: &EnvConfig,
    previous: &LaneState<L>,
    reached: &LaneState<L>,
) -> PeriodEndLanes<L> {
    let diverged = diverged_lanes(reached);
    let mut state = *reached;
    if any(&diverged) {
        for (kept, before) in state.iter_mut().zip(previous) {
            for l in 0..L {
                if diverged[l] {
                    kept[l] = before[l];
                }
            }
        }
    }
    let terminated = terminated_lanes(config, &state, &diverged);
    PeriodEndLanes { state, terminated, diverged }
}

/// [`diverged`](super::slot::diverged) lane by lane.
#[inline(always)]
fn diverged_lanes<const L: usize>(reached: &LaneState<L>) -> [bool; L] {
    let mut diverged = [false; L];
    for (l, d) in diverged.iter_mut().enumerate() {
        // `&`, not `&&`: every lane checks every component, so that the loop has no branch;
        // written so that NaN (which fails every comparison) counts as diverged.
        *d = !((reached[0][l].abs() <= DIVERGENCE_BOUND)
            & (reached[1][l].abs() <= DIVERGENCE_BOUND)
            & (reached[2][l].abs() <= DIVERGENCE_BOUND)
            & (reached[3][l].abs() <= DIVERGENCE_BOUND));
    }
    diverged
}

/// `period_end`'s termination lane by lane: diverged, past `phi_limit` or past `x_limit`,
/// for the `state` kept.
#[inline(always)]
fn terminated_lanes<const L: usize>(config: &EnvConfig, state: &LaneState<L>, diverged: &[bool; L]) -> [bool; L] {
    // No limit is one that no kept state exceeds: a kept state is finite.
    let x_limit = config.x_limit.unwrap_or(f64::INFINITY);
    let mut terminated = [false; L];
    for l in 0..L {
        terminated[l] = diverged[l] | (state[0][l].abs() > config.phi_limit) | (state[2][l].abs() > x_limit);
    }
    terminated
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::slot::{period_end, ResetOverrides};
    use crate::sim::integrate::Transition;

    #[test]
    fn period_time_lanes_gives_the_values_of_period_time() {
        use crate::env::slot::period_time;
        let config = EnvConfig::default();
        let edge = 1u64 << 52;
        let counts = [0, 1, 2, 3, 1000, 123_456_789, edge - 2, edge - 1, edge, edge + 1, u64::MAX / 3, u64::MAX];
        // Chunks below 2^52 (the vector path) and chunks reaching past it (the cast).
        for chunk in counts.windows(4) {
            let periods: [u64; 4] = chunk.try_into().unwrap();
            let lanes = period_time_lanes(&periods, &config);
            for (p, t) in periods.iter().zip(lanes) {
                assert_eq!(t.to_bits(), period_time(*p, &config).to_bits(), "{p} periods");
            }
        }
        let periods: [u64; 8] = std::array::from_fn(|l| (l as u64 + 1) * 7_919_113 + 3);
        let config = EnvConfig { stepper: crate::sim::integrate::Stepper::new(0.0013, 0.0005).unwrap(), ..config };
        let lanes = period_time_lanes(&periods, &config);
        assert!(periods.iter().zip(lanes).all(|(p, t)| t.to_bits() == period_time(*p, &config).to_bits()));
    }

    #[test]
    fn a_lane_round_trips_its_episode() {
        let mut lanes = EpisodeLanes::default();
        let episode = Episode {
            state: [0.1, -0.2, 0.3, -0.4],
            periods: 17,
            steps: 9,
            pending: PendingStep { reward: 2.5, current: -3.0, force: 7.0, terminated: true, diverged: false },
            done: true,
            has_final: true,
            nominal_plant: true,
        };
        lanes.set(5, &episode, None);
        assert_eq!(lanes.get(5), episode);
        assert_eq!(lanes.get(4), Episode::default(), "the other lanes are untouched");
    }

    #[test]
    fn lanes_end_periods_and_find_kicks_as_one_env_does() {
        let config = EnvConfig { x_limit: Some(1.0), ..EnvConfig::default() };
        let previous: LaneState<LANES> = [[0.01, 0.4, -0.49, 0.2, 0.0, 1e29, 0.3, -0.1]; 4];
        let mut reached = previous;
        // Within bounds, past phi_limit, past x_limit, NaN, infinite, beyond the bound.
        reached[0] = [0.02, 0.6, -0.45, 0.2, 0.1, 1e29, f64::NAN, -0.1];
        reached[1] = [0.5, 0.1, 0.0, 0.0, f64::INFINITY, 2e30, 0.0, 0.3];
        reached[2] = [0.1, 0.1, -1.5, 0.9, 0.0, 0.0, 0.0, 0.0];
        let currents = [1.0, -2.0, 3.0, -50.0, 0.0, 10.0, 5.0, 0.0];
        let mut lanes = EpisodeLanes::default();
        // The coming period is [2 ms, 4 ms): kicks before it, across its start, inside it,
        // after it, and one of force zero across it.
        let kick = |force: f64, start: f64| Some(Impulse { force, start, duration: 0.01 });
        let impulses = [
            kick(100.0, -0.02),
            kick(100.0, 0.001),
            kick(-5.0, 0.0021),
            kick(100.0, 0.05),
            None,
            kick(1.0, 0.001),
            kick(0.0, 0.001),
            None,
        ];
        let mut slots: Vec<(EnvSlot, Episode)> = Vec::new();
        for (l, impulse) in impulses.into_iter().enumerate() {
            let mut slot = EnvSlot::new(l as u64);
            let mut episode = Episode::default();
            let overrides = ResetOverrides { impulse: Some(impulse), ..ResetOverrides::default() };
            slot.reset(&config, &mut episode, &overrides);
            episode.state = column(&previous, l);
            episode.periods = 1;
            lanes.set(l, &episode, slot.impulse());
            slots.push((slot, episode));
        }
        let free = lanes.kick_free(&config);
        let mut running = [true; LANES];
        lanes.end_period(&config, &reached, &currents, &[true; LANES], &mut running);
        for (l, (slot, episode)) in slots.iter_mut().enumerate() {
            let t0 = episode.time(&config);
            assert_eq!(free[l], config.stepper.active_kick(t0, slot.impulse()).is_none(), "lane {l}");
            let state = column(&reached, l);
            let goes_on = episode.end_period(&config, Transition { state, current: currents[l], force: 0.0 });
            let got = lanes.get(l);
            assert_eq!(running[l], goes_on, "lane {l}");
            for j in 0..4 {
                assert_eq!(got.state[j].to_bits(), episode.state[j].to_bits(), "lane {l} component {j}");
            }
            assert_eq!(got.pending.reward.to_bits(), episode.pending.reward.to_bits(), "lane {l}");
            assert_eq!((got.periods, got.pending), (episode.periods, episode.pending), "lane {l}");
            let end = period_end(&config, &column(&previous, l), &state);
            assert_eq!(end.terminated, !goes_on);
        }
        assert_eq!(free, [true, false, false, true, true, false, true, true]);
        assert_eq!(running, [true, false, false, true, false, false, false, true]);

        // A period where no lane diverges (the path without selects), one lane skipped, and
        // then every lane ready.
        for ready in [[true, true, true, false, true, true, true, true], [true; LANES]] {
            let before: Vec<Episode> = (0..LANES).map(|l| lanes.get(l)).collect();
            let mut next = lanes.state;
            next[0] = [0.03, -0.2, 0.55, 0.0, 0.1, -0.01, 0.2, 0.0];
            next[2] = [0.2, 0.0, 0.0, -1.2, 0.0, 0.0, 0.0, 0.5];
            let mut running = [true; LANES];
            lanes.end_period(&config, &next, &currents, &ready, &mut running);
            for (l, mut episode) in before.into_iter().enumerate() {
                let mut goes_on = true;
                if ready[l] {
                    let state = column(&next, l);
                    goes_on = episode.end_period(&config, Transition { state, current: currents[l], force: 0.0 });
                }
                let got = lanes.get(l);
                assert_eq!(running[l], goes_on, "lane {l}");
                assert_eq!(got.pending.reward.to_bits(), episode.pending.reward.to_bits(), "lane {l}");
                assert_eq!(got, episode, "lane {l}");
            }
        }
    }
}
