//! The local executor: each attempt is a child process of this runner (`child.rs`), at most
//! `--jobs` at once. A failure is never retried: on one machine a second attempt would meet
//! the same limits as the first. Cancelling kills the children.

use crate::backend::{Backend, Done, Ended, Msg, Prepared};
use crate::child;
use crate::exec::{RunError, RunOptions};
use crate::job_lock::JobLock;
use crate::plan::{ContentHash, Stage};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ChildStdin;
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
    /// The attempts under way whose output is the same on any thread count: their stdin, and
    /// the threads last granted ([`LocalJobs::regrant`]).
    grants: BTreeMap<usize, Grant>,
    /// Whether jobs are granted threads as they run ([`child::runner_sizes_threads`]).
    grant_threads: bool,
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
            grants: BTreeMap::new(),
            grant_threads: child::runner_sizes_threads(),
            runner: NEXT_RUNNER.fetch_add(1, Ordering::Relaxed),
        }
    }
}

/// A running job's stdin, where the runner grants it threads, and the count last granted.
struct Grant {
    stdin: ChildStdin,
    threads: usize,
}

impl LocalJobs {
    /// A job's threads as it starts: its share of the cores (`--jobs` at once), or, for one
    /// whose output is the same on any thread count, the cores shared among the jobs that run
    /// beside it as it starts: the simulator alone at the start of a run, the calibrate stage
    /// alone at its end, get them all.
    fn threads(&self, job: &Prepared) -> usize {
        if job.any_threads {
            self.share(job.sharing)
        } else {
            self.threads_per_job
        }
    }

    /// The cores shared among `running` jobs, and never less than a job's share of `--jobs`.
    fn share(&self, running: usize) -> usize {
        self.cores.div_ceil(running.max(1)).max(self.threads_per_job)
    }

    /// Grants each running job whose output is the same on any thread count its share among
    /// the jobs running now: the last fold of a leave-one-out run takes the core the one before
    /// it freed, and gives it back when another job starts beside it. A job that follows grants
    /// (the native engine's training) takes its next step on the new count; one that does not
    /// keeps the count it started with, and the cores are busier than `--jobs` says until it
    /// ends, which costs time, not results.
    fn regrant(&mut self) {
        let share = self.share(self.pids.len());
        for grant in self.grants.values_mut().filter(|g| g.threads != share) {
            // A job that has just exited reads no more: its end is already on the way.
            let _ = writeln!(grant.stdin, "{share}").and_then(|()| grant.stdin.flush());
            grant.threads = share;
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
            grants: job.any_threads && self.grant_threads,
            inherit_fd: self.locks.get(&index).map(JobLock::fd),
        };
        let (pid, stdin, wait) = child::spawn(&self.exe, &job.spec, &limits, move |line| {
            let _ = lines.send(Msg::Line(index, line));
        })
        .map_err(|source| RunError::Spawn {
            job: job.name,
            exe: self.exe.clone(),
            source,
        })?;
        started(index);
        self.pids.insert(index, pid);
        if let Some(stdin) = stdin {
            self.grants.insert(index, Grant { stdin, threads });
        }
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

    /// Every child started at once in `start`; the loop calls this after each round of starts,
    /// so the jobs now running are the ones to share the cores.
    fn flush(&mut self, _started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
        self.regrant();
        Ok(())
    }

    fn ended(&mut self, job: usize) {
        self.pids.remove(&job);
        self.locks.remove(&job);
        // Closing its stdin ends the job's reader of grants.
        self.grants.remove(&job);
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

    /// Waits for `path` to hold `want`, the lines a fake job wrote as it read its grants.
    fn wait_for(path: &Path, want: &str) {
        let deadline = Instant::now() + std::time::Duration::from_secs(30);
        let read = || std::fs::read_to_string(path).unwrap_or_default();
        while read() != want && Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        assert_eq!(read(), want, "{}", path.display());
    }

    #[test]
    fn a_running_job_that_may_use_any_threads_gets_the_core_another_frees_and_gives_it_back() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        // A job that writes down whether it was told to follow grants, then each grant it reads.
        let exe = dir.path().join("job.sh");
        let script = "#!/bin/sh\necho \"env $DYAD_THREAD_GRANTS_ON_STDIN\" >> \"$2.grants\"\nwhile read n; do echo \"$n\" >> \"$2.grants\"; done\n";
        std::fs::write(&exe, script).unwrap();
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
        let (mut l, rx) = local(2, exe.to_str().unwrap());
        (l.cores, l.grant_threads) = (2, true);
        let job = |index: usize, name: &str| Prepared {
            index,
            any_threads: true,
            sharing: 2,
            spec: dir.path().join(name),
            ..prepared(dir.path())
        };
        let grants = |name: &str| dir.path().join(format!("{name}.grants"));
        l.start(job(0, "a"), &mut |_| {}).unwrap();
        l.start(job(1, "b"), &mut |_| {}).unwrap();
        l.flush(&mut |_| {}).unwrap();
        wait_for(&grants("a"), "env 1\n");
        wait_for(&grants("b"), "env 1\n");
        // b ends and nothing takes its place: a is granted both cores.
        child::kill(l.pids[&1]);
        let Ok(Msg::Done(done)) = rx.recv_timeout(std::time::Duration::from_secs(30)) else {
            panic!("no end reported");
        };
        assert_eq!(done.index, 1);
        l.ended(1);
        l.flush(&mut |_| {}).unwrap();
        wait_for(&grants("a"), "env 1\n2\n");
        // c starts beside it: a gives the core back; c keeps the one it started with.
        l.start(job(2, "c"), &mut |_| {}).unwrap();
        l.flush(&mut |_| {}).unwrap();
        wait_for(&grants("a"), "env 1\n2\n1\n");
        wait_for(&grants("c"), "env 1\n");
        l.cancel().unwrap();
        for _ in 0..2 {
            rx.recv_timeout(std::time::Duration::from_secs(30)).unwrap();
        }
    }

    #[test]
    fn a_job_whose_output_depends_on_its_threads_is_granted_none() {
        let dir = tempfile::tempdir().unwrap();
        let (mut l, rx) = local(2, "false");
        l.grant_threads = true;
        l.start(prepared(dir.path()), &mut |_| {}).unwrap();
        assert!(l.grants.is_empty());
        rx.recv_timeout(std::time::Duration::from_secs(30)).unwrap();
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
