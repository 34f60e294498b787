//! The reinforcement-learning environment core: a task config, one env ([`slot`]) and a batch
//! of envs stepped together ([`batch`]). The Python single env, vector env and SB3 VecEnv are
//! all views of a [`batch::Batch`].

pub mod batch;
pub mod config;
pub mod gymnasium_seed;
pub(crate) mod lanes;
pub mod sensors;
pub mod slot;
pub mod snapshot;
