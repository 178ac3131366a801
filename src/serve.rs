//! `dyad serve`: the HTTP API (dyad-api) on one address and the queue workers beside it, so a
//! run queued over HTTP runs without another process.

use crate::queue::{poll_duration, work, Doorbell, WorkerOptions};
use crate::run::{build_info, ExecArgs, StoreArgs};
use anyhow::Context;
use dyad_api::{ApiConfig, RunViews, TableCache, Tokens};
use dyad_store::Store;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    #[serde(default)]
    tokens: BTreeMap<String, String>,
}

/// A shorter token is guessable; the check names the fix.
const MIN_TOKEN_CHARS: usize = 16;

/// The tokens of the config file and the `DYAD_API_TOKEN` value, if any.
fn tokens(config: Option<&Path>, env_token: Option<String>) -> anyhow::Result<Tokens> {
    let mut entries = Vec::new();
    if let Some(path) = config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let file: ConfigFile =
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        entries.extend(
            file.tokens
                .into_iter()
                .map(|(name, token)| (format!("{} [tokens] {name}", path.display()), name, token)),
        );
    }
    if let Some(token) = env_token {
        entries.push(("DYAD_API_TOKEN".into(), "DYAD_API_TOKEN".into(), token));
    }
    entries
        .into_iter()
        .map(|(source, name, token)| {
            let token = token.trim().to_string();
            anyhow::ensure!(
                token.chars().count() >= MIN_TOKEN_CHARS,
                "{source}: the token has {} characters; use {MIN_TOKEN_CHARS} or more (e.g. `openssl rand -hex 32`)",
                token.chars().count()
            );
            Ok((name, token))
        })
        .collect::<anyhow::Result<Vec<_>>>()
        .map(Tokens::new)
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
    let tokens = tokens(args.config.as_deref(), std::env::var("DYAD_API_TOKEN").ok())?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_come_from_the_config_file_and_the_environment() {
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("api.toml");
        std::fs::write(&config, "[tokens]\nalice = \"0123456789abcdef-alice\"\n").unwrap();
        let t = tokens(Some(&config), Some("0123456789abcdef-env".into())).unwrap();
        assert_eq!(t.name_of("0123456789abcdef-alice"), Some("alice"));
        assert_eq!(t.name_of("0123456789abcdef-env"), Some("DYAD_API_TOKEN"));
        assert_eq!(t.name_of("0123456789abcdef"), None);
        assert!(tokens(None, None).unwrap().is_empty());
        let short = tokens(None, Some("secret".into())).unwrap_err().to_string();
        assert!(
            short.contains("DYAD_API_TOKEN") && short.contains("16 or more"),
            "{short}"
        );
        std::fs::write(&config, "[tokens]\nbob = \"short\"\n").unwrap();
        let named = tokens(Some(&config), None).unwrap_err().to_string();
        assert!(named.contains("api.toml [tokens] bob"), "{named}");
        std::fs::write(&config, "tokenz = {}\n").unwrap();
        let typo = format!("{:#}", tokens(Some(&config), None).unwrap_err());
        assert!(typo.contains("tokenz"), "{typo}");
    }
}
