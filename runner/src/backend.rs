//! What the run loop (`run_loop.rs`) asks of an executor, so that one loop serves both: local
//! child processes (`local.rs`) and Slurm arrays (`slurm_exec.rs`). An executor starts attempts
//! of ready jobs, may take over attempts an earlier runner left under way, and stops them all
//! on cancel; whatever thread watches an attempt reports back on the loop's channel as [`Msg`]s.

use crate::child::Line;
use crate::exec::RunError;
use crate::plan::{ContentHash, Stage};
use crate::spec::Metric;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub(crate) trait Backend {
    /// Attempts under way at once, at most: the loop starts no more until one ends.
    fn max_running(&self) -> usize;

    /// The staging folder attempt `attempt` (1, 2, ...) of the job with this key runs in: no
    /// two runners, nor two runs inside one process, share one.
    fn staging(&self, key: &ContentHash, attempt: u32) -> PathBuf;

    /// Takes the right to start an attempt of `job` now; false while an attempt of the same key
    /// is still alive elsewhere (another runner, or one a killed runner left), so the loop
    /// waits and asks again, and finds the key cached once that attempt commits.
    fn claim(&mut self, _job: usize, _key: &ContentHash) -> Result<bool, RunError> {
        Ok(true)
    }

    /// Watches the attempt an earlier runner left in `staging`, instead of starting one;
    /// false when there is none to take over. Asked only before a job's first attempt.
    fn adopt(&mut self, job: usize, staging: &Path) -> bool;

    /// Starts an attempt whose spec is written, or holds it for [`Backend::flush`]; `started`
    /// hears of each job the moment it is under way, so the loop's events keep that order.
    fn start(&mut self, job: Prepared, started: &mut dyn FnMut(usize)) -> Result<(), RunError>;

    /// Sends out what `start` held back; the loop calls it after each round of `start`s.
    fn flush(&mut self, started: &mut dyn FnMut(usize)) -> Result<(), RunError>;

    /// The loop has taken this job's [`Msg::Done`] and committed or discarded its output: the
    /// executor stops tracking the attempt (and lets go of its claim).
    fn ended(&mut self, job: usize);

    /// Stops every attempt under way; each still reports its end as [`Msg::Done`].
    fn cancel(&mut self) -> Result<(), RunError>;

    /// Attempts after the first that a failed job of this stage gets.
    fn retries(&self, stage: Stage) -> u32;
}

/// An attempt ready to go: its spec is in its staging folder.
pub(crate) struct Prepared {
    /// The job's place in the plan, as the executor's reports name it.
    pub index: usize,
    pub name: String,
    pub stage: Stage,
    pub key: String,
    pub staging: PathBuf,
    pub spec: PathBuf,
    /// [`crate::plan::PlannedJob::same_on_any_threads`].
    pub any_threads: bool,
    /// The jobs that will run side by side as this one starts, itself included: the running
    /// ones and the ready ones the executor has room for.
    pub sharing: usize,
}

/// What an executor reports to the loop.
pub(crate) enum Msg {
    /// A running job printed a metric or progress line.
    Line(usize, Line),
    Done(Done),
}

/// One attempt is over.
pub(crate) struct Done {
    pub index: usize,
    pub ended: Ended,
    pub staging: PathBuf,
    pub started: Instant,
}

/// How one attempt of a job ended, whichever executor ran it.
pub(crate) struct Ended {
    /// `Err` says how it failed, in words for the store and the summary.
    pub result: Result<(), String>,
    pub metrics: Vec<Metric>,
    pub stderr_tail: String,
}
