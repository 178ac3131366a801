//! A real `dyad serve` on port 0 for integration tests, driven over HTTP with the test token.

use super::http::{request, Reply};
use serde_json::Value;
use std::io::BufRead;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const TOKEN: &str = "integration-test-token-0123456789";

/// A running `dyad serve`; killed when dropped.
pub struct Server {
    child: Child,
    pub addr: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `dyad serve` on `dir/db.sqlite`, `dir/artifacts` and `dir/experiments`.
pub fn serve(dir: &Path, token: Option<&str>, extra: &[&str]) -> Server {
    serve_on(&dir.join("db.sqlite").to_string_lossy(), dir, token, extra)
}

/// `dyad serve --db DB` (a SQLite path or a PostgreSQL URL), artifacts and experiments in `dir`.
pub fn serve_on(db: &str, dir: &Path, token: Option<&str>, extra: &[&str]) -> Server {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dyad"));
    cmd.arg("serve")
        .args(["--addr", "127.0.0.1:0", "--poll-s", "0.5"])
        .args(["--db", db])
        .arg("--artifacts")
        .arg(dir.join("artifacts"))
        .arg("--experiments")
        .arg(dir.join("experiments"))
        .args(extra)
        .env_remove("DYAD_API_TOKEN")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if let Some(t) = token {
        cmd.env("DYAD_API_TOKEN", t);
    }
    let mut child = cmd.spawn().unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let addr = loop {
        let line = lines
            .next()
            .expect("dyad serve printed its address before exiting")
            .unwrap();
        if let Some(a) = line.split("listening on http://").nth(1) {
            break a.trim().to_string();
        }
    };
    // Keep reading the workers' output so they never block on a full pipe.
    std::thread::spawn(move || lines.for_each(drop));
    Server { child, addr }
}

impl Server {
    pub fn get(&self, path: &str) -> Reply {
        request(&self.addr, "GET", path, &[], b"")
    }

    pub fn write(&self, method: &str, path: &str, body: &Value) -> Reply {
        let auth = format!("Bearer {TOKEN}");
        request(
            &self.addr,
            method,
            path,
            &[("Authorization", &auth), ("Content-Type", "application/json")],
            body.to_string().as_bytes(),
        )
    }

    /// Polls the run until it is no longer queued or running.
    pub fn wait_for(&self, run: i64, limit: Duration) -> Value {
        let started = Instant::now();
        loop {
            let r = self.get(&format!("/api/v1/runs/{run}")).json();
            if !["queued", "running"].contains(&r["state"].as_str().unwrap()) {
                return r;
            }
            assert!(
                started.elapsed() < limit,
                "run {run} still {} after {limit:?}: {r}",
                r["state"]
            );
            std::thread::sleep(Duration::from_millis(300));
        }
    }
}
