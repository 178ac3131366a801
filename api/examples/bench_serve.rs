//! The API alone, for `scripts/bench-api` without building the whole `dyad` binary (libtorch,
//! polars): `dyad serve --workers 0` is this router over the same store, so its numbers are
//! the API's. Takes the arguments the bench script gives `dyad serve`:
//!
//! `bench_serve serve --addr ADDR --workers 0 --db DB --artifacts DIR [--table-cache N]`
//!
//! `DYAD=target/debug/examples/bench_serve scripts/bench-api` (after
//! `cargo build -p dyad-api --example bench_serve`). No token, so every write is refused; no
//! bundle tools, so a promotion fails its golden check.

use dyad_api::{ApiConfig, BundleTools, RunViews, TableCache, Tokens};
use dyad_runner::BuildInfo;
use dyad_store::{GoldenCheck, Store};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

struct NoTools;

impl BundleTools for NoTools {
    fn verify(&self, _: &Path) -> Result<GoldenCheck, String> {
        Err("bench_serve has no libtorch".into())
    }
    fn package(&self, _: &Path, _: &Path) -> Result<(), String> {
        Err("bench_serve has no libtorch".into())
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut addr, mut db, mut artifacts, mut cache) = (
        "127.0.0.1:8080".to_string(),
        PathBuf::from(".dyad/dyad.sqlite"),
        PathBuf::from(".dyad/artifacts"),
        4096,
    );
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "serve" => {}
            "--addr" => addr = value(),
            "--db" => db = value().into(),
            "--artifacts" => artifacts = value().into(),
            "--table-cache" => cache = value().parse().expect("--table-cache N"),
            "--workers" => assert_eq!(value(), "0", "bench_serve runs no workers"),
            other => panic!("bench_serve: unknown argument {other}"),
        }
    }
    let config = ApiConfig {
        store: Store::open(&db).expect("opening the database"),
        artifacts,
        experiments: "experiments".into(),
        data_roots: vec![],
        build: BuildInfo {
            git_commit: "bench".into(),
            dyad_version: env!("CARGO_PKG_VERSION").into(),
        },
        tokens: Tokens::default(),
        reads_need_token: false,
        max_body_bytes: 1024 * 1024,
        verifier: Arc::new(NoTools),
        on_queued: Arc::new(|| {}),
        table_cache: TableCache::new(cache),
        run_views: RunViews::new(cache),
    };
    dyad_api::serve(config, addr.parse().expect("--addr HOST:PORT"), |bound| {
        println!("dyad serve: listening on http://{bound}");
        let _ = std::io::stdout().flush();
    })
    .expect("serving");
}
