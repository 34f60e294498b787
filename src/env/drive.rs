//! The driven lane period shared by a batch's step and a rollout: up to [`LANES`] envs'
//! commands go into their own actuators, the period they hold is stepped in the driven lane
//! kernel, and each actuator gets its current loop back.

use super::config::EnvConfig;
use super::slot::EnvSlot;
use crate::kernel::lanes::{LaneState, PlantLanes};
use crate::plant::actuation::{Held, MotorLanes, PieceMemo};
use crate::sim::dispatch::LANES;

/// One kick-free period of the `ready` envs among `slots` (rigid drive train, actuation
/// options on: [`EnvConfig::lane_drive`]) from `states` on `plants` at the times `t0`, under
/// `commands`: the actuators as [`EnvSlot::drive_period`] drives them, the lanes as
/// [`Stepper::advance_driven_lanes`](crate::sim::integrate::Stepper::advance_driven_lanes)
/// steps them. Returns the states reached and the currents applied at the period's end; lanes
/// that are not ready integrate no command on the first ready lane's motor, and their results
/// are the caller's to drop.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn drive_lanes(
    config: &EnvConfig,
    slots: &mut [EnvSlot],
    ready: &[bool; LANES],
    commands: &[f64],
    plants: &PlantLanes<LANES>,
    states: &LaneState<LANES>,
    t0: &[f64; LANES],
    pieces: &mut PieceMemo<LANES>,
) -> (LaneState<LANES>, [f64; LANES]) {
    let mut held = [Held { earlier: 0.0, later: 0.0, split: 0.0 }; LANES];
    let mut loop_current = [0.0; LANES];
    let mut motor: Option<MotorLanes<LANES>> = None;
    for (l, slot) in slots.iter_mut().enumerate() {
        if ready[l] {
            let (h, m, lc) = slot.drive_inputs(config, commands[l]);
            (held[l], loop_current[l]) = (h, lc);
            match (&mut motor, m) {
                (Some(motors), Some(m)) => motors.set(l, &m),
                (None, Some(m)) => motor = Some(MotorLanes::splat(&m)),
                (_, None) => {}
            }
        }
    }
    let (reached, loop_current, applied) =
        config.stepper.advance_driven_lanes(plants, states, &held, motor.as_ref(), &loop_current, t0, pieces);
    for (l, slot) in slots.iter_mut().enumerate() {
        if ready[l] {
            slot.set_loop_current(loop_current[l]);
        }
    }
    (reached, applied)
}
