//! Running a plan: each job is a process (`<exe> job SPEC.json`, a child of the runner or a
//! Slurm task) writing into a staging folder of the artifact store, renamed to `objects/<key>`
//! only when the job succeeded, so a crash never leaves a complete-looking artifact. A job whose
//! key is already an object is a cache hit. A failed job keeps its stderr tail; the jobs that
//! need it are skipped. This file is the runner's public face: it picks the executor and
//! writes each job's spec (the contract with `dyad job`); the loop is `run_loop.rs`, the
//! executors `local.rs` and `slurm_exec.rs` behind `backend.rs`.

use crate::artifacts::{object, scratch};
use crate::backend::{Backend, Msg};
use crate::executor::Executor;
use crate::local::LocalJobs;
use crate::plan::{ContentHash, PlannedJob, Stage};
use crate::run_loop::{drive, Run};
use crate::slurm_exec::SlurmJobs;
use crate::spec::{JobSpec, Metric, Progress};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{mpsc, Arc};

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

impl RunError {
    /// For `map_err` on an I/O call in the artifact store.
    pub(crate) fn store(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
        move |source| RunError::Store {
            path: path.to_path_buf(),
            source,
        }
    }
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

impl RunOptions {
    /// Threads for each of `jobs` jobs running at once: this machine's cores shared out.
    pub fn threads_for(jobs: usize) -> usize {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .div_ceil(jobs.max(1))
            .max(1)
    }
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

/// Runs `plan` (jobs in dependency order) and reports every state change to `on_event`.
pub fn run_plan(
    plan: &[PlannedJob],
    opts: &RunOptions,
    on_event: &mut dyn FnMut(RunEvent),
) -> Result<RunSummary, RunError> {
    // Slurm tasks run elsewhere and outlive this process: they get absolute paths.
    let absolute = matches!(opts.executor, Executor::Slurm(_));
    let artifacts = crate::artifacts::open(&opts.artifacts, absolute)?;
    // Held here for the whole run, so the loop never sees the channel close.
    let (tx, rx) = mpsc::channel::<Msg>();
    let mut backend = executor_for(opts, &artifacts, &tx)?;
    let run = Run::new(plan, &artifacts, opts.cancel.as_deref(), on_event);
    drive(run, backend.as_mut(), &rx)
}

/// The running side of the configured executor.
fn executor_for(
    opts: &RunOptions,
    artifacts: &Path,
    tx: &mpsc::Sender<Msg>,
) -> Result<Box<dyn Backend>, RunError> {
    Ok(match &opts.executor {
        Executor::Local => Box::new(LocalJobs::new(opts, artifacts, tx.clone())),
        Executor::Slurm(config) => {
            Box::new(SlurmJobs::new(config.clone(), artifacts, &opts.exe, tx.clone())?)
        }
    })
}

/// The job's spec in a fresh staging folder: inputs are the objects of its dependencies.
pub(crate) fn write_spec(
    plan: &[PlannedJob],
    i: usize,
    artifacts: &Path,
    staging: &Path,
) -> Result<PathBuf, RunError> {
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
        scratch: Some(scratch(artifacts, &job.key)),
    };
    let _ = std::fs::remove_dir_all(staging);
    std::fs::create_dir_all(staging).map_err(RunError::store(staging))?;
    let spec_path = staging.join("job.json");
    let text = serde_json::to_vec_pretty(&spec).expect("spec serialises");
    std::fs::write(&spec_path, text).map_err(RunError::store(staging))?;
    Ok(spec_path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job_slot::test_job as job;

    #[test]
    fn a_spec_reads_its_dependencies_objects_and_writes_into_staging() {
        let dir = tempfile::tempdir().unwrap();
        let mut plan = vec![job("a", &[]), job("b", &[0])];
        plan[1].raw_input = Some(("/data/raw".into(), ContentHash::of(b"raw")));
        let staging = dir.path().join("staging/b.1");
        std::fs::create_dir_all(staging.join("out")).unwrap();
        let path = write_spec(&plan, 1, dir.path(), &staging).unwrap();
        let spec: JobSpec = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(spec.inputs["in0"], object(dir.path(), &plan[0].key));
        assert_eq!(spec.inputs["raw"], PathBuf::from("/data/raw"));
        assert_eq!(spec.output, staging.join("out"));
        assert_eq!(spec.scratch, Some(scratch(dir.path(), &plan[1].key)));
        assert!(
            !staging.join("out").exists(),
            "an earlier attempt's output is gone"
        );
    }
}
