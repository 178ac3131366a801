//! The one loop that runs a plan on any executor ([`Backend`]): settle the jobs that need no
//! running, start the ready ones, then wait for the next report and act on it, until nothing
//! runs. Every state change goes out as a [`RunEvent`].

use crate::artifacts;
use crate::backend::{Backend, Done, Msg, Prepared};
use crate::child::Line;
use crate::exec::{write_spec, JobState, RunError, RunEvent, RunSummary};
use crate::job_slot::{self, JobSlot};
use crate::plan::PlannedJob;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// How long the loop waits for a report before it looks at the cancel flag again, so a cancel
/// request is noticed while jobs run quietly.
const WAKE_EVERY: Duration = Duration::from_millis(200);

/// One run in progress: a slot per job of the plan.
pub(crate) struct Run<'a> {
    plan: &'a [PlannedJob],
    artifacts: &'a Path,
    cancel: Option<&'a AtomicBool>,
    on_event: &'a mut dyn FnMut(RunEvent),
    slots: Vec<JobSlot>,
    running: usize,
    /// The executor was told to stop everything: attempts that fail now were stopped by us.
    killed: bool,
    /// A ready job waits for another runner's attempt of its key to end.
    blocked: bool,
}

/// Runs until no attempt is under way. `events` is the channel the executor reports on; its
/// sender must stay alive until this returns.
pub(crate) fn drive(
    mut run: Run,
    backend: &mut dyn Backend,
    events: &mpsc::Receiver<Msg>,
) -> Result<RunSummary, RunError> {
    loop {
        run.settle();
        if run.launch(backend)? {
            // A job turned out cached at its claim: its dependants may be ready now.
            continue;
        }
        if run.running == 0 && !run.blocked {
            return Ok(run.summary());
        }
        if run.cancelled() && !run.killed {
            backend.cancel()?;
            run.killed = true;
        }
        match events.recv_timeout(WAKE_EVERY) {
            Ok(Msg::Line(i, line)) => run.line(i, line),
            Ok(Msg::Done(done)) => {
                let (index, stage) = (done.index, run.plan[done.index].stage);
                // The claim is let go only once the output is committed or discarded.
                run.finish(done, backend.retries(stage))?;
                backend.ended(index);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => unreachable!("the caller holds a sender"),
        }
    }
}

impl<'a> Run<'a> {
    pub fn new(
        plan: &'a [PlannedJob],
        artifacts: &'a Path,
        cancel: Option<&'a AtomicBool>,
        on_event: &'a mut dyn FnMut(RunEvent),
    ) -> Run<'a> {
        Run {
            plan,
            artifacts,
            cancel,
            on_event,
            slots: plan.iter().map(|_| JobSlot::default()).collect(),
            running: 0,
            killed: false,
            blocked: false,
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::SeqCst))
    }

    /// Cache hits and skips, until none is left: one settled job can settle its dependants.
    fn settle(&mut self) {
        let mut progressed = true;
        while progressed {
            progressed = false;
            for i in 0..self.plan.len() {
                let store = self.artifacts;
                let settled = job_slot::settled(self.plan, &self.slots, i, |key| {
                    artifacts::is_complete(store, key)
                });
                if let Some(state) = settled {
                    self.conclude(i, state, 0.0);
                    progressed = true;
                }
            }
        }
    }

    /// Starts the ready jobs the executor has room for, unless the run is cancelled. A job
    /// whose key another attempt still holds stays ready, and the run waits for it. True when
    /// a job was found cached at its claim instead (the caller settles and launches again).
    fn launch(&mut self, backend: &mut dyn Backend) -> Result<bool, RunError> {
        self.blocked = false;
        let mut cached = false;
        let ready = job_slot::ready(self.plan, &self.slots);
        for (n, &i) in ready.iter().enumerate() {
            if self.cancelled() || self.running >= backend.max_running() {
                break;
            }
            let job = &self.plan[i];
            let staging = backend.staging(&job.key, self.slots[i].attempts() + 1);
            // Only before a first attempt: a retry must go out afresh.
            if self.slots[i].attempts() == 0 && backend.adopt(i, &staging) {
                self.begin(i);
                continue;
            }
            if !backend.claim(i, &job.key)? {
                self.blocked = true;
                continue;
            }
            // The attempt that held the key may have committed it after `settle` looked and
            // before the claim: then it is a cache hit, not a second execution.
            if self.slots[i].attempts() == 0 && artifacts::is_complete(self.artifacts, &job.key) {
                backend.ended(i);
                self.conclude(i, JobState::Cached, 0.0);
                cached = true;
                continue;
            }
            let spec = write_spec(self.plan, i, self.artifacts, &staging)?;
            let prepared = Prepared {
                index: i,
                name: job.name.clone(),
                stage: job.stage,
                key: job.key.0.clone(),
                staging,
                spec,
                any_threads: job.same_on_any_threads(),
                sharing: (self.running + ready.len() - n).min(backend.max_running()),
            };
            backend.start(prepared, &mut |i| self.begin(i))?;
        }
        backend.flush(&mut |i| self.begin(i))?;
        Ok(cached)
    }

    /// A job (or its next attempt) is under way.
    fn begin(&mut self, i: usize) {
        (self.on_event)(RunEvent::Started {
            name: self.plan[i].name.clone(),
            index: i + 1,
            total: self.plan.len(),
        });
        self.slots[i].begin();
        self.running += 1;
    }

    fn line(&mut self, i: usize, line: Line) {
        let name = self.plan[i].name.clone();
        (self.on_event)(match line {
            Line::Progress(progress) => RunEvent::Progress { name, progress },
            Line::Metric(metric) => RunEvent::Metric { name, metric },
        });
    }

    /// An attempt ended: its output is committed, or it goes again, or the job failed.
    fn finish(&mut self, done: Done, retries: u32) -> Result<(), RunError> {
        self.running -= 1;
        let (i, ended) = (done.index, done.ended);
        let job = &self.plan[i];
        let seconds = done.started.elapsed().as_secs_f64();
        let state = match ended.result {
            Ok(()) => {
                artifacts::commit(self.artifacts, &job.key, &done.staging, &ended.metrics)?;
                JobState::Executed
            }
            Err(_) if self.killed => JobState::Failed {
                exit: "stopped: the run was cancelled".into(),
                stderr_tail: ended.stderr_tail,
            },
            Err(exit) => JobState::Failed {
                exit,
                stderr_tail: ended.stderr_tail,
            },
        };
        let executed = state == JobState::Executed;
        artifacts::clean_up(self.artifacts, &job.key, &done.staging, executed);
        if let JobState::Failed { exit, .. } = &state {
            if let Some(attempt) = self.slots[i].next_attempt(retries).filter(|_| !self.killed) {
                (self.on_event)(RunEvent::Retrying {
                    name: job.name.clone(),
                    attempt,
                    exit: exit.clone(),
                });
                self.slots[i].retry();
                return Ok(());
            }
        }
        self.conclude(i, state, seconds);
        Ok(())
    }

    fn conclude(&mut self, i: usize, state: JobState, seconds: f64) {
        let outcome = artifacts::outcome(&self.plan[i], self.artifacts, state, seconds);
        (self.on_event)(RunEvent::Finished(outcome.clone()));
        self.slots[i].finish(outcome);
    }

    /// The outcomes in plan order; after a cancel, the jobs that never ran are skipped.
    fn summary(mut self) -> RunSummary {
        let cancelled = self.cancelled();
        if cancelled {
            for i in 0..self.plan.len() {
                if self.slots[i].outcome().is_none() {
                    let because = "the run was cancelled".into();
                    self.conclude(i, JobState::Skipped { because }, 0.0);
                }
            }
        }
        RunSummary {
            outcomes: self.slots.into_iter().filter_map(JobSlot::into_outcome).collect(),
            cancelled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Ended;
    use crate::job_slot::test_job as job;
    use crate::plan::{ContentHash, Stage};
    use crate::spec::Metric;
    use std::collections::BTreeMap;
    use std::path::PathBuf;
    use std::time::Instant;

    /// An executor whose attempts end at once, failing as `fails` says: (job, attempt) → exit.
    struct Fake {
        artifacts: PathBuf,
        tx: mpsc::Sender<Msg>,
        max: usize,
        retries: u32,
        fails: BTreeMap<(usize, u32), String>,
        attempts: BTreeMap<usize, u32>,
        /// Jobs an earlier runner left under way.
        adoptable: Vec<usize>,
        /// Started attempts are held until `cancel`, which fails them all.
        hold: bool,
        /// A claim finds the key just committed by another runner (its object made in `claim`).
        committed_by_another: bool,
        held: Vec<Done>,
        running: usize,
        peak: usize,
        /// Each started job's `Prepared::sharing`, by index.
        sharing: BTreeMap<usize, usize>,
        cancels: usize,
        cancel_flag: Option<std::sync::Arc<AtomicBool>>,
    }

    impl Fake {
        fn new(artifacts: &Path, tx: &mpsc::Sender<Msg>) -> Fake {
            Fake {
                artifacts: artifacts.into(),
                tx: tx.clone(),
                max: usize::MAX,
                retries: 0,
                fails: BTreeMap::new(),
                attempts: BTreeMap::new(),
                adoptable: vec![],
                hold: false,
                committed_by_another: false,
                held: vec![],
                running: 0,
                peak: 0,
                sharing: BTreeMap::new(),
                cancels: 0,
                cancel_flag: None,
            }
        }

        fn end(&mut self, index: usize, staging: PathBuf) {
            let attempt = *self.attempts.entry(index).and_modify(|a| *a += 1).or_insert(1);
            let result = self.fails.get(&(index, attempt)).cloned().map_or(Ok(()), Err);
            let done = Done {
                index,
                ended: Ended {
                    result,
                    metrics: vec![Metric::new("attempt", attempt as f64)],
                    stderr_tail: format!("attempt {attempt}"),
                },
                staging,
                started: Instant::now(),
            };
            self.running += 1;
            self.peak = self.peak.max(self.running);
            if self.hold {
                self.held.push(done);
            } else {
                self.tx.send(Msg::Done(done)).unwrap();
            }
            if let Some(flag) = &self.cancel_flag {
                flag.store(true, Ordering::SeqCst);
            }
        }
    }

    impl Backend for Fake {
        fn max_running(&self) -> usize {
            self.max
        }
        fn claim(&mut self, _job: usize, key: &ContentHash) -> Result<bool, RunError> {
            if self.committed_by_another {
                let theirs = self.artifacts.join("staging").join(format!("{}.theirs", key.0));
                std::fs::create_dir_all(&theirs).unwrap();
                std::fs::write(theirs.join("out.txt"), "theirs").unwrap();
                artifacts::commit(&self.artifacts, key, &theirs, &[]).unwrap();
                // The loop lets go of this claim with `ended`, as of an attempt's.
                self.running += 1;
            }
            Ok(true)
        }
        fn staging(&self, key: &ContentHash, _attempt: u32) -> PathBuf {
            self.artifacts.join("staging").join(&key.0)
        }
        fn adopt(&mut self, job: usize, staging: &Path) -> bool {
            let adopted = self.adoptable.contains(&job);
            if adopted {
                self.end(job, staging.to_path_buf());
            }
            adopted
        }
        fn start(&mut self, job: Prepared, started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
            assert!(job.spec.is_file(), "the spec is written before the start");
            self.sharing.insert(job.index, job.sharing);
            started(job.index);
            self.end(job.index, job.staging);
            Ok(())
        }
        fn flush(&mut self, _started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
            Ok(())
        }
        fn ended(&mut self, _job: usize) {
            self.running -= 1;
        }
        fn cancel(&mut self) -> Result<(), RunError> {
            self.cancels += 1;
            for mut done in self.held.drain(..) {
                done.ended.result = Err("killed by SIGKILL".into());
                self.tx.send(Msg::Done(done)).unwrap();
            }
            Ok(())
        }
        fn retries(&self, _stage: Stage) -> u32 {
            self.retries
        }
    }

    /// Runs `plan` on `fake` and returns the summary with every event, in words.
    fn run_on(
        plan: &[PlannedJob],
        dir: &Path,
        cancel: Option<&AtomicBool>,
        setup: impl FnOnce(&mut Fake),
    ) -> (RunSummary, Vec<String>, Fake) {
        let artifacts = artifacts::open(dir, false).unwrap();
        let (tx, rx) = mpsc::channel();
        let mut fake = Fake::new(&artifacts, &tx);
        setup(&mut fake);
        let mut events = vec![];
        let mut on_event = |e: RunEvent| {
            events.push(match e {
                RunEvent::Started { name, index, .. } => format!("start {name} {index}"),
                RunEvent::Retrying { name, attempt, .. } => format!("retry {name} {attempt}"),
                RunEvent::Finished(o) => format!("end {} {:?}", o.name, o.state),
                RunEvent::Progress { name, .. } | RunEvent::Metric { name, .. } => format!("line {name}"),
            })
        };
        let run = Run::new(plan, &artifacts, cancel, &mut on_event);
        let summary = drive(run, &mut fake, &rx).unwrap();
        (summary, events, fake)
    }

    #[test]
    fn a_failed_attempt_is_retried_and_its_dependants_wait_for_the_last() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[0])];
        let (summary, events, _) = run_on(&plan, dir.path(), None, |f| {
            f.retries = 1;
            f.fails.insert((0, 1), "exit code 4".into());
        });
        assert_eq!(
            events,
            [
                "start a 1",
                "retry a 2",
                "start a 1",
                "end a Executed",
                "start b 2",
                "end b Executed"
            ]
        );
        assert!(summary.succeeded());
        assert_eq!(summary.outcomes[0].metrics, vec![Metric::new("attempt", 2.0)]);
        let staging = std::fs::read_dir(dir.path().join("staging")).unwrap().count();
        assert_eq!(staging, 0, "every attempt's staging folder is gone");
    }

    #[test]
    fn retries_run_out_and_the_dependants_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[0]), job("c", &[])];
        let (summary, events, _) = run_on(&plan, dir.path(), None, |f| {
            f.retries = 1;
            f.fails.insert((0, 1), "exit code 4".into());
            f.fails.insert((0, 2), "exit code 5".into());
        });
        let a = &summary.outcomes[0].state;
        assert!(
            matches!(a, JobState::Failed { exit, stderr_tail } if exit == "exit code 5" && stderr_tail == "attempt 2")
        );
        let b = &summary.outcomes[1].state;
        assert!(
            matches!(b, JobState::Skipped { because } if because == "a did not succeed"),
            "{b:?}"
        );
        assert_eq!(summary.outcomes[2].state, JobState::Executed);
        assert_eq!(
            events.iter().filter(|e| e.starts_with("retry")).count(),
            1,
            "{events:?}"
        );
        assert!(!summary.succeeded());
    }

    #[test]
    fn a_key_committed_by_another_runner_before_the_claim_is_a_cache_hit() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[0])];
        let (summary, events, fake) = run_on(&plan, dir.path(), None, |f| f.committed_by_another = true);
        assert_eq!(events, ["end a Cached", "end b Cached"]);
        assert_eq!((summary.cached(), fake.attempts.len(), fake.running), (2, 0, 0));
    }

    #[test]
    fn no_more_than_max_running_at_once_and_objects_are_cache_hits_next_time() {
        let dir = tempfile::tempdir().unwrap();
        let plan: Vec<_> = ["a", "b", "c", "d", "e"].iter().map(|n| job(n, &[])).collect();
        let (summary, _, fake) = run_on(&plan, dir.path(), None, |f| f.max = 2);
        assert_eq!((summary.executed(), fake.peak), (5, 2));
        let (again, events, fake) = run_on(&plan, dir.path(), None, |_| {});
        assert_eq!((again.cached(), fake.peak), (5, 0));
        assert!(events.iter().all(|e| e.ends_with("Cached")), "{events:?}");
        assert_eq!(again.outcomes[0].metrics, vec![Metric::new("attempt", 1.0)]);
    }

    /// The executor hears how many jobs run beside one as it starts: the ready ones it has
    /// room for and those running, never more than its room; a job after all the others, alone.
    #[test]
    fn a_started_job_knows_how_many_share_the_machine() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[]), job("c", &[]), job("d", &[0, 1, 2])];
        let (summary, _, fake) = run_on(&plan, dir.path(), None, |f| f.max = 2);
        assert!(summary.succeeded());
        assert_eq!((fake.sharing[&0], fake.sharing[&1], fake.sharing[&3]), (2, 2, 1));
        assert!((1..=2).contains(&fake.sharing[&2]), "{:?}", fake.sharing);
    }

    #[test]
    fn only_a_first_attempt_is_adopted() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[])];
        let (summary, _, fake) = run_on(&plan, dir.path(), None, |f| {
            f.adoptable = vec![0];
            f.retries = 1;
            f.fails.insert((0, 1), "exit code 1".into());
        });
        assert!(summary.succeeded());
        // An adopted attempt writes no spec; the retry must have one.
        assert_eq!(fake.attempts[&0], 2);
    }

    #[test]
    fn a_cancel_stops_the_executor_once_and_skips_what_never_ran() {
        let dir = tempfile::tempdir().unwrap();
        let plan = vec![job("a", &[]), job("b", &[0]), job("c", &[])];
        let flag = std::sync::Arc::new(AtomicBool::new(false));
        let (summary, events, fake) = run_on(&plan, dir.path(), Some(&*flag), |f| {
            f.hold = true;
            f.retries = 3;
            f.max = 1;
            f.cancel_flag = Some(flag.clone());
        });
        assert_eq!(fake.cancels, 1);
        assert!(summary.cancelled && !summary.succeeded());
        let a = &summary.outcomes[0].state;
        assert!(
            matches!(a, JobState::Failed { exit, .. } if exit == "stopped: the run was cancelled"),
            "{a:?}"
        );
        let skipped = |because: &str| JobState::Skipped {
            because: because.into(),
        };
        // b's dependency failed before the run ended; c never started.
        assert_eq!(summary.outcomes[1].state, skipped("a did not succeed"));
        assert_eq!(summary.outcomes[2].state, skipped("the run was cancelled"));
        assert!(
            !events.iter().any(|e| e.starts_with("retry")),
            "a cancelled job is not retried"
        );
        assert_eq!(summary.outcomes.len(), 3);
    }
}
