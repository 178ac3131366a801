//! The threads a running job may use, as its runner grants them: a job whose output is the same
//! on any thread count is given the cores another job frees, and gives them back when a new job
//! starts beside it. The runner writes each new count as a line on the job's stdin
//! ([`GRANTS_ON_STDIN`]); the job's binary follows those lines into a [`Threads`], and a stage
//! that can change its thread count as it goes (the native engine's training, between batches)
//! reads it.

use std::io::BufRead;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Set (to `1`) in a job's environment by a runner that writes thread grants on its stdin.
pub const GRANTS_ON_STDIN: &str = "DYAD_THREAD_GRANTS_ON_STDIN";

/// The latest thread count granted to this job, shared by whoever reads and whoever follows the
/// grants. Cloning shares it.
#[derive(Clone, Debug, Default)]
pub struct Threads(Arc<AtomicUsize>);

impl Threads {
    /// The latest grant; `None` before the first, when the job keeps the threads it started
    /// with.
    pub fn now(&self) -> Option<usize> {
        match self.0.load(Ordering::Relaxed) {
            0 => None,
            n => Some(n),
        }
    }

    /// Grants `n` threads (at least one).
    pub fn grant(&self, n: usize) {
        self.0.store(n.max(1), Ordering::Relaxed);
    }

    /// Grants each count `lines` carries, one decimal number a line, until they end. A line
    /// that is not a number is skipped: a grant is advice, and the job's results never depend
    /// on it.
    pub fn follow(&self, lines: impl BufRead) {
        for line in lines.lines() {
            let Ok(line) = line else { return };
            if let Ok(n) = line.trim().parse::<usize>() {
                self.grant(n);
            }
        }
    }

    /// Follows `lines` on a thread of its own, for as long as they last (the runner closes a
    /// job's stdin when it forgets the job).
    pub fn follow_in_background(&self, lines: impl BufRead + Send + 'static) {
        let threads = self.clone();
        std::thread::spawn(move || threads.follow(lines));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latest_number_granted_is_the_one_read_and_other_lines_are_skipped() {
        let t = Threads::default();
        assert_eq!(t.now(), None, "no grant yet: the job keeps its threads");
        let reader = t.clone();
        t.follow("2\n 3 \nmany\n\n1\n0\n".as_bytes());
        assert_eq!(reader.now(), Some(1), "0 grants one thread, not none");
        t.follow("4".as_bytes());
        assert_eq!(reader.now(), Some(4));
    }

    #[test]
    fn grants_followed_in_the_background_reach_the_reader() {
        let t = Threads::default();
        t.follow_in_background(std::io::Cursor::new(b"5\n".to_vec()));
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while t.now().is_none() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(t.now(), Some(5));
    }
}
