//! Running a plan: each job is a child process (`<exe> job SPEC.json`) writing into a staging
//! folder of the artifact store, renamed to `objects/<key>` only when the job succeeded, so a
//! crash never leaves a complete-looking artifact. A job whose key is already an object is a
//! cache hit. A failed job keeps its stderr tail; the jobs that need it are skipped.

use crate::child::{self, Line};
use crate::executor::Executor;
use crate::plan::{ContentHash, PlannedJob, Stage};
use crate::slurm_exec::{self, Prepared, SlurmJobs};
use crate::spec::{JobSpec, Metric, Progress};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("artifact store {path}: {source}")]
    Store {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start job {job} ({exe}): {source}")]
    Spawn {
        job: String,
        exe: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("Slurm executor: {0}")]
    Slurm(String),
}

#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Jobs run at the same time.
    pub jobs: usize,
    pub artifacts: PathBuf,
    /// The `dyad` binary that runs `job SPEC`.
    pub exe: PathBuf,
    /// Address-space limit of each job process; a job that needs more fails as out of memory.
    pub memory_limit_mb: Option<u64>,
    /// Threads each job may use (OMP/MKL/rayon pools), normally cores / jobs.
    pub threads_per_job: usize,
    /// Set by whoever cancels the run: running jobs are killed, no more start.
    pub cancel: Option<Arc<AtomicBool>>,
    /// Child processes of this runner, or Slurm batch jobs.
    pub executor: Executor,
}

#[derive(Clone, Debug, PartialEq)]
pub enum JobState {
    Cached,
    Executed,
    Failed { exit: String, stderr_tail: String },
    Skipped { because: String },
}

#[derive(Clone, Debug)]
pub struct JobOutcome {
    pub name: String,
    pub stage: Stage,
    pub key: ContentHash,
    pub state: JobState,
    pub seconds: f64,
    pub metrics: Vec<Metric>,
    pub output: PathBuf,
}

#[derive(Clone, Debug)]
pub enum RunEvent {
    Started {
        name: String,
        index: usize,
        total: usize,
    },
    /// A running job's own progress line.
    Progress {
        name: String,
        progress: Progress,
    },
    /// A metric a running job just printed (it comes again in the job's outcome).
    Metric {
        name: String,
        metric: Metric,
    },
    /// An attempt failed and the job goes again (the stage's `retries`).
    Retrying {
        name: String,
        /// The attempt that starts next, from 2.
        attempt: u32,
        exit: String,
    },
    Finished(JobOutcome),
}

#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub outcomes: Vec<JobOutcome>,
    /// The run was cancelled: killed jobs failed, the rest were skipped.
    pub cancelled: bool,
}

impl RunSummary {
    pub fn count(&self, f: impl Fn(&JobState) -> bool) -> usize {
        self.outcomes.iter().filter(|o| f(&o.state)).count()
    }
    pub fn executed(&self) -> usize {
        self.count(|s| *s == JobState::Executed)
    }
    pub fn cached(&self) -> usize {
        self.count(|s| *s == JobState::Cached)
    }
    pub fn succeeded(&self) -> bool {
        !self.cancelled
            && self.count(|s| matches!(s, JobState::Failed { .. } | JobState::Skipped { .. })) == 0
    }
}

const METRICS_FILE: &str = "metrics.jsonl";

fn object(artifacts: &Path, key: &ContentHash) -> PathBuf {
    artifacts.join("objects").join(&key.0)
}

fn read_metrics(dir: &Path) -> Vec<Metric> {
    std::fs::read_to_string(dir.join(METRICS_FILE))
        .unwrap_or_default()
        .lines()
        .filter_map(Metric::parse)
        .collect()
}

/// Staging folders are named `<key>.<runner pid>`; those of runners that are gone (killed
/// mid-job) are garbage.
fn remove_dead_staging(staging: &Path) {
    for entry in std::fs::read_dir(staging).into_iter().flatten().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let pid = name.rsplit_once('.').and_then(|(_, p)| p.parse::<u32>().ok());
        if pid.is_some_and(|p| p != std::process::id() && !Path::new(&format!("/proc/{p}")).exists()) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// How one attempt of a job ended, whichever executor ran it.
pub(crate) struct Ended {
    /// `Err` says how it failed, in words for the store and the summary.
    pub result: Result<(), String>,
    pub metrics: Vec<Metric>,
    pub stderr_tail: String,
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

pub(crate) enum Msg {
    Line(usize, Line),
    Done {
        index: usize,
        ended: Ended,
        staging: PathBuf,
        started: Instant,
    },
}

/// The job's spec in its staging folder: inputs are the objects of its dependencies.
fn write_spec(plan: &[PlannedJob], i: usize, artifacts: &Path, staging: &Path) -> Result<PathBuf, RunError> {
    let job = &plan[i];
    let mut inputs = BTreeMap::new();
    for (name, d) in &job.deps {
        inputs.insert(name.clone(), object(artifacts, &plan[*d].key));
    }
    if let Some((raw, _)) = &job.raw_input {
        inputs.insert("raw".to_string(), raw.clone());
    }
    let spec = JobSpec {
        name: job.name.clone(),
        stage: job.stage,
        params: job.params.clone(),
        inputs,
        output: staging.join("out"),
        scratch: Some(artifacts.join("scratch").join(&job.key.0)),
    };
    let store_err = |source| RunError::Store {
        path: staging.to_path_buf(),
        source,
    };
    let _ = std::fs::remove_dir_all(staging);
    std::fs::create_dir_all(staging).map_err(store_err)?;
    let spec_path = staging.join("job.json");
    std::fs::write(
        &spec_path,
        serde_json::to_vec_pretty(&spec).expect("spec serialises"),
    )
    .map_err(store_err)?;
    Ok(spec_path)
}

/// A job (or its next attempt) is under way.
fn begin(
    plan: &[PlannedJob],
    i: usize,
    on_event: &mut dyn FnMut(RunEvent),
    started: &mut [bool],
    attempts: &mut [u32],
    running: &mut usize,
) {
    on_event(RunEvent::Started {
        name: plan[i].name.clone(),
        index: i + 1,
        total: plan.len(),
    });
    started[i] = true;
    attempts[i] += 1;
    *running += 1;
}

/// Runs `plan` (jobs in dependency order) and reports every state change to `on_event`.
pub fn run_plan(
    plan: &[PlannedJob],
    opts: &RunOptions,
    on_event: &mut dyn FnMut(RunEvent),
) -> Result<RunSummary, RunError> {
    let store_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RunError::Store { path, source }
    };
    for sub in ["objects", "staging"] {
        let p = opts.artifacts.join(sub);
        std::fs::create_dir_all(&p).map_err(store_err(&p))?;
    }
    // Slurm tasks run elsewhere and outlive this process: they get absolute paths.
    let artifacts = match opts.executor {
        Executor::Local => opts.artifacts.clone(),
        Executor::Slurm(_) => opts
            .artifacts
            .canonicalize()
            .map_err(store_err(&opts.artifacts))?,
    };
    let artifacts = artifacts.as_path();
    remove_dead_staging(&artifacts.join("staging"));
    let mut outcomes: Vec<Option<JobOutcome>> = vec![None; plan.len()];
    let mut started = vec![false; plan.len()];
    let mut attempts = vec![0u32; plan.len()];
    let mut running = 0usize;
    // Pids of the running jobs, to kill them when the run is cancelled.
    let mut pids: BTreeMap<usize, u32> = BTreeMap::new();
    let cancelled = || opts.cancel.as_ref().is_some_and(|c| c.load(Ordering::SeqCst));
    let mut killed = false;
    let (tx, rx) = mpsc::channel::<Msg>();
    let mut slurm = match &opts.executor {
        Executor::Local => None,
        Executor::Slurm(config) => Some(SlurmJobs::start(
            config.clone(),
            artifacts,
            &opts.exe,
            tx.clone(),
        )?),
    };
    loop {
        // Settle what can be settled without running: cache hits and skips.
        let mut progressed = true;
        while progressed {
            progressed = false;
            for (i, job) in plan.iter().enumerate() {
                if started[i] || outcomes[i].is_some() || job.deps.iter().any(|(_, d)| outcomes[*d].is_none())
                {
                    continue;
                }
                let obj = object(artifacts, &job.key);
                let failed_dep = job.deps.iter().find(|(_, d)| {
                    matches!(
                        outcomes[*d].as_ref().map(|o| &o.state),
                        Some(JobState::Failed { .. } | JobState::Skipped { .. })
                    )
                });
                let state = if let Some((_, d)) = failed_dep {
                    JobState::Skipped {
                        because: format!("{} did not succeed", plan[*d].name),
                    }
                } else if obj.is_dir() {
                    JobState::Cached
                } else {
                    continue;
                };
                let outcome = JobOutcome {
                    name: job.name.clone(),
                    stage: job.stage,
                    key: job.key.clone(),
                    metrics: if state == JobState::Cached {
                        read_metrics(&obj)
                    } else {
                        vec![]
                    },
                    state,
                    seconds: 0.0,
                    output: obj,
                };
                on_event(RunEvent::Finished(outcome.clone()));
                outcomes[i] = Some(outcome);
                progressed = true;
            }
        }
        let ready: Vec<usize> = (0..plan.len())
            .filter(|&i| {
                !started[i]
                    && outcomes[i].is_none()
                    && plan[i].deps.iter().all(|(_, d)| {
                        matches!(
                            outcomes[*d].as_ref().map(|o| &o.state),
                            Some(JobState::Cached | JobState::Executed)
                        )
                    })
            })
            .collect();
        if let Some(slurm) = slurm.as_mut() {
            // Ready jobs of one stage go out as one array; a task an earlier runner submitted
            // is watched again rather than submitted twice.
            let mut by_stage: BTreeMap<&str, (Stage, Vec<Prepared>)> = BTreeMap::new();
            for &i in ready.iter().take_while(|_| !cancelled()) {
                let staging = slurm_exec::staging_dir(artifacts, &plan[i].key.0);
                // Only before a first attempt: a retry must be submitted afresh.
                if attempts[i] == 0 && slurm.adopt(i, &staging) {
                    begin(plan, i, on_event, &mut started, &mut attempts, &mut running);
                    continue;
                }
                write_spec(plan, i, artifacts, &staging)?;
                by_stage
                    .entry(plan[i].stage.name())
                    .or_insert_with(|| (plan[i].stage, vec![]))
                    .1
                    .push(Prepared {
                        index: i,
                        key: plan[i].key.0.clone(),
                        staging,
                    });
            }
            for (stage, jobs) in by_stage.into_values() {
                slurm.submit(stage, &jobs)?;
                for Prepared { index: i, .. } in jobs {
                    begin(plan, i, on_event, &mut started, &mut attempts, &mut running);
                }
            }
        } else {
            for i in ready {
                if running >= opts.jobs.max(1) || cancelled() {
                    break;
                }
                let job = &plan[i];
                let staging = artifacts
                    .join("staging")
                    .join(format!("{}.{}", job.key.0, std::process::id()));
                let spec_path = write_spec(plan, i, artifacts, &staging)?;
                let started_at = Instant::now();
                let progress_tx = tx.clone();
                let (pid, wait) = child::spawn(
                    &opts.exe,
                    &spec_path,
                    opts.memory_limit_mb,
                    opts.threads_per_job,
                    move |line| {
                        let _ = progress_tx.send(Msg::Line(i, line));
                    },
                )
                .map_err(|source| RunError::Spawn {
                    job: job.name.clone(),
                    exe: opts.exe.clone(),
                    source,
                })?;
                begin(plan, i, on_event, &mut started, &mut attempts, &mut running);
                pids.insert(i, pid);
                let tx = tx.clone();
                std::thread::spawn(move || {
                    let ended = wait().into();
                    let _ = tx.send(Msg::Done {
                        index: i,
                        ended,
                        staging,
                        started: started_at,
                    });
                });
            }
        }
        if running == 0 {
            break;
        }
        if cancelled() && !killed {
            pids.values().for_each(|&pid| child::kill(pid));
            if let Some(slurm) = &slurm {
                slurm.cancel()?;
            }
            killed = true;
        }
        // Wake up now and then to notice a cancel request while jobs run quietly.
        let msg = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(msg) => msg,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => unreachable!("this function holds a sender"),
        };
        let (index, ended, staging, started_at) = match msg {
            Msg::Line(i, line) => {
                let name = plan[i].name.clone();
                on_event(match line {
                    Line::Progress(progress) => RunEvent::Progress { name, progress },
                    Line::Metric(metric) => RunEvent::Metric { name, metric },
                });
                continue;
            }
            Msg::Done {
                index,
                ended,
                staging,
                started,
            } => (index, ended, staging, started),
        };
        running -= 1;
        pids.remove(&index);
        let job = &plan[index];
        let obj = object(artifacts, &job.key);
        let seconds = started_at.elapsed().as_secs_f64();
        let state = match ended.result {
            Ok(()) => {
                let metrics: String = ended.metrics.iter().map(|m| m.line() + "\n").collect();
                let out_dir = staging.join("out");
                std::fs::create_dir_all(&out_dir).map_err(store_err(&out_dir))?;
                std::fs::write(out_dir.join(METRICS_FILE), metrics).map_err(store_err(&out_dir))?;
                match std::fs::rename(&out_dir, &obj) {
                    Ok(()) => JobState::Executed,
                    // Another runner finished the same key first: same content.
                    Err(_) if obj.is_dir() => JobState::Executed,
                    Err(e) => return Err(RunError::Store { path: obj, source: e }),
                }
            }
            Err(_) if killed => JobState::Failed {
                exit: "stopped: the run was cancelled".into(),
                stderr_tail: ended.stderr_tail,
            },
            Err(exit) => JobState::Failed {
                exit,
                stderr_tail: ended.stderr_tail,
            },
        };
        let _ = std::fs::remove_dir_all(&staging);
        if state == JobState::Executed {
            let _ = std::fs::remove_dir_all(artifacts.join("scratch").join(&job.key.0));
        }
        let retries = slurm.as_ref().map_or(0, |s| s.retries(job.stage));
        if let JobState::Failed { exit, .. } = &state {
            if !killed && attempts[index] <= retries {
                // The scratch folder stays: a retried training resumes from its checkpoint.
                on_event(RunEvent::Retrying {
                    name: job.name.clone(),
                    attempt: attempts[index] + 1,
                    exit: exit.clone(),
                });
                started[index] = false;
                continue;
            }
        }
        let outcome = JobOutcome {
            name: job.name.clone(),
            stage: job.stage,
            key: job.key.clone(),
            metrics: if state == JobState::Executed {
                read_metrics(&obj)
            } else {
                vec![]
            },
            state,
            seconds,
            output: obj,
        };
        on_event(RunEvent::Finished(outcome.clone()));
        outcomes[index] = Some(outcome);
    }
    let cancelled = cancelled();
    if cancelled {
        for (i, job) in plan.iter().enumerate() {
            if outcomes[i].is_some() {
                continue;
            }
            let outcome = JobOutcome {
                name: job.name.clone(),
                stage: job.stage,
                key: job.key.clone(),
                state: JobState::Skipped {
                    because: "the run was cancelled".into(),
                },
                seconds: 0.0,
                metrics: vec![],
                output: object(artifacts, &job.key),
            };
            on_event(RunEvent::Finished(outcome.clone()));
            outcomes[i] = Some(outcome);
        }
    }
    Ok(RunSummary {
        outcomes: outcomes.into_iter().flatten().collect(),
        cancelled,
    })
}
