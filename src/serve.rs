//! `dyad serve`: the HTTP API (dyad-api) on one address and the queue workers beside it, so a
//! run queued over HTTP runs without another process.

use crate::queue::{poll_duration, work, WorkerOptions};
use crate::run::{build_info, ExecArgs, StoreArgs};
use anyhow::Context;
use dyad_api::{ApiConfig, RunViews, TableCache};
use dyad_runner::Doorbell;
use dyad_store::Store;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    store: StoreArgs,
    #[command(flatten)]
    exec: ExecArgs,
    /// Address to listen on; port 0 picks a free port (the address is printed). Beyond
    /// loopback, reads need the token too.
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// Queue workers in this process (0: the API only, workers run elsewhere).
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// Folder of named experiments (`{"experiment": "quick"}` in POST /api/v1/runs).
    #[arg(long, default_value = "experiments")]
    experiments: PathBuf,
    /// A folder under which experiments submitted over HTTP may name raw data
    /// (`[dataset] raw`); give it once per folder. Without one, HTTP runs may use only
    /// `[dataset.simulate]` or data already in the artifact store.
    #[arg(long = "data-root", value_name = "FOLDER")]
    data_roots: Vec<PathBuf>,
    /// TOML file with a `[tokens]` table (name = "token"); DYAD_API_TOKEN adds one more.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seconds between the workers' looks at the queue (runs queued over HTTP start at once).
    #[arg(long, default_value_t = 2.0)]
    poll_s: f64,
    /// Largest request body accepted, in KiB.
    #[arg(long, default_value_t = 1024)]
    max_body_kib: usize,
    /// rMSE tables of finished runs kept in memory, and as many MLflow run views (0: read
    /// every table and view from the database).
    #[arg(long, default_value_t = 4096)]
    table_cache: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.workers <= 16,
        "--workers {} is out of range: use 0..=16",
        args.workers
    );
    anyhow::ensure!(
        (1..=64 * 1024).contains(&args.max_body_kib),
        "--max-body-kib {} is out of range: use 1..=65536",
        args.max_body_kib
    );
    let tokens = dyad_api::tokens_from(args.config.as_deref(), std::env::var("DYAD_API_TOKEN").ok())
        .map_err(anyhow::Error::msg)?;
    let data_roots = args
        .data_roots
        .iter()
        .map(|r| dyad_api::data_root(r).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let opts = WorkerOptions {
        poll: poll_duration(args.poll_s)?,
        exec: args.exec,
        store: args.store,
        exit_when_empty: false,
    };
    let store = Store::open_at(&opts.store.db)?;
    let bell = Arc::new(Doorbell::default());
    for i in 0..args.workers {
        let (opts, bell) = (opts.clone(), bell.clone());
        std::thread::Builder::new()
            .name(format!("worker-{i}"))
            .spawn(move || loop {
                // A worker whose store failed (disk full, database locked too long) starts over
                // rather than leaving the server without workers.
                let result = Store::open_at(&opts.store.db)
                    .map_err(anyhow::Error::from)
                    .and_then(|store| work(&store, &opts, &bell));
                if let Err(e) = result {
                    eprintln!("worker {i}: {e:#}; starting again in 5 s");
                }
                std::thread::sleep(Duration::from_secs(5));
            })
            .context("starting a worker thread")?;
    }
    let loopback = args.addr.ip().is_loopback();
    let no_token = tokens.is_empty();
    let config = ApiConfig {
        store,
        artifacts: opts.store.artifacts.clone(),
        experiments: args.experiments,
        data_roots,
        build: build_info(),
        tokens,
        reads_need_token: !loopback,
        max_body_bytes: args.max_body_kib * 1024,
        verifier: Arc::new(dyad_api::DyadBinary {
            exe: std::env::current_exe().context("locating the dyad binary for golden checks")?,
        }),
        on_queued: Arc::new(move || bell.ring()),
        table_cache: TableCache::new(args.table_cache),
        run_views: RunViews::new(args.table_cache),
    };
    let db = opts.store.db.display().to_string();
    let raw_data = if config.data_roots.is_empty() {
        "HTTP runs read raw data from no folder (no --data-root)".to_string()
    } else {
        let roots: Vec<String> = config
            .data_roots
            .iter()
            .map(|r| r.display().to_string())
            .collect();
        format!("HTTP runs read raw data only under {}", roots.join(", "))
    };
    dyad_api::serve(config, args.addr, |bound| {
        // Tests and scripts read this line to find the port.
        println!("dyad serve: listening on http://{bound}");
        let _ = std::io::stdout().flush();
        eprintln!(
            "database {db}, {} queue worker(s); {raw_data}; {}{}",
            args.workers,
            if no_token {
                "no API token configured, so writes are refused (set DYAD_API_TOKEN)"
            } else {
                "writes need the bearer token"
            },
            if loopback {
                ""
            } else {
                "; not loopback, so reads need the token too"
            }
        );
    })?;
    Ok(())
}
