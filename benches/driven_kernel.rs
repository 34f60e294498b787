//! What the actuation options cost in the lane kernel alone: one control period of 4096 envs,
//! eight at a time, through the plain kernel (the report's held current) and through the
//! driven kernel (`Stepper::advance_driven_lanes`) with a fractional latency's split, with the
//! current loop and the bus, and with all of them. No Python, no slots, no rewards: the least
//! the options can add to a step, whatever the code around the kernel does.
//!
//! ```text
//! cargo run --release --example driven_kernel
//! cargo run --release --example driven_kernel -- --rounds 60 --periods 100
//! ```
//!
//! Rows are measured interleaved (each round times every row once) and each keeps its best
//! round, as `bench.py` does; the ratios to the first row are what to read. The states start
//! near upright (±0.01 rad) under a small held current, so that no bound binds and nothing
//! falls: the usual balancing period. The split falls at a different fraction of the period in
//! each lane (0.05 to 0.82), as latencies drawn from a range do; every lane then takes three
//! substeps. The motor is the assumed one (0.3 ms loop, 0.3 Ω) on a 22 V bus.

use std::hint::black_box;
use std::process::ExitCode;
use std::time::Instant;

use krang_env::kernel::lanes::{LaneState, PlantLanes};
use krang_env::plant::actuation::{
    back_emf_constant, Held, Motor, MotorLanes, PieceMemo, ASSUMED_CURRENT_TIME_CONSTANT, DEFAULT_WINDING_RESISTANCE,
};
use krang_env::plant::dynamics::Plant;
use krang_env::plant::params::KrangParams;
use krang_env::sim::dispatch::{with_avx2, LANES};
use krang_env::sim::integrate::Stepper;

/// Envs stepped per period: the benchmark's target N.
const ENVS: usize = 4096;

/// What one row integrates.
#[derive(Clone, Copy)]
enum Row {
    /// `advance_lanes` under the task's stepper (2 substeps of 1 ms).
    Plain,
    /// `advance_lanes` in 3 substeps: what any split period costs at least.
    ThreeSubsteps,
    /// The driven kernel, latency split, no motor.
    Split,
    /// The driven kernel, current loop and bus, no split.
    Motor,
    /// The driven kernel, split, current loop and bus.
    Everything,
}

const ROWS: [(Row, &str); 5] = [
    (Row::Plain, "plain kernel (2 RK4 substeps)"),
    (Row::ThreeSubsteps, "plain kernel in 3 substeps"),
    (Row::Split, "driven: fractional latency"),
    (Row::Motor, "driven: current loop + 22 V bus"),
    (Row::Everything, "driven: latency + loop + bus"),
];

fn parse_args() -> Result<(usize, usize), String> {
    let (mut rounds, mut periods) = (30, 200);
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let target = match flag.as_str() {
            "--rounds" => &mut rounds,
            "--periods" => &mut periods,
            other => return Err(format!("unknown option {other:?} (options: --rounds R, --periods P)")),
        };
        let value = args.next().ok_or_else(|| format!("{flag} needs a value"))?;
        *target = value
            .parse()
            .ok()
            .filter(|&v: &usize| v > 0)
            .ok_or_else(|| format!("{flag} must be a whole number > 0, got {value:?}"))?;
    }
    Ok((rounds, periods))
}

fn main() -> ExitCode {
    let (rounds, periods) = match parse_args() {
        Ok(parsed) => parsed,
        Err(message) => {
            eprintln!("driven_kernel: error: {message}");
            return ExitCode::from(2);
        }
    };
    let params = KrangParams::default();
    let plants = PlantLanes::<LANES>::splat(&Plant::new(&params));
    let stepper = Stepper::default();
    let three = Stepper::new(stepper.control_period, stepper.control_period / 3.0).expect("a valid stepper");
    let motor = Motor {
        time_constant: ASSUMED_CURRENT_TIME_CONSTANT,
        voltage: Some(22.0),
        resistance: DEFAULT_WINDING_RESISTANCE,
        emf_per_relative_speed: back_emf_constant(&params) * params.gear_ratio,
        inverse_radius: 1.0 / params.wheel_radius,
    };
    let motors = MotorLanes::<LANES>::splat(&motor);
    let chunks = ENVS / LANES;
    let start: Vec<LaneState<LANES>> = (0..chunks)
        .map(|c| {
            let tilt: [f64; LANES] = std::array::from_fn(|l| 0.01 * ((c * LANES + l) as f64 * 0.37).sin());
            [tilt, [0.0; LANES], [0.0; LANES], [0.0; LANES]]
        })
        .collect();
    let current = [1.0; LANES];
    let split: [Held; LANES] = std::array::from_fn(|l| Held {
        earlier: 0.5,
        later: 1.0,
        split: stepper.control_period * (0.05 + 0.11 * l as f64),
    });
    let whole = [Held { earlier: 1.0, later: 1.0, split: 0.0 }; LANES];
    let loop_current = [0.8; LANES];
    let mut memos = vec![PieceMemo::<LANES>::default(); chunks];
    let mut states = start.clone();
    let mut best = [f64::INFINITY; ROWS.len()];
    for _ in 0..rounds {
        for (r, &(row, _)) in ROWS.iter().enumerate() {
            states.clone_from(&start);
            let began = Instant::now();
            with_avx2(
                #[inline(always)]
                || {
                    for k in 0..periods {
                        let t0 = [k as f64 * stepper.control_period; LANES];
                        for (s, memo) in states.iter_mut().zip(memos.iter_mut()) {
                            *s = match row {
                                Row::Plain => stepper.advance_lanes(&plants, s, &current),
                                Row::ThreeSubsteps => three.advance_lanes(&plants, s, &current),
                                Row::Split => {
                                    stepper.advance_driven_lanes(&plants, s, &split, None, &loop_current, &t0, memo).0
                                }
                                Row::Motor => {
                                    let m = Some(&motors);
                                    stepper.advance_driven_lanes(&plants, s, &whole, m, &loop_current, &t0, memo).0
                                }
                                Row::Everything => {
                                    let m = Some(&motors);
                                    stepper.advance_driven_lanes(&plants, s, &split, m, &loop_current, &t0, memo).0
                                }
                            };
                        }
                    }
                },
            );
            best[r] = best[r].min(began.elapsed().as_secs_f64() * 1e9 / (periods * ENVS) as f64);
            black_box(&states);
        }
    }
    println!("{:34} {:>16} {:>10}", format!("row (N = {ENVS}, 1 thread)"), "ns per env-period", "× plain");
    for (r, &(_, name)) in ROWS.iter().enumerate() {
        println!("{name:34} {:>16.1} {:>10.2}", best[r], best[r] / best[0]);
    }
    ExitCode::SUCCESS
}
