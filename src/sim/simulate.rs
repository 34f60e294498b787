//! The one-shot closed-loop simulation of the report's MATLAB script (section 4): a state
//! feedback `u = −K s` on the true state, a current limit and one impulse.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::kernel::lanes::LaneState;
use crate::plant::dynamics::{check_state, Plant, State};
use crate::plant::impulse::Impulse;
use crate::plant::params::KrangParams;
use crate::runtime::alloc::try_with_capacity;
use crate::runtime::error::{KrangError, Result};
use crate::sim::integrate::{control_step, Stepper};

/// Longest simulation accepted, in control periods: beyond this the arrays would not fit in
/// memory anyway.
pub const MAX_SIMULATION_STEPS: usize = 50_000_000;

/// Control periods between two looks at the stop flag of [`simulate_interruptible`].
const STOP_CHECK_STEPS: usize = 4096;

/// What to simulate besides the initial state and duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimulationSpec {
    /// The plant.
    pub params: KrangParams,
    /// Control period and RK4 substep.
    pub stepper: Stepper,
    /// Current limit, A; `None`: no saturation.
    pub max_current: Option<f64>,
    /// State-feedback gains `K` with `u = −K s`; `None`: `u = 0` (section 4.1).
    pub gains: Option<[f64; 4]>,
    /// The kick, if any.
    pub impulse: Option<Impulse>,
}

/// A simulated trajectory over `n` control periods.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Times of the states, s: `0, T_s, …, n T_s` (n + 1 entries).
    pub times: Vec<f64>,
    /// States at those times (n + 1 entries).
    pub states: Vec<State>,
    /// Applied current over each period, A (n entries).
    pub currents: Vec<f64>,
    /// Mean external force over each period, N (n entries).
    pub forces: Vec<f64>,
    /// The state stopped being finite (only possible without saturation): the trajectory ends
    /// at the last finite state.
    pub diverged: bool,
}

/// Simulates `duration` seconds (rounded up to whole control periods). Never terminates on a
/// fall: the uncontrolled body of section 4.1 swings through full turns.
pub fn simulate(initial_state: &State, duration: f64, spec: &SimulationSpec) -> Result<Trajectory> {
    simulate_interruptible(initial_state, duration, spec, &AtomicBool::new(false))
}

/// [`simulate`], stopping with [`KrangError::Interrupted`] soon after `stop` becomes true (set
/// from another thread: the Python binding sets it on Ctrl-C).
pub fn simulate_interruptible(
    initial_state: &State,
    duration: f64,
    spec: &SimulationSpec,
    stop: &AtomicBool,
) -> Result<Trajectory> {
    spec.params.validate()?;
    // The stepper's fields are public: check them as Stepper::new does.
    Stepper::new(spec.stepper.control_period, spec.stepper.max_substep)?;
    check_state("initial_state", initial_state)?;
    if !(duration.is_finite() && duration >= 0.0) {
        return Err(KrangError::invalid(
            "duration",
            format!("must be a finite number of seconds >= 0, got {duration:?}"),
        ));
    }
    if let Some(gains) = &spec.gains {
        if !gains.iter().all(|k| k.is_finite()) {
            return Err(KrangError::invalid("gains", "must be 4 finite numbers"));
        }
    }
    if let Some(limit) = spec.max_current {
        if !(limit.is_finite() && limit > 0.0) {
            return Err(KrangError::invalid(
                "max_current",
                format!("must be a finite current > 0 A or None, got {limit:?}"),
            ));
        }
    }
    if let Some(impulse) = &spec.impulse {
        impulse.validate()?;
    }
    let period = spec.stepper.control_period;
    // The slack keeps a duration that is a multiple of the period up to rounding exact.
    let steps_f = (duration / period - 1e-9).ceil().max(0.0);
    if steps_f > MAX_SIMULATION_STEPS as f64 {
        return Err(KrangError::invalid(
            "duration",
            format!("needs {steps_f} control periods; at most {MAX_SIMULATION_STEPS} are simulated in one call"),
        ));
    }
    let steps = steps_f as usize;
    let mut trajectory = Trajectory {
        times: try_with_capacity("duration", steps + 1)?,
        states: try_with_capacity("duration", steps + 1)?,
        currents: try_with_capacity("duration", steps)?,
        forces: try_with_capacity("duration", steps)?,
        diverged: false,
    };
    let plant = Plant::new(&spec.params);
    let mut state = *initial_state;
    trajectory.times.push(0.0);
    trajectory.states.push(state);
    for k in 0..steps {
        if k % STOP_CHECK_STEPS == 0 && stop.load(Ordering::Relaxed) {
            return Err(KrangError::Interrupted);
        }
        let command = spec.gains.map_or(0.0, |gains| -dot(&gains, &state));
        let t0 = k as f64 * period;
        let next = control_step(&plant, &spec.stepper, spec.max_current, &state, command, t0, spec.impulse.as_ref());
        if !next.state.iter().all(|v| v.is_finite()) {
            trajectory.diverged = true;
            break;
        }
        state = next.state;
        trajectory.times.push((k + 1) as f64 * period);
        trajectory.states.push(state);
        trajectory.currents.push(next.current);
        trajectory.forces.push(next.force);
    }
    Ok(trajectory)
}

/// `K · s`.
pub fn dot(gains: &[f64; 4], state: &State) -> f64 {
    gains[0] * state[0] + gains[1] * state[1] + gains[2] * state[2] + gains[3] * state[3]
}

/// [`dot`] for `L` gains and states at once (component-major, as the lane kernel holds
/// states): lane `l` gets exactly `dot` of its gains and state.
#[inline(always)]
pub fn dot_lanes<const L: usize>(gains: &LaneState<L>, states: &LaneState<L>) -> [f64; L] {
    let (g, s) = (gains, states);
    std::array::from_fn(|l| g[0][l] * s[0][l] + g[1][l] * s[1][l] + g[2][l] * s[2][l] + g[3][l] * s[3][l])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seed_gains() -> [f64; 4] {
        [-225.8715, -70.5301, 0.0, -7.8310]
    }

    #[test]
    fn lqr_gains_recover_from_a_kick_and_the_wheel_moves_with_the_force() {
        let spec = SimulationSpec {
            params: KrangParams::default(),
            stepper: Stepper::default(),
            max_current: Some(50.0),
            gains: Some(seed_gains()),
            impulse: Some(Impulse { force: 2000.0, start: 0.0, duration: 0.1 }),
        };
        let traj = simulate(&[0.0; 4], 20.0, &spec).unwrap();
        assert_eq!(traj.states.len(), 10_001);
        assert_eq!(traj.currents.len(), 10_000);
        let last = traj.states.last().unwrap();
        // Without a position gain the wheel speed decays on the slow closed-loop mode.
        assert!(last[0].abs() < 1e-3 && last[1].abs() < 1e-3 && last[3].abs() < 1e-2, "settled: {last:?}");
        assert!(last[2] > 0.0, "net displacement along the force");
        assert!((traj.forces[0] - 2000.0).abs() < 1e-9 && traj.forces[60] == 0.0);
        assert!(traj.currents.iter().all(|u| u.abs() <= 50.0));
    }

    #[test]
    fn saturation_bounds_the_current_and_unsaturated_exceeds_it() {
        let mut spec = SimulationSpec {
            params: KrangParams::default(),
            stepper: Stepper::default(),
            max_current: Some(50.0),
            gains: Some(seed_gains()),
            impulse: Some(Impulse { force: 9000.0, start: 0.0, duration: 0.1 }),
        };
        let saturated = simulate(&[0.0; 4], 5.0, &spec).unwrap();
        spec.max_current = None;
        let free = simulate(&[0.0; 4], 5.0, &spec).unwrap();
        let peak = |t: &Trajectory| t.currents.iter().fold(0.0_f64, |m, u| m.max(u.abs()));
        assert_eq!(peak(&saturated), 50.0);
        assert!(peak(&free) > 60.0, "without the limit a 9000 N kick needs more than 50 A: {}", peak(&free));
    }

    #[test]
    fn invalid_arguments_are_rejected() {
        let spec = SimulationSpec {
            params: KrangParams::default(),
            stepper: Stepper::default(),
            max_current: Some(50.0),
            gains: None,
            impulse: None,
        };
        assert!(simulate(&[f64::NAN, 0.0, 0.0, 0.0], 1.0, &spec).is_err());
        assert!(simulate(&[0.0; 4], -1.0, &spec).is_err());
        assert!(simulate(&[0.0; 4], 1e12, &spec).is_err());
        let bad = SimulationSpec { max_current: Some(0.0), ..spec };
        assert!(simulate(&[0.0; 4], 1.0, &bad).is_err());
    }
}
