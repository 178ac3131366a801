//! The Slurm executor on a real one-node cluster (`scripts/slurm-cluster start`; CI starts one):
//! `experiments/quick.toml`'s stages on three dyads, run with `--executor slurm`, give the very
//! numbers of the local executor, and a runner killed while its Slurm jobs run, then started
//! again, neither loses nor resubmits work.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../runner/tests/support/cluster.rs"]
mod cluster;
use cluster::cluster_is_up;

/// Dyads of the experiment: the all-dyads model and this many leave-one-out folds.
const DYADS: usize = 3;

/// `experiments/quick.toml` with every stage and parameter as shipped, on three one-minute
/// sessions instead of eight of two minutes: the executors' equality and the restart do not
/// depend on the data's size (the LSTM array still has more tasks than the cluster has CPUs,
/// so some are queued when the runner is killed), and the whole suite shares two cores with
/// this test. The full quick experiment, run twice, took 10 minutes of CI's 58 on 2026-12-21
/// and 15 minutes in a local run of the suite; this takes 1.7 minutes alone (AMD EPYC, 2 cores).
fn small_quick(dir: &Path) -> PathBuf {
    let quick = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml");
    let mut exp: toml::Table = std::fs::read_to_string(quick).unwrap().parse().unwrap();
    exp.insert("name".into(), "slurm_small".into());
    let sim = exp["dataset"]["simulate"].as_table().unwrap().clone();
    let mut sim = sim;
    sim.insert("dyads".into(), (DYADS as i64).into());
    sim.insert("minutes".into(), 1.0.into());
    exp.get_mut("dataset")
        .unwrap()
        .as_table_mut()
        .unwrap()
        .insert("simulate".into(), sim.into());
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("slurm_small.toml");
    std::fs::write(&path, toml::to_string(&exp).unwrap()).unwrap();
    path
}

/// `dyad run` of [`small_quick`] with one thread per job, so both executors compute with
/// the same thread count whatever the machine's cores.
fn run_cmd(dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dyad"));
    cmd.arg("run")
        .arg(small_quick(dir))
        .arg("--artifacts")
        .arg(dir.join("artifacts"))
        .arg("--db")
        .arg(dir.join("db.sqlite"))
        .args(extra);
    for var in ["OMP_NUM_THREADS", "MKL_NUM_THREADS", "RAYON_NUM_THREADS"] {
        cmd.env(var, "1");
    }
    cmd
}

fn table_csv(dir: &Path) -> String {
    let db = dir.join("db.sqlite");
    let o = dyad(&["table", "latest", "--format", "csv", "--db", db.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    stdout(&o)
}

/// Waits until an LSTM task has finished, then SIGKILLs the runner; returns what it printed.
fn kill_once_an_lstm_task_ended(mut cmd: Command, artifacts: &Path) -> String {
    let log = artifacts.join("slurm/submissions.log");
    let out_file = artifacts.parent().unwrap().join("first-runner.out");
    std::fs::create_dir_all(artifacts.parent().unwrap()).unwrap();
    let mut child = cmd
        .stdout(std::fs::File::create(&out_file).unwrap())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(900);
    loop {
        assert!(Instant::now() < deadline, "no LSTM task ended in 15 minutes");
        if let Some(status) = child.try_wait().unwrap() {
            panic!(
                "the runner ended ({status}) before it could be killed:\n{}",
                std::fs::read_to_string(&out_file).unwrap()
            );
        }
        let lstm_keys: Vec<String> = std::fs::read_to_string(&log)
            .unwrap_or_default()
            .lines()
            .filter(|l| l.split_whitespace().nth(1) == Some("lstm"))
            .flat_map(|l| {
                l.split_whitespace()
                    .nth(3)
                    .unwrap_or("")
                    .split(',')
                    .map(String::from)
                    .collect::<Vec<_>>()
            })
            .collect();
        let ended = lstm_keys.iter().any(|k| {
            artifacts
                .join("staging")
                .join(format!("{k}.slurm/exit_code"))
                .exists()
                || artifacts.join("objects").join(k).is_dir()
        });
        if ended {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    std::fs::read_to_string(&out_file).unwrap()
}

#[test]
fn quick_on_slurm_equals_local_and_survives_a_runner_restart() {
    if !cluster_is_up() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (local, slurm) = (tmp.path().join("local"), tmp.path().join("slurm"));

    let o = run_cmd(&local, &["--jobs", "2"]).output().unwrap();
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));

    let artifacts = slurm.join("artifacts");
    let first = kill_once_an_lstm_task_ended(run_cmd(&slurm, &["--executor", "slurm"]), &artifacts);
    let o = run_cmd(&slurm, &["--executor", "slurm"]).output().unwrap();
    let second = stdout(&o);
    assert!(
        o.status.success(),
        "first runner:\n{first}\nsecond:\n{second}{}",
        stderr(&o)
    );
    assert!(second.contains("resuming an interrupted run"), "{second}");

    // Every job went to Slurm exactly once: the restarted runner took over the tasks still
    // queued or running and committed those that had finished, submitting none again.
    let log = std::fs::read_to_string(artifacts.join("slurm/submissions.log")).unwrap();
    let mut keys: Vec<&str> = log
        .lines()
        .flat_map(|l| l.split_whitespace().nth(3).unwrap().split(','))
        .collect();
    let submitted = keys.len();
    keys.sort();
    keys.dedup();
    assert_eq!(keys.len(), submitted, "a job was submitted twice:\n{log}");
    let lstm_tasks: usize = log
        .lines()
        .filter(|l| l.split_whitespace().nth(1) == Some("lstm"))
        .map(|l| l.split_whitespace().nth(2).unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(
        lstm_tasks,
        DYADS + 2,
        "the all-dyads model, its identity twin and the {DYADS} folds go out as one array:\n{log}"
    );
    assert_eq!(log.lines().filter(|l| l.contains(" lstm ")).count(), 1, "{log}");
    // Nothing left behind: every staging folder was committed or removed.
    let left: Vec<_> = std::fs::read_dir(artifacts.join("staging"))
        .unwrap()
        .flatten()
        .collect();
    assert!(left.is_empty(), "{left:?}");

    let (a, b) = (table_csv(&local), table_csv(&slurm));
    assert!(a.lines().count() > DYADS + 2, "{a}");
    // quick.toml's per-patient rows (issue 21): each span and method, and the known patients.
    for model in [
        "calibrated_0s_none",
        "calibrated_10s_offset",
        "calibrated_30s_affine",
        "identity_offset",
        "lstm,identity",
    ] {
        assert!(
            a.lines().any(|l| l.starts_with(&format!("{model},"))),
            "{model} not in {a}"
        );
    }
    assert_eq!(a, b, "local and Slurm tables differ");
}

/// Issue 25: a sweep on Slurm is its runs on Slurm, each as it would run alone: the shared
/// stages go out once (the later run finds them in the cache) and each run's LSTM folds go out
/// as one array.
#[test]
fn a_sweep_on_slurm_sends_each_runs_folds_as_one_array() {
    if !cluster_is_up() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let sweep = "name = \"slurm_sweep\"\n[dataset.simulate]\ndyads = 3\nsessions = 1\nminutes = 1.0\n\
                 [ingest]\n[sync]\n[windows]\nshift = 40\n[lstm]\nepochs = 1\n\
                 [sweep]\n\"lstm.learning_rate\" = [1e-3, 1e-2]\n";
    let exp = Experiment::write(tmp.path(), "slurm_sweep", sweep);
    let mut args = exp.run_args(&exp.db);
    args.extend(["--executor", "slurm"].map(String::from));
    let o = dyad(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}{}", stdout(&o), stderr(&o));
    assert!(
        stdout(&o).contains("sweep 1 of slurm_sweep: 2 runs"),
        "{}",
        stdout(&o)
    );
    let log = std::fs::read_to_string(exp.artifacts.join("slurm/submissions.log")).unwrap();
    let stages: Vec<(&str, usize)> = log
        .lines()
        .map(|l| {
            let mut w = l.split_whitespace().skip(1);
            (w.next().unwrap(), w.next().unwrap().parse().unwrap())
        })
        .collect();
    let lstm: Vec<usize> = stages
        .iter()
        .filter(|(s, _)| *s == "lstm")
        .map(|(_, n)| *n)
        .collect();
    assert_eq!(
        lstm,
        [DYADS + 1, DYADS + 1],
        "one array per run: all dyads and each fold:\n{log}"
    );
    for shared in ["simulate", "ingest", "sync", "windows"] {
        let sent = stages.iter().filter(|(s, _)| *s == shared).count();
        assert_eq!(sent, 1, "{shared} went out once for both runs:\n{log}");
    }
}
