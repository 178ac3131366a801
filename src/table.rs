//! `dyad table RUN`: the Synthetic Therapist's rMSE table of a run, from the database.

use dyad_store::Store;
use std::path::PathBuf;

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
    /// SQLite database of runs.
    #[arg(long, default_value = ".dyad/dyad.sqlite")]
    db: PathBuf,
}

pub fn table_of(store: &Store, run: i64) -> anyhow::Result<Option<dyad_runner::StTable>> {
    let rows = store.metrics(run)?;
    Ok(dyad_runner::st_table(
        rows.iter().map(|m| (m.key.as_str(), m.value, m.labels.as_str())),
    ))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.db.exists(),
        "no database at {}: run an experiment first (dyad run experiments/quick.toml)",
        args.db.display()
    );
    let store = Store::open(&args.db)?;
    let runs = store.runs()?;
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
