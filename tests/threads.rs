//! The stages that say their output is the same on any thread count (`PlannedJob::
//! same_on_any_threads`: the runner gives them the cores no other job can use) do compute the
//! same: a small experiment run once with one thread a job, once with two (the pools' sizes
//! set from outside, which the runner passes on) and once with the threads the runner sizes and
//! grants as jobs end and start (no pool's size set), every such job's artifact the same to the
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

/// Runs `SMALL` into `dir` with every pool `threads` wide, or, with `None`, as the runner sizes
/// and grants them; the run's stdout.
fn run_with(dir: &Path, threads: Option<&str>) -> String {
    let exp = Experiment::write(dir, "threads", SMALL);
    let args = exp.run_args(&exp.db);
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_dyad"));
    for var in ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"] {
        match threads {
            Some(n) => cmd.env(var, n),
            None => cmd.env_remove(var),
        };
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
fn the_stages_that_may_take_every_core_compute_the_same_on_one_thread_two_and_those_granted() {
    let one = tempfile::tempdir().unwrap();
    let out1 = run_with(one.path(), Some("1"));
    for threads in [Some("2"), None] {
        let other = tempfile::tempdir().unwrap();
        let out2 = run_with(other.path(), threads);
        same_artifacts_and_table((one.path(), &out1), (other.path(), &out2), threads);
    }
}

/// The two runs' artifacts of the jobs that may take every core, and their tables, the same.
fn same_artifacts_and_table((one, out1): (&Path, &str), (two, out2): (&Path, &str), threads: Option<&str>) {
    let other = threads.unwrap_or("the runner's grants");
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
        let a = common::artifact_of(&one.join("artifacts"), out1, job);
        let b = common::artifact_of(&two.join("artifacts"), out2, job);
        assert_eq!(a.file_name(), b.file_name(), "{job}: the same key");
        let (a, b) = (contents(&a), contents(&b));
        assert!(!a.is_empty(), "{job}: an artifact with files");
        for ((name, x), (_, y)) in a.iter().zip(&b) {
            assert!(x == y, "{job}: {name} differs between one thread and {other}");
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
    assert_eq!(table(one), table(two), "one thread and {other}");
}
