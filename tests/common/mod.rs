//! Helpers for integration tests that run the real `dyad` binary.
#![allow(dead_code)]

pub mod http;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
