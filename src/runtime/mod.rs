//! What every layer runs on: the error type, worker threads and fallible allocation.
//!
//! * [`error`] — [`KrangError`](error::KrangError), the one error every fallible function
//!   returns, each naming the argument and its valid range.
//! * [`pool`] — the worker threads of a batch or rollout: a bounded count, fork-safe.
//! * [`alloc`] — fallible allocation of buffers sized by a caller.

pub mod alloc;
pub mod error;
pub mod pool;
