//! `dyad sweep ID`: a sweep's combinations ranked, the best tested against each other; and the
//! runs of a `[sweep]` file, which `dyad queue` queues and `dyad run` runs one after another.
//! (A sweep is cancelled over HTTP: `POST /api/v1/sweeps/{id}/cancel`.)

use crate::queue::{work_sweep, WorkerOptions};
use crate::run::{build_info, ExecArgs, StoreArgs};
use crate::table::Format;
use dyad_runner::{Sweep, SweepMetric};
use dyad_store::{DbLocation, Store};
use std::path::Path;

#[derive(clap::Args)]
pub struct Args {
    /// A sweep's id, as `dyad queue` or `dyad run` printed it.
    sweep: i64,
    /// What ranks the combinations: its rMSE's mean over the leave-one-out folds.
    #[arg(long, default_value = "position")]
    by: SweepMetric,
    #[arg(long, value_enum, default_value = "md")]
    format: Format,
    /// Database of runs: a SQLite file (PATH or sqlite://PATH) or postgres://USER@HOST:PORT/DB.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: DbLocation,
}

/// Queues the sweep's runs; returns its id and its runs as `runs 4..9`.
pub fn queue(store: &Store, file: &Path, content: &str, sweep: &Sweep) -> anyhow::Result<(i64, String)> {
    let (id, runs) = dyad_runner::queue_sweep(store, file, content, sweep, &build_info(), &[])?;
    Ok((
        id,
        format!("{} runs, {}..{}", runs.len(), runs[0], runs[runs.len() - 1]),
    ))
}

pub fn run(
    file: &Path,
    content: &str,
    sweep: &Sweep,
    exec: &ExecArgs,
    store: &StoreArgs,
) -> anyhow::Result<()> {
    let db = Store::open_at(&store.db)?;
    let (id, runs) = queue(&db, file, content, sweep)?;
    println!(
        "sweep {id} of {}: {runs}, one after another (stages they share run once)",
        sweep.name
    );
    let opts = WorkerOptions {
        exec: exec.clone(),
        store: store.clone(),
        poll: std::time::Duration::from_secs(1),
        exit_when_empty: true,
    };
    let t = work_sweep(&db, id, &opts)?;
    let table = dyad_runner::sweep_table(&db, id, SweepMetric::Position)?;
    print!("\n{}", table.map(|t| t.markdown()).unwrap_or_default());
    let all_succeeded = t.failed + t.cancelled + t.taken_over == 0;
    anyhow::ensure!(all_succeeded, "sweep {id}: {t} (dyad status shows their jobs)");
    Ok(())
}

pub fn show(args: Args) -> anyhow::Result<()> {
    let db = args.db.display();
    let store = Store::open_existing(&args.db)?;
    let t = dyad_runner::sweep_table(&store, args.sweep, args.by)?;
    let t = t.ok_or_else(|| {
        anyhow::anyhow!(
            "sweep {} not found in {db}: `dyad queue` prints its id",
            args.sweep
        )
    })?;
    args.format.print([t.markdown(), t.csv(), t.json()]);
    Ok(())
}
