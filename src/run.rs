//! `dyad run`: plan an experiment, record it in the store, run its jobs, print the summary.
//! The pieces are shared with `dyad worker`, which runs queued experiments the same way.

use crate::progress::View;
use anyhow::Context;
use dyad_runner::{Experiment, JobState, PlannedJob, Recorder, RunOptions, RunSummary};
use dyad_store::{Provenance, Store};
use std::path::{Path, PathBuf};

/// Where runs are recorded and artifacts kept, shared by `run`, `queue` and `worker`.
#[derive(clap::Args, Clone)]
pub struct StoreArgs {
    /// Content-addressed artifact store (shared by runs: equal jobs are computed once).
    #[arg(long, default_value = ".dyad/artifacts")]
    pub artifacts: PathBuf,
    /// SQLite database of runs, jobs and metrics.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    pub db: PathBuf,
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
}

#[derive(clap::Args)]
pub struct Args {
    /// Experiment file, e.g. experiments/quick.toml.
    experiment: PathBuf,
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    store: StoreArgs,
}

pub fn provenance(experiment_file: &Path, experiment: &Experiment) -> Provenance {
    let git_commit = env!("DYAD_GIT_COMMIT").to_string();
    let host = std::fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let file = std::fs::canonicalize(experiment_file).unwrap_or_else(|_| experiment_file.into());
    let details = serde_json::json!({
        "experiment_file": file.display().to_string(),
        "seed": experiment.dataset.simulate.as_ref().map(|s| s.seed),
        "raw_dataset": experiment.dataset.raw.as_ref().map(|r| r.display().to_string()),
        "dyad_version": env!("CARGO_PKG_VERSION"),
    });
    Provenance {
        git_commit,
        host,
        details: details.to_string(),
    }
}

/// Runs the plan of a run this process owns, records every event, marks the run finished and
/// prints the summary. Errors only when the runner itself cannot go on; failed jobs are in the
/// summary.
pub fn execute(
    store: &Store,
    recorder: &Recorder,
    experiment: &str,
    plan: &[PlannedJob],
    exec: &ExecArgs,
    store_args: &StoreArgs,
) -> anyhow::Result<RunSummary> {
    anyhow::ensure!(
        (1..=64).contains(&exec.jobs),
        "--jobs {} is out of range: use 1..=64",
        exec.jobs
    );
    let opts = RunOptions {
        jobs: exec.jobs,
        artifacts: store_args.artifacts.clone(),
        exe: std::env::current_exe().context("locating the dyad binary for job processes")?,
        memory_limit_mb: exec.job_memory_mb,
        threads_per_job: std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .div_ceil(exec.jobs)
            .max(1),
    };
    println!(
        "run {} of {}: {} jobs{}, artifacts in {}, database {}",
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
    let summary = dyad_runner::run_plan(plan, &opts, &mut on_event)?;
    view.finish();
    if let Some(err) = record_error {
        return Err(err).context("recording the run");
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
    if let Some(table) = crate::table::table_of(store, run)? {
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
    let experiment = Experiment::load(&args.experiment)?;
    let content = std::fs::read_to_string(&args.experiment)
        .with_context(|| format!("reading {}", args.experiment.display()))?;
    let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
    let store = Store::open(&args.store.db)?;
    let recorder = Recorder::start(
        &store,
        &experiment.name,
        &content,
        &plan,
        &provenance(&args.experiment, &experiment),
    )?;
    let summary = execute(
        &store,
        &recorder,
        &experiment.name,
        &plan,
        &args.exec,
        &args.store,
    )?;
    anyhow::ensure!(
        summary.succeeded(),
        "run {} of {} did not complete",
        recorder.run,
        experiment.name
    );
    Ok(())
}
