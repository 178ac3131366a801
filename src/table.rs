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
    let [what, fix, missing] = dyad_runner::missing_table(args.closed_loop);
    let rendered = |id: i64| dyad_runner::rendered_table(&store, id, args.closed_loop);
    let [md, csv, json] = if args.run == "latest" {
        let mut found = None;
        for r in runs.iter().rev() {
            found = rendered(r.id)?;
            if found.is_some() {
                break;
            }
        }
        found.ok_or_else(|| anyhow::anyhow!("no run in {} has {what}: {fix}", args.db.display()))?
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
        rendered(id)?.ok_or_else(|| anyhow::anyhow!("run {id} {missing}"))?
    };
    match args.format {
        Format::Md => print!("{md}"),
        Format::Csv => print!("{csv}"),
        Format::Json => println!("{json}"),
    }
    Ok(())
}
