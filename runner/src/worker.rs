//! The queue worker's loop: claim a run, hand it to the caller to run, count how it ended,
//! wait on the doorbell when there is none. `dyad worker`, `dyad serve`'s workers and
//! `dyad run` of a sweep (its own runs only) all turn this loop with their own claim.

use crate::doorbell::Doorbell;
use dyad_store::{QueuedRun, StoreError};
use std::time::Duration;

/// How a claimed run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunEnd {
    Succeeded,
    Failed,
    Cancelled,
    /// Another runner took it over (this worker's lease on it expired): it is theirs now.
    TakenOver,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Tally {
    pub succeeded: usize,
    pub failed: usize,
    pub cancelled: usize,
    /// Runs this worker lost to another runner (it was stopped or cut off past the lease).
    pub taken_over: usize,
}

/// `3 runs succeeded, 1 failed`, with `, 1 cancelled` and `, 1 taken over by another runner`
/// where there were any.
impl std::fmt::Display for Tally {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{} runs succeeded, {} failed", self.succeeded, self.failed)?;
        if self.cancelled > 0 {
            write!(f, ", {} cancelled", self.cancelled)?;
        }
        if self.taken_over > 0 {
            write!(f, ", {} taken over by another runner", self.taken_over)?;
        }
        Ok(())
    }
}

impl Tally {
    fn count(&mut self, end: RunEnd) {
        match end {
            RunEnd::Succeeded => self.succeeded += 1,
            RunEnd::Failed => self.failed += 1,
            RunEnd::Cancelled => self.cancelled += 1,
            RunEnd::TakenOver => self.taken_over += 1,
        }
    }
}

/// A claim: the next run and whether it is resumed (its runner died), or none now.
pub type Claim<'a> = dyn Fn() -> Result<Option<(QueuedRun, bool)>, StoreError> + 'a;

/// When the loop waits for more runs.
pub struct Polling<'a> {
    pub bell: &'a Doorbell,
    /// Between looks at an empty queue (the doorbell cuts the wait short).
    pub poll: Duration,
    /// Return once `claim` finds nothing instead of waiting.
    pub exit_when_empty: bool,
}

/// Claims runs and runs each with `run` until `claim` finds none and `exit_when_empty` (else
/// never), or a claim or a run errors.
pub fn work_loop<E: From<StoreError>>(
    polling: &Polling,
    claim: &Claim,
    run: &mut dyn FnMut(&QueuedRun, bool) -> Result<RunEnd, E>,
) -> Result<Tally, E> {
    let mut tally = Tally::default();
    loop {
        let since = polling.bell.generation();
        match claim()? {
            Some((q, resumed)) => tally.count(run(&q, resumed)?),
            None if polling.exit_when_empty => return Ok(tally),
            None => polling.bell.wait(since, polling.poll),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    fn queued(id: i64) -> QueuedRun {
        QueuedRun {
            id,
            experiment: "quick".into(),
            content: String::new(),
            provenance: "{}".into(),
        }
    }

    #[test]
    fn each_claimed_run_is_run_and_counted_until_none_is_left() {
        let left = RefCell::new(vec![4, 3, 2, 1]);
        let claim = || Ok(left.borrow_mut().pop().map(|id| (queued(id), id == 2)));
        let ends = [
            RunEnd::Succeeded,
            RunEnd::Failed,
            RunEnd::Cancelled,
            RunEnd::TakenOver,
        ];
        let mut seen = vec![];
        let mut run = |q: &QueuedRun, resumed: bool| -> Result<RunEnd, StoreError> {
            seen.push((q.id, resumed));
            Ok(ends[q.id as usize - 1])
        };
        let bell = Doorbell::default();
        let polling = Polling {
            bell: &bell,
            poll: Duration::from_secs(60),
            exit_when_empty: true,
        };
        let t = work_loop(&polling, &claim, &mut run).unwrap();
        assert_eq!(seen, [(1, false), (2, true), (3, false), (4, false)]);
        let want = Tally {
            succeeded: 1,
            failed: 1,
            cancelled: 1,
            taken_over: 1,
        };
        assert_eq!(t, want);
        assert_eq!(
            t.to_string(),
            "1 runs succeeded, 1 failed, 1 cancelled, 1 taken over by another runner"
        );
        assert_eq!(Tally::default().to_string(), "0 runs succeeded, 0 failed");
    }
}
