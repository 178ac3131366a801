//! The local executor: each attempt is a child process of this runner (`child.rs`), at most
//! `--jobs` at once. A failure is never retried: on one machine a second attempt would meet
//! the same limits as the first. Cancelling kills the children.

use crate::backend::{Backend, Done, Ended, Msg, Prepared};
use crate::child;
use crate::exec::{RunError, RunOptions};
use crate::job_lock::JobLock;
use crate::plan::{ContentHash, Stage};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Instant;

/// Numbers the runners of one process (the queue workers of one `dyad serve`), so their
/// staging folders differ although their pid is the same.
static NEXT_RUNNER: AtomicU64 = AtomicU64::new(0);

pub(crate) struct LocalJobs {
    artifacts: PathBuf,
    exe: PathBuf,
    memory_limit_mb: Option<u64>,
    threads_per_job: usize,
    /// This machine's cores, for a job that may have more than its share ([`LocalJobs::threads`]).
    cores: usize,
    jobs: usize,
    events: mpsc::Sender<Msg>,
    /// Pids of the attempts under way, to kill them when the run is cancelled.
    pids: BTreeMap<usize, u32>,
    /// The keys' locks, from `claim` until the attempt's output is committed or discarded.
    locks: BTreeMap<usize, JobLock>,
    /// This runner among those of its process.
    runner: u64,
}

impl LocalJobs {
    pub fn new(opts: &RunOptions, artifacts: &Path, events: mpsc::Sender<Msg>) -> LocalJobs {
        LocalJobs {
            artifacts: artifacts.to_path_buf(),
            exe: opts.exe.clone(),
            memory_limit_mb: opts.memory_limit_mb,
            threads_per_job: opts.threads_per_job,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            jobs: opts.jobs,
            events,
            pids: BTreeMap::new(),
            locks: BTreeMap::new(),
            runner: NEXT_RUNNER.fetch_add(1, Ordering::Relaxed),
        }
    }
}

impl LocalJobs {
    /// A job's threads: its share of the cores (`--jobs` at once), or, for one whose output is
    /// the same on any thread count, the cores shared among the jobs that run beside it as it
    /// starts: the simulator alone at the start of a run, the calibrate stage alone at its end,
    /// get them all. Another job may start later beside one that took them all: the cores are
    /// then busier than `--jobs` says until it ends, which costs time, not results.
    fn threads(&self, job: &Prepared) -> usize {
        if job.any_threads {
            self.cores.div_ceil(job.sharing.max(1)).max(self.threads_per_job)
        } else {
            self.threads_per_job
        }
    }
}

impl From<child::Ended> for Ended {
    fn from(e: child::Ended) -> Ended {
        let result = match &e.status {
            Ok(s) if s.success() => Ok(()),
            Ok(s) => Err(child::describe_exit(s, &e.stderr_tail)),
            Err(err) => Err(format!("waiting for the job process failed: {err}")),
        };
        Ended {
            result,
            metrics: e.metrics,
            stderr_tail: e.stderr_tail,
        }
    }
}

impl Backend for LocalJobs {
    fn max_running(&self) -> usize {
        self.jobs.max(1)
    }

    /// `<key>.<pid>.<runner>.<attempt>`: the pid tells the next runner whose folder it is (a
    /// dead runner's is removed when the store is opened); the runner and attempt numbers keep
    /// two runs of one key in one process, and two attempts, apart.
    fn staging(&self, key: &ContentHash, attempt: u32) -> PathBuf {
        let name = format!("{}.{}.{}.{attempt}", key.0, std::process::id(), self.runner);
        self.artifacts.join("staging").join(name)
    }

    fn claim(&mut self, job: usize, key: &ContentHash) -> Result<bool, RunError> {
        if self.locks.contains_key(&job) {
            return Ok(true);
        }
        Ok(match JobLock::try_take(&self.artifacts, key)? {
            Some(lock) => {
                self.locks.insert(job, lock);
                true
            }
            None => false,
        })
    }

    /// An earlier runner's children are not this runner's to wait for.
    fn adopt(&mut self, _job: usize, _staging: &Path) -> bool {
        false
    }

    fn start(&mut self, job: Prepared, started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
        let index = job.index;
        let threads = self.threads(&job);
        let started_at = Instant::now();
        let lines = self.events.clone();
        let limits = child::Limits {
            memory_limit_mb: self.memory_limit_mb,
            threads,
            inherit_fd: self.locks.get(&index).map(JobLock::fd),
        };
        let (pid, wait) = child::spawn(&self.exe, &job.spec, &limits, move |line| {
            let _ = lines.send(Msg::Line(index, line));
        })
        .map_err(|source| RunError::Spawn {
            job: job.name,
            exe: self.exe.clone(),
            source,
        })?;
        started(index);
        self.pids.insert(index, pid);
        let done = self.events.clone();
        let staging = job.staging;
        // Reading the child's stdout to its end blocks: one thread per child.
        std::thread::spawn(move || {
            let ended = wait().into();
            let _ = done.send(Msg::Done(Done {
                index,
                ended,
                staging,
                started: started_at,
            }));
        });
        Ok(())
    }

    /// Every child started at once in `start`.
    fn flush(&mut self, _started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
        Ok(())
    }

    fn ended(&mut self, job: usize) {
        self.pids.remove(&job);
        self.locks.remove(&job);
    }

    fn cancel(&mut self) -> Result<(), RunError> {
        self.pids.values().for_each(|&pid| child::kill(pid));
        Ok(())
    }

    fn retries(&self, _stage: Stage) -> u32 {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::executor::Executor;

    fn local(jobs: usize, exe: &str) -> (LocalJobs, mpsc::Receiver<Msg>) {
        let opts = RunOptions {
            jobs,
            artifacts: "store".into(),
            exe: exe.into(),
            memory_limit_mb: None,
            threads_per_job: 1,
            cancel: None,
            executor: Executor::Local,
        };
        let (tx, rx) = mpsc::channel();
        (LocalJobs::new(&opts, Path::new("store"), tx), rx)
    }

    fn prepared(dir: &Path) -> Prepared {
        Prepared {
            index: 3,
            name: "sync".into(),
            stage: Stage::Sync,
            key: "k".into(),
            staging: dir.join("staging"),
            spec: dir.join("job.json"),
            any_threads: false,
            sharing: 1,
        }
    }

    /// A job whose output is the same on any thread count gets the cores of the jobs that do
    /// not run beside it; any other, its share of `--jobs`.
    #[test]
    fn a_job_alone_that_may_use_every_core_gets_them() {
        let (mut l, _) = local(2, "dyad");
        l.cores = 4;
        l.threads_per_job = 2;
        let dir = tempfile::tempdir().unwrap();
        let job = |any_threads, sharing| Prepared {
            any_threads,
            sharing,
            ..prepared(dir.path())
        };
        assert_eq!(l.threads(&job(true, 1)), 4);
        assert_eq!(l.threads(&job(true, 2)), 2);
        assert_eq!(l.threads(&job(false, 1)), 2);
        l.cores = 3;
        assert_eq!(l.threads(&job(true, 2)), 2, "never less than its share");
    }

    #[test]
    fn staging_names_the_pid_runner_and_attempt_and_jobs_zero_still_runs_one() {
        let (l, _) = local(0, "dyad");
        let (other, _) = local(1, "dyad");
        assert_eq!(l.max_running(), 1);
        let key = ContentHash("abc".into());
        let name = |l: &LocalJobs, attempt| l.staging(&key, attempt).file_name().unwrap().to_owned();
        let pid = std::process::id();
        assert_eq!(
            name(&l, 2),
            std::ffi::OsString::from(format!("abc.{pid}.{}.2", l.runner))
        );
        // Two runners of one process (two queue workers), and two attempts, never share one.
        assert_ne!(name(&l, 1), name(&other, 1));
        assert_ne!(name(&l, 1), name(&l, 2));
        assert_eq!(l.retries(Stage::Lstm), 0);
    }

    #[test]
    fn a_key_claimed_by_one_runner_waits_in_another_until_the_first_is_done() {
        let dir = tempfile::tempdir().unwrap();
        let key = ContentHash("k".into());
        let (mut a, _) = local(1, "dyad");
        let (mut b, _) = local(1, "dyad");
        a.artifacts = dir.path().into();
        b.artifacts = dir.path().into();
        assert!(
            a.claim(0, &key).unwrap() && a.claim(0, &key).unwrap(),
            "a claim is kept"
        );
        assert!(!b.claim(5, &key).unwrap());
        a.ended(0);
        assert!(b.claim(5, &key).unwrap());
    }

    #[test]
    fn a_child_is_started_reported_and_forgotten_once_it_ended() {
        let dir = tempfile::tempdir().unwrap();
        // `false job SPEC` exits 1 at once, like a job that failed.
        let (mut l, rx) = local(2, "false");
        let mut started = vec![];
        l.start(prepared(dir.path()), &mut |i| started.push(i)).unwrap();
        assert_eq!((started, l.pids.len()), (vec![3], 1));
        let Ok(Msg::Done(done)) = rx.recv_timeout(std::time::Duration::from_secs(30)) else {
            panic!("no end reported");
        };
        assert_eq!((done.index, done.staging), (3, dir.path().join("staging")));
        assert_eq!(done.ended.result, Err("exit code 1".into()));
        l.ended(3);
        assert!(l.pids.is_empty());
    }

    #[test]
    fn a_missing_executable_is_a_spawn_error_naming_the_job() {
        let dir = tempfile::tempdir().unwrap();
        let (mut l, _) = local(1, "/nonexistent/dyad");
        let mut started = vec![];
        let err = l
            .start(prepared(dir.path()), &mut |i| started.push(i))
            .unwrap_err();
        assert!(
            matches!(err, RunError::Spawn { ref job, .. } if job == "sync"),
            "{err}"
        );
        assert!(started.is_empty() && l.pids.is_empty());
    }
}
