//! The reinforcement-learning environment core: a task config, one env ([`slot`]) and a batch
//! of envs stepped together ([`batch`]). The Python single env, vector env and SB3 VecEnv are
//! all views of a [`batch::Batch`]; [`rollout`] runs the same episodes under linear feedback
//! (optionally through a Kalman filter) without a caller in the loop.

pub mod batch;
pub mod config;
mod drive;
pub mod gymnasium_seed;
pub(crate) mod lanes;
pub mod rollout;
pub mod sensors;
pub mod slot;
pub mod snapshot;
mod step_engine;
mod step_outputs;
