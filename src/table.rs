//! `dyad table RUN`: the Synthetic Therapist's rMSE table of a run, from the database.

use dyad_store::{DbLocation, Store};

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Format {
    Md,
    Csv,
    Json,
}

impl Format {
    /// The one of `[markdown, csv, json]` asked for, on stdout.
    pub fn print(self, [md, csv, json]: [String; 3]) {
        match self {
            Format::Md => print!("{md}"),
            Format::Csv => print!("{csv}"),
            Format::Json => println!("{json}"),
        }
    }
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let store = Store::open_existing(&args.db)?;
    let runs = store.runs()?;
    let [what, fix, missing] = dyad_runner::missing_table(args.closed_loop);
    let rendered = |id: i64| dyad_runner::rendered_table(&store, id, args.closed_loop);
    let [md, csv, json] = if args.run == "latest" {
        let newest = runs.iter().rev().find_map(|r| rendered(r.id).transpose());
        newest
            .transpose()?
            .ok_or_else(|| anyhow::anyhow!("no run in {} has {what}: {fix}", args.db.display()))?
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
    args.format.print([md, csv, json]);
    Ok(())
}
