//! `dyad status [RUN]`: the runs (state, duration, executed/cached/failed jobs), or one run's
//! jobs, from the database.

use dyad_store::{DbLocation, Store};

#[derive(clap::Args)]
pub struct Args {
    /// A run id (default: list all runs).
    run: Option<i64>,
    /// Database of runs: a SQLite file (PATH or sqlite://PATH) or postgres://USER@HOST:PORT/DB.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: DbLocation,
}

fn secs(s: Option<f64>) -> String {
    s.map_or("-".to_string(), |s| format!("{s:.1}"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let store = Store::open_existing(&args.db)?;
    let runs = store.runs()?;
    match args.run {
        None => {
            println!(
                "{:>5}  {:<12} {:<10} {:<25} {:>8} {:>8} {:>6} {:>6} {:>7}",
                "run", "experiment", "state", "created", "seconds", "executed", "cached", "failed", "resumes"
            );
            for r in runs {
                println!(
                    "{:>5}  {:<12} {:<10} {:<25} {:>8} {:>8} {:>6} {:>6} {:>7}",
                    r.id,
                    r.experiment,
                    r.state,
                    r.created_at,
                    secs(r.seconds),
                    r.jobs_executed,
                    r.jobs_cached,
                    r.jobs_failed,
                    r.resumes
                );
            }
        }
        Some(run) => {
            let Some(r) = runs.iter().find(|r| r.id == run) else {
                anyhow::bail!(
                    "run {run} not found in {}: `dyad status --db {}` lists the runs",
                    args.db.display(),
                    args.db.display()
                );
            };
            println!(
                "run {run} of {}: {}, created {}, git {}",
                r.experiment,
                r.state,
                r.created_at,
                &r.git_commit[..r.git_commit.len().min(12)]
            );
            println!(
                "{:<10} {:<10} {:>8} {:>9}  cache key",
                "job", "state", "attempts", "seconds"
            );
            for j in store.jobs(run)? {
                println!(
                    "{:<10} {:<10} {:>8} {:>9}  {}",
                    j.name,
                    j.state,
                    j.attempts,
                    secs(j.seconds),
                    &j.cache_key[..12]
                );
                if let Some(tail) = j.stderr_tail.as_deref().filter(|_| j.state == "failed") {
                    for line in tail.lines() {
                        println!("    | {line}");
                    }
                }
            }
            println!("{} metric rows", store.metrics(run)?.len());
            let artifacts = store.run_artifacts(run)?;
            println!(
                "{} artifacts, {:.1} MB",
                artifacts.len(),
                artifacts.iter().map(|a| a.bytes).sum::<i64>() as f64 / 1e6
            );
            let provenance: serde_json::Value =
                serde_json::from_str(&store.provenance(run)?.unwrap_or_default()).unwrap_or_default();
            if let Some(files) = provenance["dataset"]["files"].as_object() {
                println!(
                    "dataset: {} raw files, manifest sha256 {}",
                    files.len(),
                    provenance["dataset"]["manifest_sha256"].as_str().unwrap_or("?")
                );
            }
        }
    }
    Ok(())
}
