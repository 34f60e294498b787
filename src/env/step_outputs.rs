//! What one step of a batch writes: the caller's output arrays (`StepOutputs`, filled in
//! place without initialising them first) and the owned arrays of a step (`StepArrays`).

use std::mem::MaybeUninit;

use super::lanes::EpisodeLanes;
use super::slot::{EnvStep, StepInfo};
use crate::kernel::lanes::LaneState;
use crate::plant::dynamics::State;
use crate::sim::dispatch::LANES;

/// Where a batch step writes its results: one entry, or one row of 4, per env.
///
/// The buffers may start uninitialised (a fresh NumPy array, to spare zero-filling what the
/// step overwrites anyway): [`Batch::step`](super::batch::Batch::step) writes every entry of every buffer, and only ever
/// writes initialised values, which is why the fields are private.
pub struct StepOutputs<'a> {
    observation: &'a mut [MaybeUninit<f32>],
    reward: &'a mut [MaybeUninit<f64>],
    terminated: &'a mut [MaybeUninit<bool>],
    truncated: &'a mut [MaybeUninit<bool>],
    state: &'a mut [MaybeUninit<f64>],
    current: &'a mut [MaybeUninit<f64>],
    force: &'a mut [MaybeUninit<f64>],
    time: &'a mut [MaybeUninit<f64>],
    diverged: &'a mut [MaybeUninit<bool>],
}

/// The buffers of a [`StepOutputs`], in its field order: measured states as float32 (N × 4,
/// row-major), rewards, terminations, truncations, true states (N × 4), applied currents (A),
/// mean forces (N), episode times (s) and divergences, one entry per env otherwise.
pub type StepBuffers<'a> = (
    &'a mut [MaybeUninit<f32>],
    &'a mut [MaybeUninit<f64>],
    &'a mut [MaybeUninit<bool>],
    &'a mut [MaybeUninit<bool>],
    &'a mut [MaybeUninit<f64>],
    &'a mut [MaybeUninit<f64>],
    &'a mut [MaybeUninit<f64>],
    &'a mut [MaybeUninit<f64>],
    &'a mut [MaybeUninit<bool>],
);

impl<'a> StepOutputs<'a> {
    /// Outputs over possibly uninitialised buffers.
    pub fn new(buffers: StepBuffers<'a>) -> Self {
        let (observation, reward, terminated, truncated, state, current, force, time, diverged) = buffers;
        StepOutputs { observation, reward, terminated, truncated, state, current, force, time, diverged }
    }

    /// Number of envs the buffers hold, or `usize::MAX` when their sizes disagree (so that
    /// [`Batch::step`](super::batch::Batch::step)'s length check refuses them).
    pub(super) fn len(&self) -> usize {
        let n = self.reward.len();
        let rows_ok = self.observation.len() == 4 * n && self.state.len() == 4 * n;
        let ok = [
            self.terminated.len(),
            self.truncated.len(),
            self.current.len(),
            self.force.len(),
            self.time.len(),
            self.diverged.len(),
        ]
        .iter()
        .all(|&len| len == n);
        if rows_ok && ok {
            n
        } else {
            usize::MAX
        }
    }

    /// The buffers of envs `..mid` and `mid..`.
    pub(super) fn split_at(self, mid: usize) -> (StepOutputs<'a>, StepOutputs<'a>) {
        let (observation, observation_r) = self.observation.split_at_mut(4 * mid);
        let (reward, reward_r) = self.reward.split_at_mut(mid);
        let (terminated, terminated_r) = self.terminated.split_at_mut(mid);
        let (truncated, truncated_r) = self.truncated.split_at_mut(mid);
        let (state, state_r) = self.state.split_at_mut(4 * mid);
        let (current, current_r) = self.current.split_at_mut(mid);
        let (force, force_r) = self.force.split_at_mut(mid);
        let (time, time_r) = self.time.split_at_mut(mid);
        let (diverged, diverged_r) = self.diverged.split_at_mut(mid);
        (
            StepOutputs { observation, reward, terminated, truncated, state, current, force, time, diverged },
            StepOutputs {
                observation: observation_r,
                reward: reward_r,
                terminated: terminated_r,
                truncated: truncated_r,
                state: state_r,
                current: current_r,
                force: force_r,
                time: time_r,
                diverged: diverged_r,
            },
        )
    }

    /// Env `i`'s transition.
    #[inline(always)]
    pub(super) fn write(&mut self, i: usize, step: &EnvStep) {
        self.write_start(i, &step.observation, &step.info);
        self.reward[i].write(step.reward);
        self.terminated[i].write(step.terminated);
        self.truncated[i].write(step.truncated);
    }

    /// Env `i`'s observation and info (all of a transition but its reward, termination and
    /// truncation): what same-step autoreset replaces with the new episode's.
    #[inline(always)]
    pub(super) fn write_start(&mut self, i: usize, observation: &State, info: &StepInfo) {
        for (j, v) in observation.iter().enumerate() {
            // The plant runs in float64; observations are float32 by the Gymnasium convention.
            self.observation[4 * i + j].write(*v as f32);
        }
        for (j, v) in info.state.iter().enumerate() {
            self.state[4 * i + j].write(*v);
        }
        self.current[i].write(info.current);
        self.force[i].write(info.force);
        self.time[i].write(info.time);
        self.diverged[i].write(info.diverged);
    }

    /// The transitions of a whole chunk of [`LANES`] envs from env `base` on, all stepped:
    /// what [`StepOutputs::write`] writes env by env, array by array.
    #[inline(always)]
    pub(super) fn write_lanes(
        &mut self,
        base: usize,
        lanes: &EpisodeLanes,
        observation: &LaneState<LANES>,
        truncated: &[bool; LANES],
        time: &[f64; LANES],
    ) {
        let rows = 4 * base..4 * (base + LANES);
        // Transposed (component-major to row-major) in registers, then stored whole: fixed
        // sizes, so that the compiler emits vector shuffles and stores without bounds checks.
        let mut observation_rows = [0.0f32; 4 * LANES];
        let mut state_rows = [0.0f64; 4 * LANES];
        for l in 0..LANES {
            for j in 0..4 {
                observation_rows[4 * l + j] = observation[j][l] as f32;
                state_rows[4 * l + j] = lanes.state[j][l];
            }
        }
        write_all(&mut self.observation[rows.clone()], &observation_rows);
        write_all(&mut self.state[rows], &state_rows);
        let envs = base..base + LANES;
        write_all(&mut self.reward[envs.clone()], &lanes.reward);
        write_all(&mut self.terminated[envs.clone()], &lanes.terminated);
        write_all(&mut self.truncated[envs.clone()], truncated);
        write_all(&mut self.current[envs.clone()], &lanes.current);
        write_all(&mut self.force[envs.clone()], &lanes.force);
        write_all(&mut self.time[envs.clone()], time);
        write_all(&mut self.diverged[envs], &lanes.diverged);
    }
}

/// Writes `values` to `out`, of the same length.
#[inline(always)]
pub(super) fn write_all<T: Copy, const K: usize>(out: &mut [MaybeUninit<T>], values: &[T; K]) {
    let out: &mut [MaybeUninit<T>; K] = out.try_into().expect("an output range of the chunk's size");
    for (o, v) in out.iter_mut().zip(values) {
        o.write(*v);
    }
}

/// Owned buffers for [`StepOutputs`], to be handed over to the caller after a step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepArrays {
    /// Measured states as float32, N × 4, row-major.
    pub observation: Vec<f32>,
    /// Rewards, N.
    pub reward: Vec<f64>,
    /// Terminations, N.
    pub terminated: Vec<bool>,
    /// Truncations, N.
    pub truncated: Vec<bool>,
    /// True states, N × 4, row-major.
    pub state: Vec<f64>,
    /// Applied currents, A, N.
    pub current: Vec<f64>,
    /// Mean forces, N, N.
    pub force: Vec<f64>,
    /// Episode times, s, N.
    pub time: Vec<f64>,
    /// Divergences, N.
    pub diverged: Vec<bool>,
}

/// `values` as a slice of possibly-uninitialised values, for [`StepOutputs`].
pub(super) fn as_uninit<T: Copy>(values: &mut [T]) -> &mut [MaybeUninit<T>] {
    // SAFETY: `MaybeUninit<T>` has the layout of `T`, and the slice stays initialised because
    // `StepOutputs`, the only user, writes nothing but initialised values through it.
    unsafe { &mut *(values as *mut [T] as *mut [MaybeUninit<T>]) }
}

impl StepArrays {
    /// Zeroed buffers for `n` envs.
    pub fn zeros(n: usize) -> Self {
        StepArrays {
            observation: vec![0.0; 4 * n],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            state: vec![0.0; 4 * n],
            current: vec![0.0; n],
            force: vec![0.0; n],
            time: vec![0.0; n],
            diverged: vec![false; n],
        }
    }

    /// Borrowed views for [`Batch::step`](super::batch::Batch::step).
    pub fn outputs(&mut self) -> StepOutputs<'_> {
        StepOutputs::new((
            as_uninit(&mut self.observation),
            as_uninit(&mut self.reward),
            as_uninit(&mut self.terminated),
            as_uninit(&mut self.truncated),
            as_uninit(&mut self.state),
            as_uninit(&mut self.current),
            as_uninit(&mut self.force),
            as_uninit(&mut self.time),
            as_uninit(&mut self.diverged),
        ))
    }
}
