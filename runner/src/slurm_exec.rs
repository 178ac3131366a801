//! The Slurm executor: ready jobs of one stage go out as one `sbatch --array` (a fan-out stage
//! such as the LSTM folds becomes one array with a `%N` throttle); one thread polls Slurm and
//! the tasks' stdout files, and reports progress, metrics and ends to the runner loop exactly
//! as local child processes do. Each task's staging folder (`staging/<key>.slurm`) holds its
//! spec, its Slurm task id and, once it ends, its exit code, so a runner that was killed and
//! restarted takes over the tasks still queued or running and commits those that finished
//! while it was gone, instead of submitting them again.

use crate::backend::{Backend, Done, Ended, Msg, Prepared};
use crate::child::{Line, STDERR_TAIL_LINES};
use crate::exec::RunError;
use crate::executor::SlurmConfig;
use crate::plan::{ContentHash, Stage};
use crate::slurm::{self, Submission, TaskRef, TaskState};
use crate::spec::{Metric, Progress};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A task's Slurm id, in its staging folder.
const SUBMITTED_FILE: &str = "submitted";
/// Written by the task script when `dyad job` exits.
const EXIT_FILE: &str = "exit_code";
/// One line per submission: array id, stage, task count, then the job keys in task order.
const SUBMISSIONS_LOG: &str = "submissions.log";
/// Polls in a row that Slurm must not know a task (and it left no exit code) before it counts
/// as lost.
const LOST_AFTER_POLLS: u32 = 3;

/// The Slurm task already submitted for this staging folder, if any.
fn submitted(staging: &Path) -> Option<TaskRef> {
    std::fs::read_to_string(staging.join(SUBMITTED_FILE))
        .ok()?
        .parse()
        .ok()
}

struct Watched {
    index: usize,
    task: TaskRef,
    staging: PathBuf,
    started: Instant,
    stdout_offset: u64,
    partial: String,
    missing: u32,
}

pub(crate) struct SlurmJobs {
    config: SlurmConfig,
    artifacts: PathBuf,
    exe: PathBuf,
    workdir: PathBuf,
    script: PathBuf,
    watch: mpsc::Sender<Watched>,
    arrays: BTreeSet<u64>,
    /// Jobs started since the last flush, by stage: each stage's go out as one array.
    queued: BTreeMap<&'static str, (Stage, Vec<Prepared>)>,
}

impl SlurmJobs {
    /// Writes the task script and starts the poller; its reports go to `events`.
    pub(crate) fn new(
        config: SlurmConfig,
        artifacts: &Path,
        exe: &Path,
        events: mpsc::Sender<Msg>,
    ) -> Result<SlurmJobs, RunError> {
        let dir = slurm::submissions_dir(artifacts);
        std::fs::create_dir_all(&dir).map_err(RunError::store(&dir))?;
        let script = dir.join("task.sh");
        std::fs::write(&script, slurm::TASK_SCRIPT).map_err(RunError::store(&script))?;
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755))
                .map_err(RunError::store(&script))?;
        }
        let (watch, watched) = mpsc::channel();
        let poll = Duration::from_millis(config.poll_ms);
        std::thread::spawn(move || poll_loop(watched, events, poll));
        Ok(SlurmJobs {
            config,
            artifacts: artifacts.to_path_buf(),
            exe: exe.to_path_buf(),
            workdir: std::env::current_dir().map_err(RunError::store(Path::new(".")))?,
            script,
            watch,
            arrays: BTreeSet::new(),
            queued: BTreeMap::new(),
        })
    }

    fn watch_task(&self, index: usize, task: TaskRef, staging: PathBuf) {
        let _ = self.watch.send(Watched {
            index,
            task,
            staging,
            started: Instant::now(),
            stdout_offset: 0,
            partial: String::new(),
            missing: 0,
        });
    }

    /// Submits the jobs of one stage as one array.
    fn submit(&mut self, stage: Stage, jobs: &[Prepared]) -> Result<(), RunError> {
        let dir = slurm::submissions_dir(&self.artifacts);
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let tasks_file = dir.join(format!("{}-{stamp}-{}.tasks", stage.name(), std::process::id()));
        let lines: String = jobs
            .iter()
            .map(|j| format!("{}\n", j.staging.display()))
            .collect();
        std::fs::write(&tasks_file, lines).map_err(RunError::store(&tasks_file))?;
        let resources = self.config.resources(stage);
        let array = slurm::submit(&Submission {
            name: format!("dyad-{}", stage.name()),
            script: &self.script,
            tasks_file: &tasks_file,
            tasks: jobs.len(),
            throttle: self.config.array_throttle,
            resources: &resources,
            log_dir: &dir,
            workdir: &self.workdir,
            env: vec![("DYAD_EXE".into(), self.exe.display().to_string())],
        })
        .map_err(|e| RunError::Slurm(e.to_string()))?;
        self.arrays.insert(array);
        let keys: Vec<&str> = jobs.iter().map(|j| j.key.as_str()).collect();
        let log = dir.join(SUBMISSIONS_LOG);
        append_line(
            &log,
            &format!("{array} {} {} {}", stage.name(), jobs.len(), keys.join(",")),
        )
        .map_err(RunError::store(&log))?;
        for (task, job) in jobs.iter().enumerate() {
            let task = TaskRef {
                array,
                task: task as u32,
            };
            let f = job.staging.join(SUBMITTED_FILE);
            std::fs::write(&f, task.to_string()).map_err(RunError::store(&f))?;
            self.watch_task(job.index, task, job.staging.clone());
        }
        Ok(())
    }
}

impl Backend for SlurmJobs {
    /// `--jobs` does not apply: Slurm queues the tasks, and `array_throttle` limits a fan-out.
    fn max_running(&self) -> usize {
        usize::MAX
    }

    /// No pid in the name: the folder outlives this runner, so the next one finds the task.
    /// One name per key, whatever the attempt: a later runner finds the task submitted for it
    /// there and adopts it (a retry clears the folder first).
    fn staging(&self, key: &ContentHash, _attempt: u32) -> PathBuf {
        self.artifacts.join("staging").join(format!("{}.slurm", key.0))
    }

    /// Watches the task an earlier runner submitted for this job, rather than submit it twice.
    fn adopt(&mut self, job: usize, staging: &Path) -> bool {
        let Some(task) = submitted(staging) else {
            return false;
        };
        self.arrays.insert(task.array);
        self.watch_task(job, task, staging.to_path_buf());
        true
    }

    fn start(&mut self, job: Prepared, _started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
        let stage = job.stage;
        self.queued
            .entry(stage.name())
            .or_insert_with(|| (stage, vec![]))
            .1
            .push(job);
        Ok(())
    }

    fn flush(&mut self, started: &mut dyn FnMut(usize)) -> Result<(), RunError> {
        for (stage, jobs) in std::mem::take(&mut self.queued).into_values() {
            self.submit(stage, &jobs)?;
            jobs.iter().for_each(|j| started(j.index));
        }
        Ok(())
    }

    /// The poller stopped watching the task when it reported the end.
    fn ended(&mut self, _job: usize) {}

    /// `scancel` of every array this runner submitted or took over.
    fn cancel(&mut self) -> Result<(), RunError> {
        let arrays: Vec<u64> = self.arrays.iter().copied().collect();
        slurm::cancel(&arrays).map_err(|e| RunError::Slurm(e.to_string()))
    }

    fn retries(&self, stage: Stage) -> u32 {
        self.config.resources(stage).retries
    }
}

fn append_line(path: &Path, line: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    writeln!(f, "{line}")
}

fn poll_loop(watched: mpsc::Receiver<Watched>, events: mpsc::Sender<Msg>, poll: Duration) {
    let mut tasks: Vec<Watched> = Vec::new();
    loop {
        // Block for the first task, then take whatever else arrived.
        if tasks.is_empty() {
            match watched.recv() {
                Ok(t) => tasks.push(t),
                Err(_) => return,
            }
        }
        tasks.extend(watched.try_iter());
        let arrays: BTreeSet<u64> = tasks.iter().map(|t| t.task.array).collect();
        let mut states: BTreeMap<u64, Result<BTreeMap<u32, TaskState>, String>> = BTreeMap::new();
        for a in arrays {
            states.insert(a, slurm::array_states(a).map_err(|e| e.to_string()));
        }
        let mut still = Vec::with_capacity(tasks.len());
        for mut t in tasks.drain(..) {
            for line in read_new_lines(&mut t) {
                if let Some(m) = Metric::parse(&line) {
                    let _ = events.send(Msg::Line(t.index, Line::Metric(m)));
                } else if let Some(p) = Progress::parse(&line) {
                    let _ = events.send(Msg::Line(t.index, Line::Progress(p)));
                }
            }
            let state = match &states[&t.task.array] {
                Ok(s) => s.get(&t.task.task).cloned(),
                // Slurm did not answer this time (controller restarting): ask again later.
                Err(_) => Some(TaskState::Live("UNKNOWN".into())),
            };
            match end_of(&mut t, state) {
                Some(result) => {
                    let ended = Ended {
                        result,
                        metrics: all_metrics(&t.staging),
                        stderr_tail: stderr_tail(&t.staging),
                    };
                    let _ = events.send(Msg::Done(Done {
                        index: t.index,
                        ended,
                        staging: t.staging,
                        started: t.started,
                    }));
                }
                None => still.push(t),
            }
        }
        tasks = still;
        std::thread::sleep(poll);
    }
}

/// `Some(Ok)` / `Some(Err(why))` once the task is over, `None` while it is not. A task that
/// finished while no runner watched still counts by its exit code, whatever Slurm remembers.
fn end_of(t: &mut Watched, state: Option<TaskState>) -> Option<Result<(), String>> {
    let code = std::fs::read_to_string(t.staging.join(EXIT_FILE))
        .ok()
        .and_then(|s| s.trim().parse::<i32>().ok());
    match (code, state) {
        (Some(0), _) => Some(Ok(())),
        // Killed by Slurm (time limit, node failure, scancel): its state says more than the
        // signal number, so wait for it.
        (Some(_), Some(TaskState::Live(_))) => None,
        (Some(_), Some(TaskState::Ended { state, code, signal })) if stopped_by_slurm(&state) => {
            Some(Err(describe_slurm_end(&state, code, signal)))
        }
        (Some(c), _) => Some(Err(describe_code(c, &stderr_tail(&t.staging)))),
        (None, Some(TaskState::Live(_))) => {
            t.missing = 0;
            None
        }
        (None, Some(TaskState::Ended { state, code, signal })) => {
            Some(Err(describe_slurm_end(&state, code, signal)))
        }
        (None, None) => {
            t.missing += 1;
            (t.missing >= LOST_AFTER_POLLS).then(|| {
                Err(format!(
                    "Slurm no longer knows task {} and it left no exit code (forgotten after MinJobAge, or the cluster lost it)",
                    t.task
                ))
            })
        }
    }
}

fn stopped_by_slurm(state: &str) -> bool {
    !matches!(state, "COMPLETED" | "FAILED")
}

/// The job's own exit code, as bash reports it (128 + signal for a killed process).
fn describe_code(code: i32, stderr_tail: &str) -> String {
    let oom = [
        "memory allocation of",
        "out of memory",
        "MemoryError",
        "bad_alloc",
    ]
    .iter()
    .any(|s| stderr_tail.contains(s));
    match code {
        _ if oom => format!("out of memory (exit code {code}; raise memory_mb)"),
        101 => "panicked (exit code 101)".into(),
        137 => "killed by SIGKILL (exit code 137: by a user, or by the OOM killer)".into(),
        c if c > 128 => format!("killed by signal {} (exit code {c})", c - 128),
        c => format!("exit code {c}"),
    }
}

/// A task that ended without writing its exit code: Slurm stopped it.
fn describe_slurm_end(state: &str, code: i32, signal: i32) -> String {
    let why = match state {
        "TIMEOUT" => "reached its time limit (raise time_limit_min)",
        "NODE_FAIL" => "its node failed",
        "OUT_OF_MEMORY" => "ran out of memory (raise memory_mb)",
        "CANCELLED" => "was cancelled (scancel)",
        "PREEMPTED" => "was preempted",
        "BOOT_FAIL" => "its node failed to boot",
        "DEADLINE" => "missed its deadline",
        "COMPLETED" => "completed without the job writing its exit code",
        _ => "ended",
    };
    format!("Slurm: the task {why} (JobState={state}, ExitCode={code}:{signal})")
}

/// Complete stdout lines written since the last poll.
fn read_new_lines(t: &mut Watched) -> Vec<String> {
    let Ok(mut f) = std::fs::File::open(t.staging.join("stdout")) else {
        return vec![];
    };
    let mut buf = String::new();
    if f.seek(SeekFrom::Start(t.stdout_offset)).is_err() || f.read_to_string(&mut buf).is_err() {
        return vec![];
    }
    t.stdout_offset += buf.len() as u64;
    t.partial.push_str(&buf);
    let Some(cut) = t.partial.rfind('\n') else {
        return vec![];
    };
    let rest = t.partial.split_off(cut + 1);
    let done = std::mem::replace(&mut t.partial, rest);
    done.lines().map(str::to_string).collect()
}

fn all_metrics(staging: &Path) -> Vec<Metric> {
    std::fs::read_to_string(staging.join("stdout"))
        .unwrap_or_default()
        .lines()
        .filter_map(Metric::parse)
        .collect()
}

fn stderr_tail(staging: &Path) -> String {
    let text = std::fs::read_to_string(staging.join("stderr")).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(STDERR_TAIL_LINES)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn watched(staging: &Path) -> Watched {
        Watched {
            index: 0,
            task: TaskRef { array: 5, task: 1 },
            staging: staging.into(),
            started: Instant::now(),
            stdout_offset: 0,
            partial: String::new(),
            missing: 0,
        }
    }

    #[test]
    fn the_exit_file_wins_then_slurm_then_lost_after_three_polls() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = watched(dir.path());
        assert_eq!(end_of(&mut t, Some(TaskState::Live("RUNNING".into()))), None);
        let timeout = end_of(
            &mut t,
            Some(TaskState::Ended {
                state: "TIMEOUT".into(),
                code: 0,
                signal: 15,
            }),
        );
        assert!(matches!(timeout, Some(Err(m)) if m.contains("time limit")));
        assert_eq!(end_of(&mut t, None), None);
        assert_eq!(end_of(&mut t, None), None);
        assert!(matches!(end_of(&mut t, None), Some(Err(m)) if m.contains("no longer knows task 5_1")));
        std::fs::write(dir.path().join("stderr"), "thread 'main' panicked\n").unwrap();
        std::fs::write(dir.path().join(EXIT_FILE), "101\n").unwrap();
        assert_eq!(end_of(&mut t, None), Some(Err("panicked (exit code 101)".into())));
        std::fs::write(dir.path().join(EXIT_FILE), "0\n").unwrap();
        // A task that finished while no runner watched: its exit code counts, whatever Slurm says.
        assert_eq!(end_of(&mut t, None), Some(Ok(())));
        assert!(describe_code(137, "").contains("SIGKILL"));
    }

    #[test]
    fn stdout_is_read_in_whole_lines_across_polls() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = watched(dir.path());
        let out = dir.path().join("stdout");
        let m = Metric::new("loss", 0.5).line();
        std::fs::write(&out, format!("{m}\n{{\"progress\": {{\"done\"")).unwrap();
        assert_eq!(read_new_lines(&mut t), vec![m.clone()]);
        std::fs::write(
            &out,
            format!("{m}\n{{\"progress\": {{\"done\": 1, \"total\": 2}}}}\n"),
        )
        .unwrap();
        let lines = read_new_lines(&mut t);
        assert_eq!(lines.len(), 1);
        assert!(Progress::parse(&lines[0]).is_some(), "{lines:?}");
        assert_eq!(all_metrics(dir.path()).len(), 1);
    }
}
