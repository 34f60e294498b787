//! Long core calls that Ctrl-C can stop.
//!
//! Python handles a signal only on its main thread and only when that thread runs Python
//! code, so a call that spends minutes in Rust would ignore Ctrl-C. Such a call runs here on a
//! helper thread with the GIL released, while the calling thread wakes every
//! [`SIGNAL_POLL`] to let Python handle pending signals; when a handler raises (Ctrl-C's
//! `KeyboardInterrupt`), the core's stop flag is set, the call returns
//! [`KrangError::Interrupted`] within a few milliseconds, and that exception is raised.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, RecvTimeoutError};
use std::time::Duration;

use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;

use crate::runtime::error::{KrangError, Result};

/// How often a waiting call lets Python handle signals.
const SIGNAL_POLL: Duration = Duration::from_millis(20);

/// Work below this many RK4-substep-sized units runs inline: it ends within milliseconds,
/// and a helper thread would cost more than the call.
pub const INLINE_WORK: u64 = 1 << 16;

/// Runs `work` (which must return soon after its flag becomes true) with the GIL released and
/// Ctrl-C honoured; `work_estimate` (roughly, RK4 substeps over all envs) decides whether it
/// is long enough to need a helper thread.
pub fn interruptible<T: Send>(
    py: Python<'_>,
    work_estimate: u64,
    work: impl FnOnce(&AtomicBool) -> Result<T> + Send,
) -> PyResult<T> {
    let stop = AtomicBool::new(false);
    if work_estimate < INLINE_WORK {
        return py.detach(|| work(&stop)).map_err(PyErr::from);
    }
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        std::thread::scope(|scope| {
            let (sender, receiver) = channel();
            let stop = &stop;
            scope.spawn(move || {
                // The receiver outlives this thread (the scope joins it first).
                let _ = sender.send(work(stop));
            });
            loop {
                match receiver.recv_timeout(SIGNAL_POLL) {
                    Ok(result) => return result,
                    Err(RecvTimeoutError::Timeout) if raised.is_none() => {
                        if let Err(err) = Python::attach(|py| py.check_signals()) {
                            raised = Some(err);
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => {
                        return Err(KrangError::Resource(
                            "the worker thread of a long call ended without a result".into(),
                        ))
                    }
                }
            }
        })
    });
    match (result, raised) {
        (Err(KrangError::Interrupted), Some(err)) => Err(err),
        (Err(KrangError::Interrupted), None) => Err(PyKeyboardInterrupt::new_err("interrupted")),
        // A signal whose handler raised while the call finished anyway still propagates.
        (_, Some(err)) => Err(err),
        (result, None) => result.map_err(PyErr::from),
    }
}
