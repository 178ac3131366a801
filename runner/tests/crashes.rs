//! Jobs that crash in every way a process can — a Rust panic, SIGKILL, running out of memory,
//! a plain error exit — are failed jobs with their stderr tail, their dependants are skipped,
//! and the runner and the independent jobs carry on.
//!
//! The job processes are this test binary itself, started through a wrapper script that runs
//! only `job_process` with the spec in the environment, so each crash is a real one.

use dyad_runner::{run_plan, JobState, RunEvent, RunOptions};

mod common;

use common::{fake_dyad, job};

/// Entry point of the fake job processes.
#[test]
fn job_process() {
    common::job_process();
}

/// Cancelling while a job runs kills it at once, starts nothing else, and reports the run as
/// cancelled with the unstarted jobs skipped.
#[test]
fn a_cancelled_run_kills_its_jobs_and_skips_the_rest() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = vec![
        job("slow", "sleep", vec![]),
        job("after_slow", "none", vec![("in".into(), 0)]),
    ];
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let opts = RunOptions {
        cancel: Some(cancel.clone()),
        ..common::options(tmp.path())
    };
    let started = std::time::Instant::now();
    let summary = run_plan(&plan, &opts, &mut |e| {
        if matches!(e, RunEvent::Started { .. }) {
            cancel.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    })
    .unwrap();
    assert!(started.elapsed().as_secs() < 20, "the sleeping job was killed");
    assert!(summary.cancelled && !summary.succeeded());
    match &summary.outcomes.iter().find(|o| o.name == "slow").unwrap().state {
        JobState::Failed { exit, .. } => assert!(exit.contains("cancelled"), "{exit}"),
        other => panic!("slow: {other:?}"),
    }
    let after = &summary
        .outcomes
        .iter()
        .find(|o| o.name == "after_slow")
        .unwrap()
        .state;
    assert!(matches!(after, JobState::Skipped { .. }), "{after:?}");
    assert_eq!(
        std::fs::read_dir(opts.artifacts.join("staging")).unwrap().count(),
        0
    );
}

#[test]
fn crashing_jobs_fail_alone_and_their_dependants_are_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let wrapper = fake_dyad(tmp.path());
    let plan = vec![
        job("panics", "panic", vec![]),
        job("after_panic", "none", vec![("in".into(), 0)]),
        job("killed", "sigkill", vec![]),
        job("hog", "oom", vec![]),
        job("errors", "exit", vec![]),
        job("fine", "none", vec![]),
    ];
    let opts = RunOptions {
        jobs: 2,
        exe: wrapper,
        memory_limit_mb: Some(512),
        ..common::options(tmp.path())
    };
    let mut live_metrics = 0;
    let summary = run_plan(&plan, &opts, &mut |e| {
        if matches!(e, RunEvent::Metric { .. }) {
            live_metrics += 1;
        }
    })
    .expect("the runner survives crashing jobs");
    let state = |name: &str| {
        summary
            .outcomes
            .iter()
            .find(|o| o.name == name)
            .unwrap_or_else(|| panic!("no outcome for {name}"))
            .state
            .clone()
    };
    let failed = |name: &str| match state(name) {
        JobState::Failed { exit, stderr_tail } => (exit, stderr_tail),
        other => panic!("{name}: expected failed, got {other:?}"),
    };
    let (exit, tail) = failed("panics");
    assert!(exit.contains("panicked"), "{exit}");
    assert!(tail.contains("stride table has no rows for dyad 3"), "{tail}");
    assert!(
        matches!(state("after_panic"), JobState::Skipped { ref because } if because.contains("panics")),
        "{:?}",
        state("after_panic")
    );
    let (exit, _) = failed("killed");
    assert!(exit.contains("SIGKILL"), "{exit}");
    let (exit, tail) = failed("hog");
    assert!(exit.starts_with("out of memory"), "{exit}\n{tail}");
    let (exit, tail) = failed("errors");
    assert_eq!(exit, "exit code 3");
    assert!(tail.contains("input folder is empty"), "{tail}");
    assert_eq!(state("fine"), JobState::Executed);
    let fine = summary.outcomes.iter().find(|o| o.name == "fine").unwrap();
    assert_eq!(
        std::fs::read_to_string(fine.output.join("result.txt")).unwrap(),
        "ok"
    );
    assert_eq!(fine.metrics.len(), 1);
    assert_eq!(live_metrics, 1, "the metric arrived while the job ran");
    assert!(!summary.succeeded());
    // Failed jobs leave neither an object nor a staging folder behind.
    let staging: Vec<_> = std::fs::read_dir(opts.artifacts.join("staging"))
        .unwrap()
        .collect();
    assert!(staging.is_empty(), "{staging:?}");
    let objects = std::fs::read_dir(opts.artifacts.join("objects")).unwrap().count();
    assert_eq!(objects, 1);
}
