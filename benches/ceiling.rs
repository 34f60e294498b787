//! The Rust ceiling of the benchmark: the environments' physics with no Python.
//!
//! N plant states are stepped T control periods through the lane kernel the environments use
//! ([`krang_env::sim::dispatch::advance_lanes`], eight envs at a time; a tail of fewer than eight
//! through [`krang_env::sim::integrate::control_step`], which gives the same numbers) under a fixed
//! linear feedback `u = −K s` (the continuous LQR gain of the default plant, Q = I,
//! R = 1) or a zero command, with the default ±50 A saturation, 2 ms period and 1 ms RK4
//! substeps. Nothing else happens: no rewards, no observations, no resets. An env step can
//! therefore never be faster than this, and the benchmark reports every row as a fraction
//! of it.
//!
//! ```text
//! cargo run --release --example ceiling -- --n 4096 --steps 2000 --threads 1
//! cargo run --release --example ceiling -- --n 1,16,256,4096,65536 --threads 1,2 --min-time 0.2
//! ```
//!
//! Options (`--n` and `--threads` take comma-separated lists; every pair is measured):
//!
//! * `--n N[,N…]` — number of envs (default 4096).
//! * `--steps T` — control periods per sweep (default 2000); every sweep restarts from the
//!   same starting tilts (spread over ±0.05 rad, the envs' default range).
//! * `--threads K[,K…]` — threads (default 1). With K > 1 each control period is spread over a
//!   rayon pool in chunks of at least 256 envs, as `Batch::step` does (and only from 512 envs
//!   on, as there); `--schedule chunk` instead hands each thread its chunk of envs for all T
//!   periods, as `rollout` does.
//! * `--policy feedback|zero` (default feedback: the states stay upright, like the envs').
//! * `--kernel lanes|scalar` (default lanes): `scalar` steps one env at a time through
//!   `control_step` alone — the plain loop without the lane kernel, for comparison.
//! * `--repeats R` — timed repeats; the best is reported (default 3).
//! * `--min-time S` — each repeat runs whole sweeps until at least S seconds passed (default 0).
//!
//! Output: one JSON object per line and per (N, threads), with `env_steps_per_s` (one env
//! advanced one control period), `ns_per_env_step` and `cpu_per_wall` (process CPU time over
//! wall time in the best repeat: about the thread count on an idle machine, less when other
//! processes took the cores).

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

use rayon::prelude::*;

use krang_env::kernel::lanes::PlantLanes;
use krang_env::plant::dynamics::Plant;
use krang_env::plant::dynamics::State;
use krang_env::plant::params::KrangParams;
use krang_env::plant::saturation::{saturate, DEFAULT_MAX_CURRENT};
use krang_env::sim::dispatch::{advance_lanes, LANES};
use krang_env::sim::integrate::{control_step, Stepper};

/// `K` of `u = −K s`: `lqr(linearize(), Q = I, R = 1)` for the default plant.
const LQR_GAIN: [f64; 4] = [-225.871_480_02, -70.530_136_83, -1.0, -7.831_002_9];

/// Fewest envs per rayon task, and the batch size below which one thread steps all: the
/// values of `Batch::step` (src/env/batch.rs, `MIN_ENVS_PER_THREAD`).
const MIN_ENVS_PER_THREAD: usize = 256;

/// Half-width of the spread of starting tilts, rad: the envs' default starting range.
const INITIAL_TILT: f64 = 0.05;

/// The golden-ratio conjugate: env `i` starts at the fractional part of `(i + ½)·γ` across
/// the tilt range, an even spread that never puts an env exactly upright (where `sin_cos`
/// would take a fast path the envs never see).
const SPREAD: f64 = 0.618_033_988_749_894_9;

#[derive(Clone, Copy, PartialEq)]
enum Policy {
    Feedback,
    Zero,
}

#[derive(Clone, Copy, PartialEq)]
enum Schedule {
    /// One parallel pass over the envs per control period (the vector env's structure).
    Step,
    /// One chunk of envs per task, stepped through all periods (the rollout's structure).
    Chunk,
}

struct Options {
    n: Vec<usize>,
    steps: usize,
    threads: Vec<usize>,
    policy: Policy,
    lanes: bool,
    schedule: Schedule,
    repeats: usize,
    min_time: f64,
}

const USAGE: &str = "usage: ceiling [--n N[,N...]] [--steps T] [--threads K[,K...]] \
[--policy feedback|zero] [--kernel lanes|scalar] [--schedule step|chunk] [--repeats R] [--min-time SECONDS]";

fn list(name: &str, value: &str) -> Result<Vec<usize>, String> {
    value
        .split(',')
        .map(|v| match v.trim().parse::<usize>() {
            Ok(x) if x >= 1 => Ok(x),
            _ => Err(format!("{name} takes integers >= 1, got {value:?}")),
        })
        .collect()
}

fn parse(args: impl Iterator<Item = String>) -> Result<Options, String> {
    let mut o = Options {
        n: vec![4096],
        steps: 2000,
        threads: vec![1],
        policy: Policy::Feedback,
        lanes: true,
        schedule: Schedule::Step,
        repeats: 3,
        min_time: 0.0,
    };
    let mut args = args.peekable();
    while let Some(flag) = args.next() {
        if flag == "--help" || flag == "-h" {
            return Err(USAGE.to_string());
        }
        let value = args.next().ok_or_else(|| format!("{flag} needs a value\n{USAGE}"))?;
        match flag.as_str() {
            "--n" => o.n = list("--n", &value)?,
            "--steps" => o.steps = list("--steps", &value)?[0],
            "--threads" => o.threads = list("--threads", &value)?,
            "--repeats" => o.repeats = list("--repeats", &value)?[0],
            "--kernel" => {
                o.lanes = match value.as_str() {
                    "lanes" => true,
                    "scalar" => false,
                    _ => return Err(format!("--kernel must be lanes or scalar, got {value:?}")),
                };
            }
            "--policy" => {
                o.policy = match value.as_str() {
                    "feedback" => Policy::Feedback,
                    "zero" => Policy::Zero,
                    _ => return Err(format!("--policy must be feedback or zero, got {value:?}")),
                }
            }
            "--schedule" => {
                o.schedule = match value.as_str() {
                    "step" => Schedule::Step,
                    "chunk" => Schedule::Chunk,
                    _ => return Err(format!("--schedule must be step or chunk, got {value:?}")),
                }
            }
            "--min-time" => {
                o.min_time = match value.parse::<f64>() {
                    Ok(t) if t.is_finite() && t >= 0.0 => t,
                    _ => return Err(format!("--min-time takes seconds >= 0, got {value:?}")),
                }
            }
            _ => return Err(format!("unknown option {flag:?}\n{USAGE}")),
        }
    }
    Ok(o)
}

/// The physics of one env over one control period, and nothing else.
struct Loop {
    plant: Plant,
    plants: PlantLanes<LANES>,
    stepper: Stepper,
    max_current: Option<f64>,
    policy: Policy,
    lanes: bool,
}

impl Loop {
    #[inline]
    fn command(&self, state: &State) -> f64 {
        match self.policy {
            Policy::Feedback => -(0..4).map(|i| LQR_GAIN[i] * state[i]).sum::<f64>(),
            Policy::Zero => 0.0,
        }
    }

    /// One control period of up to [`LANES`] states: a full group through the lane kernel.
    #[inline]
    fn step(&self, group: &mut [State], t0: f64) {
        if group.len() < LANES || !self.lanes {
            for state in group.iter_mut() {
                let command = self.command(state);
                *state = control_step(&self.plant, &self.stepper, self.max_current, state, command, t0, None).state;
            }
            return;
        }
        let mut lanes = [[0.0; LANES]; 4];
        let mut current = [0.0; LANES];
        for (j, state) in group.iter().enumerate() {
            current[j] = saturate(self.command(state), self.max_current);
            for i in 0..4 {
                lanes[i][j] = state[i];
            }
        }
        let next = advance_lanes(&self.stepper, &self.plants, &lanes, &current);
        for (j, state) in group.iter_mut().enumerate() {
            *state = [next[0][j], next[1][j], next[2][j], next[3][j]];
        }
    }
}

fn initial_states(n: usize) -> Vec<State> {
    (0..n).map(|i| [INITIAL_TILT * (2.0 * ((i as f64 + 0.5) * SPREAD).fract() - 1.0), 0.0, 0.0, 0.0]).collect()
}

/// Steps every state `steps` control periods, starting at period `k0` (which sets `t0`).
fn sweep(
    plant: &Loop,
    states: &mut [State],
    steps: usize,
    k0: usize,
    pool: Option<&rayon::ThreadPool>,
    schedule: Schedule,
) {
    let dt = plant.stepper.control_period;
    let serial = |chunk: &mut [State]| {
        for k in k0..k0 + steps {
            let t0 = k as f64 * dt;
            for group in chunk.chunks_mut(LANES) {
                plant.step(group, t0);
            }
        }
    };
    match pool {
        None => serial(states),
        Some(pool) => match schedule {
            Schedule::Step if states.len() >= 2 * MIN_ENVS_PER_THREAD => pool.install(|| {
                for k in k0..k0 + steps {
                    let t0 = k as f64 * dt;
                    states
                        .par_chunks_mut(LANES)
                        .with_min_len(MIN_ENVS_PER_THREAD / LANES)
                        .for_each(|g| plant.step(g, t0));
                }
            }),
            Schedule::Step => serial(states),
            Schedule::Chunk => {
                let chunk = states.len().div_ceil(pool.current_num_threads()).max(1);
                pool.install(|| states.par_chunks_mut(chunk).for_each(serial));
            }
        },
    }
}

/// CPU seconds used by this process (all threads), for the `cpu_per_wall` contention
/// indicator: ≈ threads when the machine is free, lower when other processes take cores.
#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
fn process_cpu_seconds() -> f64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
    }
    const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
    let mut t = Timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `t` is a valid, writable timespec; clock_gettime only writes to it.
    if unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut t) } == 0 {
        t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
    } else {
        f64::NAN
    }
}

#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
fn process_cpu_seconds() -> f64 {
    f64::NAN
}

fn measure(o: &Options, plant: &Loop, n: usize, threads: usize) -> Result<String, String> {
    let pool = if threads > 1 {
        Some(rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?)
    } else {
        None
    };
    // Every sweep restarts from the same tilted states, so that however many sweeps a repeat
    // runs the states stay in the envs' regime (tilts of a few hundredths of a rad), never
    // decaying to the tiny angles where `sin_cos` is cheaper.
    let start_states = initial_states(n);
    let mut states = start_states.clone();
    // Warm-up: page in the states, spin up the pool.
    let warm = o.steps.min(((1 << 16) / n).max(1));
    sweep(plant, &mut states, warm, 0, pool.as_ref(), o.schedule);
    let mut best = f64::INFINITY;
    let mut best_sweeps = 0;
    let mut best_cpu_per_wall = f64::NAN;
    for _ in 0..o.repeats {
        let cpu = process_cpu_seconds();
        let start = Instant::now();
        let mut sweeps = 0usize;
        loop {
            states.copy_from_slice(&start_states);
            sweep(plant, black_box(&mut states), o.steps, 0, pool.as_ref(), o.schedule);
            sweeps += 1;
            if start.elapsed().as_secs_f64() >= o.min_time {
                break;
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let cpu = process_cpu_seconds() - cpu;
        let per_sweep = wall / sweeps as f64;
        if per_sweep < best {
            best = per_sweep;
            best_sweeps = sweeps;
            best_cpu_per_wall = cpu / wall;
        }
    }
    let env_steps = (n * o.steps) as f64;
    let checksum: f64 = states.iter().flatten().sum();
    if !checksum.is_finite() {
        return Err(format!("the states stopped being finite (n = {n})"));
    }
    Ok(format!(
        "{{\"bench\": \"ceiling\", \"n\": {n}, \"steps\": {steps}, \"threads\": {threads}, \"schedule\": \"{schedule}\", \
\"policy\": \"{policy}\", \"kernel\": \"{kernel}\", \"repeats\": {repeats}, \"sweeps_in_best\": {best_sweeps}, \"seconds_per_sweep\": {best:e}, \
\"env_steps_per_s\": {rate:.1}, \"ns_per_env_step\": {ns:.3}, \"cpu_per_wall\": {cpu_per_wall}, \"checksum\": {checksum:e}}}",
        steps = o.steps,
        schedule = if o.schedule == Schedule::Step { "step" } else { "chunk" },
        policy = if o.policy == Policy::Feedback { "feedback" } else { "zero" },
        kernel = if o.lanes { "lanes" } else { "scalar" },
        repeats = o.repeats,
        rate = env_steps / best,
        ns = best / env_steps * 1e9,
        // JSON has no NaN: null where the CPU clock is unavailable.
        cpu_per_wall = if best_cpu_per_wall.is_finite() { format!("{best_cpu_per_wall:.3}") } else { "null".into() },
    ))
}

fn main() -> ExitCode {
    let o = match parse(std::env::args().skip(1)) {
        Ok(o) => o,
        Err(message) => {
            eprintln!("{message}");
            return ExitCode::from(2);
        }
    };
    let plant = Loop {
        plant: Plant::new(&KrangParams::default()),
        plants: PlantLanes::splat(&Plant::new(&KrangParams::default())),
        stepper: Stepper::default(),
        max_current: Some(DEFAULT_MAX_CURRENT),
        policy: o.policy,
        lanes: o.lanes,
    };
    for &threads in &o.threads {
        for &n in &o.n {
            match measure(&o, &plant, n, threads) {
                Ok(line) => println!("{line}"),
                Err(message) => {
                    eprintln!("ceiling: {message}");
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    ExitCode::SUCCESS
}
