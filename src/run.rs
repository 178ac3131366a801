use anyhow::Context;
use dyad_runner::{Experiment, JobState, Recorder, RunEvent, RunOptions};
use dyad_store::{Provenance, Store};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Experiment file, e.g. experiments/quick.toml.
    experiment: PathBuf,
    /// Jobs run at the same time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Content-addressed artifact store (shared by runs: equal jobs are computed once).
    #[arg(long, default_value = ".dyad/artifacts")]
    artifacts: PathBuf,
    /// SQLite database of runs, jobs and metrics.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: PathBuf,
}

fn provenance(args: &Args, experiment: &Experiment) -> Provenance {
    let git_commit = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    let host = std::fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let details = serde_json::json!({
        "experiment_file": args.experiment.display().to_string(),
        "seed": experiment.dataset.simulate.as_ref().map(|s| s.seed),
        "raw_dataset": experiment.dataset.raw.as_ref().map(|r| r.display().to_string()),
    });
    Provenance {
        git_commit,
        host,
        details: details.to_string(),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=64).contains(&args.jobs),
        "--jobs {} is out of range: use 1..=64",
        args.jobs
    );
    let experiment = Experiment::load(&args.experiment)?;
    let content = std::fs::read_to_string(&args.experiment)?;
    let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
    let store = Store::open(&args.db)?;
    let recorder = Recorder::start(
        &store,
        &experiment.name,
        &content,
        &plan,
        &provenance(&args, &experiment),
    )?;
    let exe = std::env::current_exe().context("locating the dyad binary for job processes")?;
    let opts = RunOptions {
        jobs: args.jobs,
        artifacts: args.artifacts.clone(),
        exe,
    };
    println!(
        "run {} of {}: {} jobs{}, artifacts in {}, database {}",
        recorder.run,
        experiment.name,
        plan.len(),
        if recorder.resumed {
            " (resuming an interrupted run)"
        } else {
            ""
        },
        args.artifacts.display(),
        args.db.display()
    );
    let mut record_error = None;
    let mut on_event = |e: RunEvent| {
        if let Err(err) = recorder.event(&e) {
            record_error.get_or_insert(err);
        }
        match e {
            RunEvent::Started { name, index, total } => eprintln!("  [{index}/{total}] {name}: running"),
            RunEvent::Finished(o) => {
                let what = match &o.state {
                    JobState::Cached => "cached".to_string(),
                    JobState::Executed => format!("done in {:.1} s", o.seconds),
                    JobState::Failed { exit, .. } => format!("FAILED ({exit})"),
                    JobState::Skipped { because } => format!("skipped: {because}"),
                };
                println!("  {:<10} {}  {what}", o.name, o.key.short());
            }
        }
    };
    let summary = dyad_runner::run_plan(&plan, &opts, &mut on_event)?;
    if let Some(err) = record_error {
        return Err(err).context("recording the run");
    }
    recorder.finish(summary.succeeded())?;
    println!(
        "{} jobs: {} executed, {} cached, {} failed or skipped",
        summary.outcomes.len(),
        summary.executed(),
        summary.cached(),
        summary.outcomes.len() - summary.executed() - summary.cached()
    );
    for o in &summary.outcomes {
        if let JobState::Failed { exit, stderr_tail } = &o.state {
            eprintln!(
                "job {} failed ({exit}); last lines of its stderr:\n{stderr_tail}",
                o.name
            );
        }
    }
    if let Some(sync) = summary
        .outcomes
        .iter()
        .find(|o| o.name == "sync" && o.output.is_dir())
    {
        println!("synced data: {}", sync.output.display());
    }
    anyhow::ensure!(summary.succeeded(), "run {} did not complete", experiment.name);
    Ok(())
}
