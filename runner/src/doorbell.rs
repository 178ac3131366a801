//! The queue's doorbell: rung when a run is queued in this process (by the HTTP API), so idle
//! workers take it at once instead of at their next poll.

use std::sync::{Condvar, Mutex};
use std::time::Duration;

/// The generation count means a ring between a worker's look at the queue and its wait is not
/// lost.
#[derive(Default)]
pub struct Doorbell {
    generation: Mutex<u64>,
    rung: Condvar,
}

impl Doorbell {
    pub fn ring(&self) {
        *self.generation.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        self.rung.notify_all();
    }

    /// Taken before looking at the queue; [`Doorbell::wait`] returns early on a later ring.
    pub fn generation(&self) -> u64 {
        *self.generation.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Until a ring after generation `since`, or `timeout`.
    pub fn wait(&self, since: u64, timeout: Duration) {
        let g = self.generation.lock().unwrap_or_else(|e| e.into_inner());
        let _ = self.rung.wait_timeout_while(g, timeout, |g| *g == since);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    #[test]
    fn a_ring_after_the_look_ends_the_wait_and_one_before_it_does_not_count() {
        let bell = Doorbell::default();
        bell.ring();
        let since = bell.generation();
        let start = Instant::now();
        bell.wait(since, Duration::from_millis(50));
        assert!(
            start.elapsed() >= Duration::from_millis(50),
            "an earlier ring is not this wait's"
        );
        bell.ring();
        let start = Instant::now();
        bell.wait(since, Duration::from_secs(30));
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "rung since the look: no wait"
        );
    }
}
