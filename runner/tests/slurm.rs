//! The Slurm executor against a real one-node cluster (`scripts/slurm-cluster start`; CI starts
//! one), with fake jobs that crash on purpose: ready jobs of a stage go out as one array, a
//! failed attempt is submitted again per the stage's `retries`, a time limit is a failure that
//! says so, and cancelling a run scancels its tasks.

use dyad_runner::{run_plan, Executor, JobState, RunEvent, RunOptions, RunSummary, SlurmConfig};
use std::collections::BTreeMap;
use std::process::Command;

mod common;

use common::job;

#[path = "support/cluster.rs"]
mod cluster;
use cluster::cluster_is_up;

/// Entry point of the fake job processes.
#[test]
fn job_process() {
    common::job_process();
}

fn slurm(config: &str) -> Executor {
    Executor::Slurm(toml::from_str::<SlurmConfig>(config).unwrap())
}

fn options(dir: &std::path::Path, executor: Executor) -> RunOptions {
    RunOptions {
        executor,
        ..common::options(dir)
    }
}

fn states(summary: &RunSummary) -> BTreeMap<String, JobState> {
    summary
        .outcomes
        .iter()
        .map(|o| (o.name.clone(), o.state.clone()))
        .collect()
}

/// Tasks submitted per line of the submissions log: (stage, task count).
fn submissions(opts: &RunOptions) -> Vec<(String, usize)> {
    std::fs::read_to_string(opts.artifacts.join("slurm/submissions.log"))
        .unwrap()
        .lines()
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            (w[1].to_string(), w[2].parse().unwrap())
        })
        .collect()
}

#[test]
fn one_array_per_stage_and_failed_attempts_go_again() {
    if !cluster_is_up() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let plan = vec![
        job("a", "none", vec![]),
        job("b", "none", vec![]),
        job("flaky", "fail_once", vec![]),
        job("errors", "exit", vec![]),
        job("after_a", "none", vec![("in".into(), 0)]),
    ];
    let opts = options(tmp.path(), slurm("poll_ms = 200\n[stage.sync]\nretries = 1\n"));
    let mut retried = Vec::new();
    let mut live_metrics = 0;
    let summary = run_plan(&plan, &opts, &mut |e| match e {
        RunEvent::Retrying { name, attempt, exit } => retried.push((name, attempt, exit)),
        RunEvent::Metric { .. } => live_metrics += 1,
        _ => {}
    })
    .unwrap();
    let s = states(&summary);
    for name in ["a", "b", "flaky", "after_a"] {
        assert_eq!(s[name], JobState::Executed, "{name}: {s:?}");
    }
    match &s["errors"] {
        JobState::Failed { exit, stderr_tail } => {
            assert_eq!(exit, "exit code 3");
            assert!(stderr_tail.contains("input folder is empty"), "{stderr_tail}");
        }
        other => panic!("errors: {other:?}"),
    }
    retried.sort();
    assert_eq!(retried.len(), 2, "{retried:?}");
    assert_eq!((retried[0].0.as_str(), retried[0].1), ("errors", 2));
    assert_eq!(
        (retried[1].0.as_str(), retried[1].1, retried[1].2.as_str()),
        ("flaky", 2, "exit code 4")
    );
    let flaky = summary.outcomes.iter().find(|o| o.name == "flaky").unwrap();
    assert_eq!(flaky.metrics.len(), 1, "metrics of the attempt that succeeded");
    assert!(
        live_metrics >= 4,
        "metrics arrive while tasks run: {live_metrics}"
    );
    // The four ready jobs as one array; then the retries and the dependant.
    let subs = submissions(&opts);
    assert_eq!(subs[0], ("sync".to_string(), 4), "{subs:?}");
    assert_eq!(subs.iter().map(|(_, n)| n).sum::<usize>(), 4 + 2 + 1, "{subs:?}");
    let staging: Vec<_> = std::fs::read_dir(opts.artifacts.join("staging"))
        .unwrap()
        .collect();
    assert!(staging.is_empty(), "{staging:?}");
}

#[test]
fn a_time_limit_is_a_failure_that_says_so() {
    if !cluster_is_up() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let plan = vec![job("long", "sleep_long", vec![])];
    let opts = options(tmp.path(), slurm("time_limit_min = 1\npoll_ms = 500\n"));
    let summary = run_plan(&plan, &opts, &mut |_| {}).unwrap();
    match &states(&summary)["long"] {
        JobState::Failed { exit, .. } => {
            assert!(exit.contains("time limit") && exit.contains("TIMEOUT"), "{exit}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn cancelling_a_run_scancels_its_tasks() {
    if !cluster_is_up() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let plan = vec![
        job("long", "sleep_long", vec![]),
        job("after_long", "none", vec![("in".into(), 0)]),
    ];
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let mut opts = options(tmp.path(), slurm("poll_ms = 200\n"));
    opts.cancel = Some(cancel.clone());
    let started = std::time::Instant::now();
    let summary = run_plan(&plan, &opts, &mut |e| {
        if matches!(e, RunEvent::Started { .. }) {
            cancel.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    })
    .unwrap();
    assert!(summary.cancelled);
    assert!(started.elapsed().as_secs() < 60, "{:?}", started.elapsed());
    let s = states(&summary);
    assert!(
        matches!(&s["long"], JobState::Failed { exit, .. } if exit.contains("cancelled")),
        "{s:?}"
    );
    assert!(matches!(&s["after_long"], JobState::Skipped { .. }), "{s:?}");
    // Slurm no longer runs it.
    let log = std::fs::read_to_string(opts.artifacts.join("slurm/submissions.log")).unwrap();
    let array = log.split_whitespace().next().unwrap();
    let q = Command::new("squeue").args(["-h", "-j", array]).output().unwrap();
    assert!(String::from_utf8_lossy(&q.stdout).trim().is_empty());
}
