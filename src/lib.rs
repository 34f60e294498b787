//! krang-env: a simulator of Krang, a two-wheeled balancing robot, as the wheeled inverted
//! pendulum of the report "Towards Stable Balancing" (sections 3 and 4).
//!
//! Every module is pure Rust; the Python bindings live in `python` alone (feature `python`,
//! turned on by maturin), which only converts arguments and results. The folders are layers,
//! lowest first; a module uses its own layer and those before it (`tests/test_layers.py`
//! checks it):
//!
//! * [`runtime`] — the error type, the worker threads (bounded, fork-safe) and fallible
//!   allocation.
//! * [`plant`] — the physical parameters and eq. 13/16/19, the linearisation, the kick, the
//!   current limit and the motor's drive.
//! * [`kernel`] — RK4 and the lane layout, in scalar and lane forms that agree bit for bit.
//! * [`sim`] — one zero-order-hold control period, for one env or eight in lanes (with the
//!   CPU dispatch), through the gear's backlash, and the report's one-shot simulation.
//! * [`control`] — LQR, DLQR, zero-order-hold discretisation, MPC and the Kalman filters.
//! * [`env`](mod@env) — the reinforcement-learning environment core, single and batched, and
//!   the batched rollouts of linear feedback.

#![warn(missing_docs)]

pub mod control;
pub mod env;
pub mod kernel;
pub mod plant;
pub mod runtime;
pub mod sim;

#[cfg(feature = "python")]
mod python;
