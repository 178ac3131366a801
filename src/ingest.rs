use anyhow::Context;
use dyad_ingest::{IngestOptions, IngestProgress};
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Folder with raw logs (CORC CSV and/or ROS 2 MCAP).
    raw_dir: PathBuf,
    /// Folder for the Parquet streams and manifest.json (new, empty, or an earlier ingest).
    #[arg(long)]
    out: PathBuf,
    /// Ingest the good files even if some fail; failures are listed in the manifest.
    #[arg(long)]
    keep_going: bool,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let quiet = args.quiet;
    let progress = move |p: IngestProgress| {
        if !quiet {
            let name = p
                .file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            eprint!("\ringest: {}/{} files ({name})          ", p.done, p.total);
            let _ = std::io::stderr().flush();
        }
    };
    let opts = IngestOptions {
        keep_going: args.keep_going,
    };
    let started = std::time::Instant::now();
    let manifest = dyad_ingest::ingest(&args.raw_dir, &args.out, &opts, &progress)
        .with_context(|| format!("ingesting {}", args.raw_dir.display()))?;
    if !quiet {
        eprintln!();
    }
    for f in &manifest.failures {
        eprintln!("skipped {}: {}", f.source.display(), f.error);
    }
    if quiet {
        return Ok(());
    }
    let rows: u64 = manifest.streams.iter().map(|s| s.stats.rows_kept).sum();
    let dups: u64 = manifest.streams.iter().map(|s| s.stats.duplicates_dropped).sum();
    println!(
        "ingested {} streams ({} rows kept, {} duplicate rows dropped) in {:.1} s into {}",
        manifest.streams.len(),
        rows,
        dups,
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    if !manifest.failures.is_empty() {
        println!(
            "  {} file(s) failed, listed in manifest.json",
            manifest.failures.len()
        );
    }
    Ok(())
}
