//! `dyad table RUN`: the Synthetic Therapist's rMSE table of a run, from the database.

use dyad_store::{DbLocation, Store};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    Md,
    Csv,
    Json,
}

#[derive(clap::Args)]
pub struct Args {
    /// A run id, or `latest` (the newest run that has the table).
    run: String,
    #[arg(long, value_enum, default_value = "md")]
    format: Format,
    /// The closed-loop trials instead (the experiment's [closedloop]): per patient and
    /// controller, gait against the human therapist's trial, torque, stability, guard events.
    #[arg(long)]
    closed_loop: bool,
    /// Database of runs: a SQLite file (PATH or sqlite://PATH) or postgres://USER@HOST:PORT/DB.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: DbLocation,
}

pub fn table_of(store: &Store, run: i64) -> anyhow::Result<Option<dyad_runner::StTable>> {
    Ok(dyad_runner::run_table(store, run)?.and_then(|t| t.table))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        !args.db.is_missing_file(),
        "no database at {}: run an experiment first (dyad run experiments/quick.toml)",
        args.db.display()
    );
    let store = Store::open_at(&args.db)?;
    let runs = store.runs()?;
    if args.closed_loop {
        return closed_loop(&store, &runs, &args);
    }
    let (id, table) = if args.run == "latest" {
        let mut found = None;
        for r in runs.iter().rev() {
            if let Some(t) = table_of(&store, r.id)? {
                found = Some((r.id, t));
                break;
            }
        }
        found.ok_or_else(|| {
            anyhow::anyhow!(
                "no run in {} has an rMSE table: add [windows] and [lstm] to the experiment",
                args.db.display()
            )
        })?
    } else {
        let id: i64 = args
            .run
            .parse()
            .map_err(|_| anyhow::anyhow!("RUN must be a run id or `latest`, not {:?}", args.run))?;
        anyhow::ensure!(
            runs.iter().any(|r| r.id == id),
            "run {id} not found in {} (dyad status lists the runs)",
            args.db.display()
        );
        let t = table_of(&store, id)?
            .ok_or_else(|| anyhow::anyhow!("run {id} has no rMSE table (no lstm fold finished)"))?;
        (id, t)
    };
    match args.format {
        Format::Md => {
            println!("Synthetic Therapist rMSE of run {id} (test windows, whole target windows)\n");
            print!("{}", table.markdown());
        }
        Format::Csv => print!("{}", table.csv()),
        Format::Json => println!("{}", table.json()),
    }
    Ok(())
}

/// `dyad table RUN --closed-loop`.
fn closed_loop(store: &Store, runs: &[dyad_store::RunRow], args: &Args) -> anyhow::Result<()> {
    let id = match args.run.as_str() {
        "latest" => runs.iter().rev().find_map(|r| {
            matches!(dyad_runner::run_closed_loop(store, r.id), Ok(Some(Some(_)))).then_some(r.id)
        }),
        run => Some(
            run.parse()
                .map_err(|_| anyhow::anyhow!("RUN must be a run id or `latest`, not {run:?}"))?,
        ),
    }
    .ok_or_else(|| {
        anyhow::anyhow!(
            "no run in {} has closed-loop trials: add [closedloop] to the experiment",
            args.db.display()
        )
    })?;
    let table = dyad_runner::run_closed_loop(store, id)?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "run {id} not found in {} (dyad status lists the runs)",
                args.db.display()
            )
        })?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "run {id} has no closed-loop trials (the experiment needs [closedloop], after [lstm])"
            )
        })?;
    match args.format {
        Format::Md => print!("{}", table.markdown()),
        Format::Csv => print!("{}", table.csv()),
        Format::Json => println!("{}", table.json()),
    }
    Ok(())
}
