//! Helpers for integration tests that run the real `dyad` binary.
#![allow(dead_code)]

pub mod campaign;
pub mod http;
pub mod server;
pub mod webdriver;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The authors' TorchScript models and their golden outputs (`../shared/models/authors`).
pub fn authors() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/models/authors")
}

pub fn dyad(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dyad"))
        .args(args)
        .output()
        .expect("dyad binary runs")
}

/// Runs `dyad simulate --out OUT --quiet` with extra arguments given as one string.
pub fn simulate(out: &Path, extra: &str) -> Output {
    let mut args = vec!["simulate", "--out", out.to_str().unwrap(), "--quiet"];
    args.extend(extra.split_whitespace());
    dyad(&args)
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The project virtualenv's Python (made by `scripts/setup`), which holds the independent
/// Python peers (pandas, mcap, mcap-ros2-support, ...).
pub fn venv_python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup first",
        python.display()
    );
    python
}

/// Runs a Python peer script from tests/python with arguments; panics with its output on failure.
pub fn python_check(script: &str, args: &[&Path]) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = Command::new(venv_python())
        .arg(&path)
        .args(args)
        .output()
        .expect("python runs");
    let text = format!("{}{}", stdout(&out), stderr(&out));
    assert!(out.status.success(), "{script} failed:\n{text}");
    text
}

/// An experiment file written into a test's folder, with the artifact store and database it
/// runs against there.
pub struct Experiment {
    pub file: PathBuf,
    pub artifacts: PathBuf,
    pub db: PathBuf,
}

impl Experiment {
    /// Writes `toml` as `dir/NAME.toml`; artifacts in `dir/artifacts`, database `dir/db.sqlite`.
    pub fn write(dir: &Path, name: &str, toml: &str) -> Experiment {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, toml).unwrap();
        Experiment {
            file,
            artifacts: dir.join("artifacts"),
            db: dir.join("db.sqlite"),
        }
    }

    /// The arguments of `dyad run FILE --artifacts A --db DB`.
    pub fn run_args(&self, db: &Path) -> Vec<String> {
        [
            "run",
            self.file.to_str().unwrap(),
            "--artifacts",
            self.artifacts.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec()
    }

    /// `dyad run` into this experiment's database.
    pub fn run(&self) -> Output {
        self.run_into(&self.db)
    }

    /// `dyad run` with the same artifacts into another database.
    pub fn run_into(&self, db: &Path) -> Output {
        let args = self.run_args(db);
        dyad(&args.iter().map(String::as_str).collect::<Vec<_>>())
    }

    /// `dyad run` that must succeed; its stdout.
    pub fn run_ok(&self) -> String {
        let o = self.run();
        let out = stdout(&o);
        assert!(o.status.success(), "{out}{}", stderr(&o));
        out
    }
}

/// Sorted (name, bytes) of every file in a folder.
pub fn folder_contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

/// The artifact folder of `job` from a run's per-job lines (`  segment    fc7be531bd34  done`).
#[allow(dead_code)]
pub fn artifact_of(art: &Path, run_stdout: &str, job: &str) -> PathBuf {
    let short = run_stdout
        .lines()
        .find_map(|l| {
            let mut w = l.split_whitespace();
            (w.next() == Some(job)).then(|| w.next()).flatten()
        })
        .unwrap_or_else(|| panic!("no line for {job}: {run_stdout}"));
    std::fs::read_dir(art.join("objects"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with(short))
        .unwrap()
}

/// From a sweep's table (`dyad sweep ID --format json`): stage `name`'s (executed, cached) jobs.
pub fn sweep_stage(table: &serde_json::Value, name: &str) -> (i64, i64) {
    let s = table["stages"]
        .as_array()
        .expect("the table lists its stages")
        .iter()
        .find(|s| s["stage"] == name)
        .unwrap_or_else(|| panic!("no stage {name}: {table}"));
    (s["executed"].as_i64().unwrap(), s["cached"].as_i64().unwrap())
}
