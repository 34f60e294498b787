//! The plant: what Krang is and what acts on it, as the report models it and beyond.
//!
//! * [`params`] — the physical parameters, their defaults and their accepted ranges.
//! * [`dynamics`] — eq. 13/16/19: the state derivative, friction, energy.
//! * [`linearize`] — the analytic linearisation about upright.
//! * [`impulse`] — the kick: a force at the centre of mass over a time window.
//! * [`saturation`] — the motor-current limit.
//! * [`actuation`] — latency, current loop and supply voltage between command and torque.
//! * [`sincos`] — the branch-free `sin_cos` the equations are evaluated with, in a scalar and
//!   a lane form that agree bit for bit.

pub mod actuation;
pub mod dynamics;
pub mod impulse;
pub mod linearize;
pub mod params;
pub mod saturation;
pub mod sincos;
