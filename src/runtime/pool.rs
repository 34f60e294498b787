//! The worker threads of a batch or a rollout: a bounded count, and a pool that survives
//! `fork`.
//!
//! A forked child inherits a pool's bookkeeping but not its threads, so handing it work would
//! wait forever (multiprocessing's and SB3's `fork` start method do exactly this). A
//! [`WorkerPool`] remembers the process that started its threads and, in any other process,
//! starts a fresh set before it is used.

use crate::runtime::error::{KrangError, Result};

/// Most threads one batch or rollout may use. More than there are cores only adds start-up
/// time (each thread costs about a stack and a scheduler slot) and contention; 256 is above
/// the core count of any single machine these envs are stepped on.
pub const MAX_NUM_THREADS: usize = 256;

/// Checks a requested thread count: 1 to [`MAX_NUM_THREADS`].
pub fn check_thread_count(num_threads: usize) -> Result<()> {
    if (1..=MAX_NUM_THREADS).contains(&num_threads) {
        Ok(())
    } else {
        Err(KrangError::invalid(
            "num_threads",
            format!("must be an integer in [1, {MAX_NUM_THREADS}], got {num_threads}"),
        ))
    }
}

/// A rayon pool of a fixed size (none for one thread), rebuilt in a forked child.
pub struct WorkerPool {
    threads: usize,
    pool: Option<rayon::ThreadPool>,
    /// The process whose threads `pool` holds.
    owner: u32,
}

impl WorkerPool {
    /// A pool of `num_threads` threads (checked by [`check_thread_count`]); one thread needs
    /// no pool.
    pub fn new(num_threads: usize) -> Result<Self> {
        check_thread_count(num_threads)?;
        let pool = if num_threads > 1 { Some(build(num_threads)?) } else { None };
        Ok(WorkerPool { threads: num_threads, pool, owner: std::process::id() })
    }

    /// Number of threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The pool to run on (`None` for one thread), with threads of this process.
    pub fn get(&mut self) -> Result<Option<&rayon::ThreadPool>> {
        if self.pool.is_none() {
            return Ok(None);
        }
        // `getpid` is a system call: asked only where there are threads to lose.
        let here = std::process::id();
        if self.owner != here {
            // The inherited pool's threads do not exist here, and dropping it would signal
            // them through locks that may have been held at the fork: it is leaked instead
            // (a few kilobytes, once per child).
            let fresh = build(self.threads)?;
            if let Some(inherited) = self.pool.replace(fresh) {
                std::mem::forget(inherited);
            }
            self.owner = here;
        }
        Ok(self.pool.as_ref())
    }
}

fn build(num_threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(num_threads)
        .build()
        .map_err(|e| KrangError::Resource(format!("could not start {num_threads} threads: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_counts_are_bounded() {
        assert!(check_thread_count(0).is_err());
        assert!(check_thread_count(MAX_NUM_THREADS + 1).is_err());
        let mut pool = WorkerPool::new(2).unwrap();
        assert_eq!(pool.threads(), 2);
        assert_eq!(pool.get().unwrap().map(|p| p.current_num_threads()), Some(2));
        assert!(WorkerPool::new(1).unwrap().get().unwrap().is_none());
    }
}
