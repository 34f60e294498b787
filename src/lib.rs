//! krang-env: a simulator of Krang, a two-wheeled balancing robot, as the wheeled inverted
//! pendulum of the report "Towards Stable Balancing" (sections 3 and 4).
//!
//! Every module is pure Rust; the Python bindings live in `python` alone (feature `python`,
//! turned on by maturin), which only converts arguments and results.
//!
//! * [`params`] — the physical parameters, their defaults and their accepted ranges.
//! * [`dynamics`] — eq. 13/16/19: the state derivative, friction, energy.
//! * [`linearize`] — the analytic linearisation about upright.
//! * [`integrate`] — one zero-order-hold control period, cut at kick edges into RK4 substeps.
//! * [`impulse`] — the kick: a force at the centre of mass over a time window.
//! * [`saturation`] — the motor-current limit.
//! * [`actuation`] — latency, current loop and supply voltage between command and torque.
//! * [`backlash`] — the gear's dead band between motor and wheel: gap, impacts, releases.
//! * [`kernel`] — RK4, `sin_cos`, the lane layout and the CPU dispatch, in scalar and lane
//!   forms that agree bit for bit.
//! * [`simulate`] — the report's one-shot closed-loop simulation.
//! * [`control`] — LQR, DLQR, zero-order-hold discretisation.
//! * [`kalman`] — the two-state Kalman filter of section 4.9.1.
//! * [`kalman_bank`] — one filter per env, for batched estimation.
//! * [`env`](mod@env) — the reinforcement-learning environment core, single and batched.
//! * [`rollout`] — batched closed-loop rollouts of linear feedback.
//! * [`pool`] — the worker threads of a batch or rollout: a bounded count, fork-safe.
//! * [`alloc`] — fallible allocation of buffers sized by a caller.

#![warn(missing_docs)]

pub mod actuation;
pub mod alloc;
pub mod backlash;
pub mod control;
pub mod dynamics;
pub mod env;
pub mod error;
pub mod impulse;
pub mod integrate;
pub mod kalman;
pub mod kalman_bank;
pub mod kernel;
pub mod linearize;
pub mod params;
pub mod pool;
pub mod rollout;
pub mod saturation;
pub mod simulate;

#[cfg(feature = "python")]
mod python;
