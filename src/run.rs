use anyhow::Context;
use dyad_runner::{Experiment, JobState, RunEvent, RunOptions};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Experiment file, e.g. experiments/quick.toml.
    experiment: PathBuf,
    /// Jobs run at the same time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Content-addressed artifact store (shared by runs: equal jobs are computed once).
    #[arg(long, default_value = "target/dyad-artifacts")]
    artifacts: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=64).contains(&args.jobs),
        "--jobs {} is out of range: use 1..=64",
        args.jobs
    );
    let experiment = Experiment::load(&args.experiment)?;
    let plan = dyad_runner::plan(&experiment).context("planning the experiment")?;
    let exe = std::env::current_exe().context("locating the dyad binary for job processes")?;
    let opts = RunOptions {
        jobs: args.jobs,
        artifacts: args.artifacts.clone(),
        exe,
    };
    println!(
        "run {}: {} jobs, artifacts in {}",
        experiment.name,
        plan.len(),
        args.artifacts.display()
    );
    let mut on_event = |e: RunEvent| match e {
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
    };
    let summary = dyad_runner::run_plan(&plan, &opts, &mut on_event)?;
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
