//! Simulation over time: the plant integrated through control periods.
//!
//! * [`integrate`] — one zero-order-hold control period, cut at kick edges into RK4 substeps.
//! * [`backlash`] — the gear's dead band between motor and wheel: free motion through the gap,
//!   impacts and releases located inside the substep.
//! * [`dispatch`] — that period for eight envs in lanes, compiled for AVX2 when the CPU has it.
//! * [`simulate`] — the report's one-shot closed-loop simulation.

pub mod backlash;
pub mod dispatch;
pub mod integrate;
pub mod simulate;
