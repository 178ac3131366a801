//! Cancellation from outside the runner's process: the HTTP API records a cancel request in
//! the store, and the process that owns the run passes it on to `run_plan`.

use dyad_store::Store;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Polls the store for a cancel request of `run` until `done`, and sets `cancel` when one
/// arrives (the runner then stops the jobs).
pub fn watch_cancel(store: &Store, run: i64, cancel: &AtomicBool, done: &AtomicBool) {
    let mut ticks = 0u32;
    while !done.load(Ordering::SeqCst) {
        // A short sleep keeps the run's end prompt; the query runs every 0.5 s.
        std::thread::sleep(Duration::from_millis(100));
        ticks += 1;
        if ticks.is_multiple_of(5) && store.cancel_requested(run).unwrap_or(false) {
            cancel.store(true, Ordering::SeqCst);
            return;
        }
    }
}
