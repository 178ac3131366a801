//! The hand-over from the DDS reader thread to the engine: a bounded queue in which the latest
//! wins. When the engine falls behind (a stall, a burst from the publisher), the oldest samples
//! are dropped and counted instead of piling up; the engine enters what is left into its
//! window and answers only the newest ([`crate::Engine::answer`]). The capacity keeps a whole
//! window's worth of samples even for a stream [`QUEUE_WINDOWS`] times the model's rate, so
//! dropping never leaves the newest window short.

use dyad_torchscript::WINDOW;
use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

/// Windows of samples the queue holds (at the model's rate).
pub const QUEUE_WINDOWS: usize = 4;
/// The node's queue capacity in samples.
pub const QUEUE_CAPACITY: usize = QUEUE_WINDOWS * WINDOW;

struct Inner<T> {
    queue: VecDeque<T>,
    dropped: u64,
    undecodable: u64,
    closed: bool,
}

pub struct Mailbox<T> {
    capacity: usize,
    inner: Mutex<Inner<T>>,
    ready: Condvar,
}

/// What [`Mailbox::wait_take`] found besides the items.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Taken {
    /// Items dropped since the mailbox was made (oldest first, when full).
    pub dropped: u64,
    /// Undecodable messages noted since the last take.
    pub undecodable: u64,
    /// The writer is gone.
    pub closed: bool,
}

impl<T> Mailbox<T> {
    pub fn new(capacity: usize) -> Mailbox<T> {
        let capacity = capacity.max(1);
        Mailbox {
            capacity,
            inner: Mutex::new(Inner {
                queue: VecDeque::with_capacity(capacity),
                dropped: 0,
                undecodable: 0,
                closed: false,
            }),
            ready: Condvar::new(),
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// A buffer for [`Mailbox::wait_take`] that never needs to grow.
    pub fn buffer(&self) -> VecDeque<T> {
        VecDeque::with_capacity(self.capacity)
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        // A panicking writer leaves the queue consistent (every change is one call).
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Adds `item`, dropping the oldest when full; true when one was dropped.
    pub fn push(&self, item: T) -> bool {
        let mut inner = self.lock();
        let full = inner.queue.len() >= self.capacity;
        if full {
            inner.queue.pop_front();
            inner.dropped += 1;
        }
        inner.queue.push_back(item);
        drop(inner);
        self.ready.notify_one();
        full
    }

    /// A message that could not be decoded (it takes no place in the queue).
    pub fn note_undecodable(&self) {
        self.lock().undecodable += 1;
        self.ready.notify_one();
    }

    /// No more items will come.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_one();
    }

    /// Waits up to `timeout` for something to arrive, then moves everything queued into
    /// `into` (which must be empty; oldest first). Swaps buffers, so it allocates nothing when
    /// `into` came from [`Mailbox::buffer`].
    pub fn wait_take(&self, into: &mut VecDeque<T>, timeout: Duration) -> Taken {
        debug_assert!(into.is_empty());
        let mut inner = self.lock();
        if inner.queue.is_empty() && inner.undecodable == 0 && !inner.closed {
            inner = self
                .ready
                .wait_timeout_while(inner, timeout, |i| {
                    i.queue.is_empty() && i.undecodable == 0 && !i.closed
                })
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        std::mem::swap(&mut inner.queue, into);
        Taken {
            dropped: inner.dropped,
            undecodable: std::mem::take(&mut inner.undecodable),
            closed: inner.closed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latest_wins_and_drops_are_counted() {
        let m = Mailbox::new(3);
        for i in 0..10 {
            m.push(i);
        }
        m.note_undecodable();
        let mut got = m.buffer();
        let t = m.wait_take(&mut got, Duration::ZERO);
        assert_eq!(got, [7, 8, 9]);
        assert_eq!(
            t,
            Taken {
                dropped: 7,
                undecodable: 1,
                closed: false
            }
        );
        got.clear();
        let t = m.wait_take(&mut got, Duration::from_millis(1));
        assert!(got.is_empty() && t.dropped == 7 && t.undecodable == 0);
        m.close();
        assert!(
            m.wait_take(&mut got, Duration::from_secs(10)).closed,
            "close wakes the reader"
        );
    }

    #[test]
    fn a_waiting_engine_wakes_on_the_first_sample() {
        let m = std::sync::Arc::new(Mailbox::new(QUEUE_CAPACITY));
        let writer = {
            let m = m.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                m.push(1u8);
            })
        };
        let mut got = m.buffer();
        let started = std::time::Instant::now();
        m.wait_take(&mut got, Duration::from_secs(10));
        assert_eq!(got, [1]);
        assert!(started.elapsed() < Duration::from_secs(5));
        writer.join().unwrap();
    }
}
