use anyhow::Context;
use dyad_ingest::sync::SyncOptions;
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output folder of `dyad ingest` (with manifest.json).
    data_dir: PathBuf,
    /// Folder for one Parquet per session and sync_report.json.
    #[arg(long)]
    out: PathBuf,
    /// Grid rate, Hz.
    #[arg(long, default_value_t = 333.0)]
    rate_hz: f64,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The range `[sync] rate_hz` of an experiment is checked against too.
    let range = dyad_params::sync::SyncParams {
        rate_hz: args.rate_hz,
        ..Default::default()
    };
    if let Err(e) = range.check() {
        anyhow::bail!("--rate-hz {} is out of range: {}", e.value, e.fix);
    }
    let opts = SyncOptions {
        rate_hz: args.rate_hz,
        ..SyncOptions::default()
    };
    let quiet = args.quiet;
    let progress = move |done: usize, total: usize| {
        if !quiet {
            eprint!("\rsync: {done}/{total} sessions   ");
            let _ = std::io::stderr().flush();
        }
    };
    let report = dyad_ingest::sync::sync(&args.data_dir, &args.out, &opts, &progress)
        .with_context(|| format!("syncing {}", args.data_dir.display()))?;
    if quiet {
        return Ok(());
    }
    eprintln!();
    for s in &report.skipped {
        eprintln!("skipped {s}");
    }
    println!(
        "synced {} sessions onto a {} Hz grid into {}",
        report.sessions.len(),
        opts.rate_hz,
        args.out.display()
    );
    println!("  dyad session  episodes      rows  offset (s)  drift (ppm)  xcorr residual (ms)  gaps");
    for s in &report.sessions {
        println!(
            "  {:>4} {:>7}  {:>8}  {:>8}  {:>10.4}  {:>11.1}  {:>19}  {:>4}",
            s.dyad,
            s.session,
            s.episodes.len(),
            s.rows_kept,
            s.offset_s,
            s.drift_ppm,
            s.residual_lag_s
                .map_or("-".to_string(), |l| format!("{:.2}", l * 1e3)),
            s.gaps.len()
        );
    }
    let rows: u64 = report.sessions.iter().map(|s| s.rows_kept).sum();
    let episodes: usize = report.sessions.iter().map(|s| s.episodes.len()).sum();
    println!(
        "  total: {rows} rows in {episodes} episodes; report in {}",
        args.out.join(dyad_ingest::sync::REPORT).display()
    );
    Ok(())
}
