//! Running a plan: each job is a child process (`<exe> job SPEC.json`) writing into a staging
//! folder of the artifact store, renamed to `objects/<key>` only when the job succeeded, so a
//! crash never leaves a complete-looking artifact. A job whose key is already an object is a
//! cache hit. A failed job keeps its stderr tail; the jobs that need it are skipped.

use crate::child::{self, Line};
use crate::plan::{ContentHash, PlannedJob, Stage};
use crate::spec::{JobSpec, Metric, Progress};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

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
    Finished(JobOutcome),
}

#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub outcomes: Vec<JobOutcome>,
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
        self.count(|s| matches!(s, JobState::Failed { .. } | JobState::Skipped { .. })) == 0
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

enum Msg {
    Line(usize, Line),
    Done {
        index: usize,
        ended: child::Ended,
        staging: PathBuf,
        started: Instant,
    },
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
    remove_dead_staging(&opts.artifacts.join("staging"));
    let mut outcomes: Vec<Option<JobOutcome>> = vec![None; plan.len()];
    let mut started = vec![false; plan.len()];
    let mut running = 0usize;
    let (tx, rx) = mpsc::channel::<Msg>();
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
                let obj = object(&opts.artifacts, &job.key);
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
        // Start ready jobs.
        for (i, job) in plan.iter().enumerate() {
            if running >= opts.jobs.max(1) {
                break;
            }
            let ready = !started[i]
                && outcomes[i].is_none()
                && job.deps.iter().all(|(_, d)| {
                    matches!(
                        outcomes[*d].as_ref().map(|o| &o.state),
                        Some(JobState::Cached | JobState::Executed)
                    )
                });
            if !ready {
                continue;
            }
            let staging =
                opts.artifacts
                    .join("staging")
                    .join(format!("{}.{}", job.key.0, std::process::id()));
            let _ = std::fs::remove_dir_all(&staging);
            let mut inputs = BTreeMap::new();
            for (name, d) in &job.deps {
                inputs.insert(name.clone(), object(&opts.artifacts, &plan[*d].key));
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
                scratch: Some(opts.artifacts.join("scratch").join(&job.key.0)),
            };
            std::fs::create_dir_all(&staging).map_err(store_err(&staging))?;
            let spec_path = staging.join("job.json");
            std::fs::write(
                &spec_path,
                serde_json::to_vec_pretty(&spec).expect("spec serialises"),
            )
            .map_err(store_err(&spec_path))?;
            let started_at = Instant::now();
            let progress_tx = tx.clone();
            let wait = child::spawn(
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
            on_event(RunEvent::Started {
                name: job.name.clone(),
                index: i + 1,
                total: plan.len(),
            });
            started[i] = true;
            running += 1;
            let tx = tx.clone();
            std::thread::spawn(move || {
                let ended = wait();
                let _ = tx.send(Msg::Done {
                    index: i,
                    ended,
                    staging,
                    started: started_at,
                });
            });
        }
        if running == 0 {
            break;
        }
        let (index, ended, staging, started_at) = match rx.recv().expect("a running job reports back") {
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
        let job = &plan[index];
        let obj = object(&opts.artifacts, &job.key);
        let seconds = started_at.elapsed().as_secs_f64();
        let state = match ended.status {
            Ok(status) if status.success() => {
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
            Ok(status) => JobState::Failed {
                exit: child::describe_exit(&status, &ended.stderr_tail),
                stderr_tail: ended.stderr_tail,
            },
            Err(e) => JobState::Failed {
                exit: "waiting for the job process failed".into(),
                stderr_tail: e.to_string(),
            },
        };
        let _ = std::fs::remove_dir_all(&staging);
        if state == JobState::Executed {
            let _ = std::fs::remove_dir_all(opts.artifacts.join("scratch").join(&job.key.0));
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
    Ok(RunSummary {
        outcomes: outcomes.into_iter().flatten().collect(),
    })
}
