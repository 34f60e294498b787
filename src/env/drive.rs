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
    cache: &mut DriveCache,
) -> (LaneState<LANES>, [f64; LANES]) {
    let mut held = [Held { earlier: 0.0, later: 0.0, split: 0.0 }; LANES];
    let mut loop_current = [0.0; LANES];
    let has_motor = config.actuation.has_motor();
    for (l, slot) in slots.iter_mut().enumerate() {
        if !ready[l] {
            continue;
        }
        (held[l], loop_current[l]) = slot.drive_inputs(config, commands[l]);
        // The motor's constants are copied again only where the env's plant version moved.
        if !has_motor {
            continue;
        }
        let version = slot.plant().1;
        if cache.versions[l] == Some(version) {
            continue;
        }
        if let Some(m) = slot.motor(config) {
            match &mut cache.motors {
                Some(motors) => motors.set(l, &m),
                // Every lane on this first motor, so that a lane never set (not ready, or past
                // the chunk's end) integrates a valid one.
                None => cache.motors = Some(MotorLanes::splat(&m)),
            }
        }
        cache.versions[l] = Some(version);
    }
    let (reached, loop_current, applied) = config.stepper.advance_driven_lanes(
        plants,
        states,
        &held,
        cache.motors.as_ref(),
        &loop_current,
        t0,
        &mut cache.pieces,
    );
    for (l, slot) in slots.iter_mut().enumerate() {
        if ready[l] {
            slot.set_loop_current(loop_current[l]);
        }
    }
    (reached, applied)
}

/// What a chunk's driven lane periods keep from one period to the next: the last cut of each
/// lane's pieces, and its motor's constants with the plant version they were copied at (a
/// motor changes only with its env's plant version: see [`EnvSlot::motor`]), so that a period
/// copies no constant that did not change.
#[derive(Debug, Clone, Default)]
pub(crate) struct DriveCache {
    pub(super) pieces: PieceMemo<LANES>,
    /// `None` until a lane with a motor is first driven; then every lane holds a valid one.
    motors: Option<MotorLanes<LANES>>,
    versions: [Option<u64>; LANES],
}
