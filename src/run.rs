//! `dyad run`: plan an experiment, record it in the store, run its jobs, print the summary.
//! The pieces are shared with `dyad worker`, which runs queued experiments the same way.

use crate::progress::View;
use anyhow::Context;
use dyad_runner::{
    BuildInfo, Executor, ExecutorKind, Experiment, JobState, PlannedJob, Recorder, RunOptions, RunSummary,
};
use dyad_store::{DbLocation, Provenance, Store};
use std::path::{Path, PathBuf};

/// Where runs are recorded and artifacts kept, shared by `run`, `queue` and `worker`.
#[derive(clap::Args, Clone)]
pub struct StoreArgs {
    /// Content-addressed artifact store (shared by runs: equal jobs are computed once).
    #[arg(long, default_value = ".dyad/artifacts")]
    pub artifacts: PathBuf,
    /// Database of runs, jobs and metrics: a SQLite file (PATH or sqlite://PATH) or a
    /// PostgreSQL server (postgres://USER@HOST:PORT/DB).
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    pub db: DbLocation,
}

/// How jobs are executed, shared by `run` and `worker`.
#[derive(clap::Args, Clone)]
pub struct ExecArgs {
    /// Jobs run at the same time.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Address-space limit per job process in MiB; a job that needs more fails as out of memory
    /// instead of pushing the machine into swap (default: no limit).
    #[arg(long)]
    pub job_memory_mb: Option<u64>,
    /// Where jobs run: `local` child processes, or `slurm` batch jobs (overrides the experiment
    /// file's `[executor] kind`; resources per stage are in `[executor.slurm]`).
    #[arg(long)]
    pub executor: Option<ExecutorKind>,
    /// Slurm partition for every job (overrides `[executor.slurm] partition`).
    #[arg(long)]
    pub partition: Option<String>,
    /// Tasks of one Slurm array running at once (overrides `[executor.slurm] array_throttle`).
    #[arg(long)]
    pub array_throttle: Option<u32>,
}

impl ExecArgs {
    /// The experiment's executor with this command line's overrides.
    pub fn executor(&self, experiment: &Experiment) -> anyhow::Result<Executor> {
        let e = experiment
            .executor
            .overridden(self.executor, self.partition.as_deref(), self.array_throttle);
        e.map_err(anyhow::Error::msg)
    }
}

#[derive(clap::Args)]
pub struct Args {
    /// Experiment file, e.g. experiments/quick.toml.
    experiment: PathBuf,
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    store: StoreArgs,
    /// Most runs the file's `[sweep]` may make; a larger sweep is refused with its count.
    #[arg(long, default_value_t = dyad_runner::SWEEP_MAX_RUNS)]
    max_sweep_runs: usize,
}

pub fn build_info() -> BuildInfo {
    BuildInfo {
        git_commit: env!("DYAD_GIT_COMMIT").to_string(),
        dyad_version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

pub fn provenance(experiment_file: &Path, experiment: &Experiment, content: &str) -> Provenance {
    dyad_runner::provenance(experiment_file, experiment, content, &build_info(), &[])
}

/// Runs the plan of a run this process owns, records every event, marks the run finished and
/// prints the summary. Errors only when the runner itself cannot go on; failed jobs are in the
/// summary.
pub fn execute(
    store: &Store,
    recorder: &Recorder,
    experiment: &Experiment,
    plan: &[PlannedJob],
    exec: &ExecArgs,
    store_args: &StoreArgs,
) -> anyhow::Result<RunSummary> {
    anyhow::ensure!(
        (1..=64).contains(&exec.jobs),
        "--jobs {} is out of range: use 1..=64",
        exec.jobs
    );
    let executor = exec.executor(experiment)?;
    let where_ = match &executor {
        Executor::Local => String::new(),
        Executor::Slurm(_) => ", on Slurm".to_string(),
    };
    let experiment = experiment.name.as_str();
    let opts = RunOptions {
        executor,
        cancel: None,
        jobs: exec.jobs,
        artifacts: store_args.artifacts.clone(),
        exe: std::env::current_exe().context("locating the dyad binary for job processes")?,
        memory_limit_mb: exec.job_memory_mb,
        threads_per_job: RunOptions::threads_for(exec.jobs),
    };
    println!(
        "run {} of {}: {} jobs{where_}{}, artifacts in {}, database {}",
        recorder.run,
        experiment,
        plan.len(),
        if recorder.resumed {
            " (resuming an interrupted run)"
        } else {
            ""
        },
        store_args.artifacts.display(),
        store_args.db.display()
    );
    let mut view = View::new(plan.len());
    let mut record_error = None;
    let mut on_event = |e: dyad_runner::RunEvent| {
        if let Err(err) = recorder.event(&e) {
            record_error.get_or_insert(err);
        }
        view.event(&e);
    };
    let summary = dyad_runner::run_plan_watched(store, recorder.run, plan, opts, &mut on_event)?;
    view.finish();
    if let Some(err) = record_error {
        return Err(err).context("recording the run");
    }
    if summary.cancelled {
        store.finish_run(recorder.run, "cancelled")?;
        println!(
            "run {} of {experiment} was cancelled: its running jobs were stopped",
            recorder.run
        );
        return Ok(summary);
    }
    recorder.finish(summary.succeeded())?;
    print_summary(store, recorder.run, &summary)?;
    Ok(summary)
}

fn print_summary(store: &Store, run: i64, summary: &RunSummary) -> anyhow::Result<()> {
    let cached: Vec<&str> = summary
        .outcomes
        .iter()
        .filter(|o| o.state == JobState::Cached)
        .map(|o| o.name.as_str())
        .collect();
    println!(
        "run {run}: {} jobs, {} executed, {} cached{}, {} failed or skipped",
        summary.outcomes.len(),
        summary.executed(),
        summary.cached(),
        if cached.is_empty() {
            String::new()
        } else {
            format!(" ({})", cached.join(", "))
        },
        summary.outcomes.len() - summary.executed() - summary.cached()
    );
    for o in &summary.outcomes {
        match &o.state {
            JobState::Failed { exit, stderr_tail } => {
                eprintln!(
                    "job {} failed: {exit}; last lines of its stderr:\n{stderr_tail}",
                    o.name
                )
            }
            JobState::Skipped { because } => eprintln!("job {} skipped: {because}", o.name),
            _ => {}
        }
    }
    let metrics = store.metrics(run)?.len();
    let bytes: i64 = store.run_artifacts(run)?.iter().map(|a| a.bytes).sum();
    println!(
        "recorded {metrics} metric rows and {:.1} MB of artifacts (dyad status {run})",
        bytes as f64 / 1e6
    );
    let artifact = |name: &str| {
        summary
            .outcomes
            .iter()
            .find(|o| o.name == name && o.output.is_dir())
            .map(|o| o.output.clone())
    };
    if let Some(plots) = artifact("forcefield") {
        println!("force-field plots: {}", plots.display());
    }
    if let Some(table) = dyad_runner::run_table(store, run)?.and_then(|t| t.table) {
        println!("\nSynthetic Therapist rMSE (test windows; `dyad table {run}`)\n");
        print!("{}", table.markdown());
    }
    if let Some(bundle) = artifact("package") {
        println!("\nrobot bundle: {}", bundle.display());
    } else if let Some(sync) = artifact("sync") {
        println!("synced data: {}", sync.display());
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some((content, sweep)) = dyad_runner::sweep_in(&args.experiment, args.max_sweep_runs)? {
        return crate::sweep::run(&args.experiment, &content, &sweep, &args.exec, &args.store);
    }
    let experiment = Experiment::load(&args.experiment)?;
    let content = std::fs::read_to_string(&args.experiment)
        .with_context(|| format!("reading {}", args.experiment.display()))?;
    let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
    let store = Store::open_at(&args.store.db)?;
    let recorder = Recorder::start(
        &store,
        &experiment.name,
        &content,
        &plan,
        &provenance(&args.experiment, &experiment, &content),
    )?;
    let summary = execute(&store, &recorder, &experiment, &plan, &args.exec, &args.store)?;
    anyhow::ensure!(
        !summary.cancelled,
        "run {} of {} was cancelled",
        recorder.run,
        experiment.name
    );
    anyhow::ensure!(
        summary.succeeded(),
        "run {} of {} did not complete",
        recorder.run,
        experiment.name
    );
    Ok(())
}
