//! The thread pool the solver's parallel work runs on, rebuilt in a forked child.
//!
//! The solver linearizes factors in parallel and faer factorizes in parallel, both on rayon.
//! rayon's global pool does not survive `fork` (the way Python's `multiprocessing` starts its
//! workers on Linux, and the way many users run one calibration per log): the child inherits
//! the pool's bookkeeping but none of its threads, so its first parallel job waits forever. So
//! every call of the binding that solves runs through [`install`], on a pool owned here and
//! tagged with the id of the process that built it; a process that finds its parent's pool
//! builds its own. The parent's pool is leaked in the child, not dropped: its threads do not
//! exist there, and dropping it would signal them through locks a parent thread may have held
//! at the fork.
//!
//! What this does not cover: a fork taken while another thread of the parent was inside a
//! solve, holding the problem's locks (fork a process with only one thread busy, as
//! `multiprocessing` does when the pool is created before the work).

use std::sync::{Arc, Mutex};

use rayon::{ThreadPool, ThreadPoolBuilder};

/// The pool of this process, and the id of the process that built it.
static POOL: Mutex<Option<(u32, Arc<ThreadPool>)>> = Mutex::new(None);

/// This process's pool: the one built here, or a new one if the pool on record was built by
/// the parent of a fork (or none was built yet). `RAYON_NUM_THREADS` sets its size as it does
/// rayon's global pool's.
fn pool() -> Arc<ThreadPool> {
    let pid = std::process::id();
    let mut slot = POOL.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some((owner, pool)) = slot.as_ref() {
        if *owner == pid {
            return pool.clone();
        }
    }
    let pool = Arc::new(
        ThreadPoolBuilder::new()
            .thread_name(|i| format!("roamfree-solver-{i}"))
            .build()
            .expect("roamfree: cannot start the solver's threads"),
    );
    if let Some(inherited) = slot.replace((pid, pool.clone())) {
        std::mem::forget(inherited);
    }
    pool
}

/// Run `f` on this process's pool: rayon's parallel iterators and faer's parallel kernels
/// inside it use that pool.
pub fn install<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    pool().install(f)
}
