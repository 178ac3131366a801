//! The Slurm executor on a real one-node cluster (`scripts/slurm-cluster start`; CI starts one):
//! `experiments/quick.toml` run with `--executor slurm` gives the very numbers of the local
//! executor, and a runner killed while its Slurm jobs run, then started again, neither loses
//! nor resubmits work.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[path = "../runner/tests/support/cluster.rs"]
mod cluster;
use cluster::cluster_is_up;

fn quick() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml")
}

/// `dyad run experiments/quick.toml` with one thread per job, so both executors compute with
/// the same thread count whatever the machine's cores.
fn run_cmd(dir: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dyad"));
    cmd.arg("run")
        .arg(quick())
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
    assert_eq!(lstm_tasks, 9, "the 9 LSTM folds go out as one array:\n{log}");
    assert_eq!(log.lines().filter(|l| l.contains(" lstm ")).count(), 1, "{log}");
    // Nothing left behind: every staging folder was committed or removed.
    let left: Vec<_> = std::fs::read_dir(artifacts.join("staging"))
        .unwrap()
        .flatten()
        .collect();
    assert!(left.is_empty(), "{left:?}");

    let (a, b) = (table_csv(&local), table_csv(&slurm));
    assert!(a.lines().count() > 10, "{a}");
    assert_eq!(a, b, "local and Slurm tables differ");
}
