//! The stages that say their output is the same on any thread count (`PlannedJob::
//! same_on_any_threads`: the runner gives them the cores no other job can use) do compute the
//! same: a small experiment run once with one thread a job and once with two (the pools' sizes
//! set from outside, which the runner passes on), every such job's artifact the same to the
//! byte but for its timings. (Not ingest: in the test build its Parquet files
//! come out encoded differently on two threads.)

mod common;

use common::{dyad, stderr, stdout, Experiment};
use serde_json::Value;
use std::path::Path;

/// Three dyads of a minute, native folds of one epoch, the calibrate stage on 10 s spans.
const SMALL: &str = r#"name = "threads"
[dataset.simulate]
dyads = 3
sessions = 1
minutes = 1.0
seed = 3
[ingest]
[sync]
[windows]
window = 50
shift = 20
target_offset = -24
[lstm]
epochs = 1
batch_size = 64
learning_rate = 0.003
normalise = true
engine = "native"
[calibrate]
seconds = [0, 10]
methods = ["offset", "heads"]
"#;

/// Runs `SMALL` into `dir` with every pool `threads` wide; the run's stdout.
fn run_with(dir: &Path, threads: &str) -> String {
    let exp = Experiment::write(dir, "threads", SMALL);
    let args = exp.run_args(&exp.db);
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_dyad"));
    for var in ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"] {
        cmd.env(var, threads);
    }
    let out = cmd.args(&args).output().unwrap();
    assert!(out.status.success(), "{}{}", stdout(&out), stderr(&out));
    stdout(&out)
}

/// Every file of an artifact but the ones that hold timings, by name; a JSON file without its
/// timings (every `seconds` field: the folds' training time, per epoch and in all).
fn contents(object: &Path) -> Vec<(String, Vec<u8>)> {
    common::folder_contents(object)
        .into_iter()
        .filter(|(name, _)| name != "complete.json" && name != "metrics.jsonl")
        .map(|(name, bytes)| {
            if !name.ends_with(".json") {
                return (name, bytes);
            }
            let mut doc: Value = serde_json::from_slice(&bytes).unwrap();
            without_seconds(&mut doc);
            (name, serde_json::to_vec(&doc).unwrap())
        })
        .collect()
}

fn without_seconds(v: &mut Value) {
    match v {
        Value::Object(o) => {
            o.remove("seconds");
            o.values_mut().for_each(without_seconds);
        }
        Value::Array(a) => a.iter_mut().for_each(without_seconds),
        _ => {}
    }
}

#[test]
fn the_stages_that_may_take_every_core_compute_the_same_on_one_thread_and_two() {
    let (one, two) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (out1, out2) = (run_with(one.path(), "1"), run_with(two.path(), "2"));
    let jobs = [
        "simulate",
        "sync",
        "windows",
        "lstm_all",
        "lstm_PT1",
        "lstm_PT2",
        "lstm_PT3",
        "calibrate",
        "evaluate",
    ];
    for job in jobs {
        let a = common::artifact_of(&one.path().join("artifacts"), &out1, job);
        let b = common::artifact_of(&two.path().join("artifacts"), &out2, job);
        assert_eq!(a.file_name(), b.file_name(), "{job}: the same key");
        let (a, b) = (contents(&a), contents(&b));
        assert!(!a.is_empty(), "{job}: an artifact with files");
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            assert!(x == y, "{job}: {name} differs between one thread and two");
        }
        assert_eq!(a.len(), b.len(), "{job}: the same files");
    }
    // And the table the lab reads.
    let table = |dir: &Path| {
        stdout(&dyad(&[
            "table",
            "1",
            "--db",
            dir.join("db.sqlite").to_str().unwrap(),
        ]))
    };
    assert_eq!(table(one.path()), table(two.path()));
}
