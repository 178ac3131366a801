use dyad_store::Store;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A run id (default: list all runs).
    run: Option<i64>,
    /// SQLite database of runs.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.db.exists(),
        "no database at {}: run an experiment first (dyad run FILE.toml)",
        args.db.display()
    );
    let store = Store::open(&args.db)?;
    match args.run {
        None => {
            println!(
                "{:>5}  {:<12} {:<10} {:<25} {:>7}",
                "run", "experiment", "state", "created", "resumes"
            );
            for r in store.runs()? {
                println!(
                    "{:>5}  {:<12} {:<10} {:<25} {:>7}",
                    r.id, r.experiment, r.state, r.created_at, r.resumes
                );
            }
        }
        Some(run) => {
            let jobs = store.jobs(run)?;
            anyhow::ensure!(!jobs.is_empty(), "run {run} not found in {}", args.db.display());
            println!(
                "{:<10} {:<10} {:>8} {:>9}  cache key",
                "job", "state", "attempts", "seconds"
            );
            for j in jobs {
                let secs = j.seconds.map_or("-".to_string(), |s| format!("{s:.1}"));
                println!(
                    "{:<10} {:<10} {:>8} {:>9}  {}",
                    j.name,
                    j.state,
                    j.attempts,
                    secs,
                    &j.cache_key[..12]
                );
            }
            println!("{} metric rows", store.metrics(run)?.len());
        }
    }
    Ok(())
}
