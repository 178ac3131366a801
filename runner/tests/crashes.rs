//! Jobs that crash in every way a process can — a Rust panic, SIGKILL, running out of memory,
//! a plain error exit — are failed jobs with their stderr tail, their dependants are skipped,
//! and the runner and the independent jobs carry on.
//!
//! The job processes are this test binary itself, started through a wrapper script that runs
//! only `job_process` with the spec in the environment, so each crash is a real one.

use dyad_runner::{run_plan, ContentHash, JobState, PlannedJob, RunEvent, RunOptions, Stage};
use std::os::unix::fs::PermissionsExt;

/// Entry point of the fake job processes; in a normal test run (no spec given) it has nothing
/// to do.
#[test]
fn job_process() {
    let Ok(spec) = std::env::var("DYAD_TEST_JOB_SPEC") else {
        return;
    };
    let spec: serde_json::Value = serde_json::from_slice(&std::fs::read(spec).unwrap()).unwrap();
    let output = std::path::PathBuf::from(spec["output"].as_str().unwrap());
    eprintln!("job {} starting", spec["name"]);
    match spec["params"]["crash"].as_str().unwrap() {
        "panic" => panic!("stride table has no rows for dyad 3"),
        "sigkill" => unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
        },
        "oom" => {
            let mut hoard: Vec<Vec<u8>> = Vec::new();
            loop {
                hoard.push(vec![1u8; 16 << 20]);
            }
        }
        "exit" => {
            eprintln!("error: input folder is empty");
            std::process::exit(3)
        }
        "none" => {
            std::fs::create_dir_all(&output).unwrap();
            std::fs::write(output.join("result.txt"), "ok").unwrap();
            // libtest has printed "test job_process ... " without a newline: start a fresh line.
            println!("\n{}", dyad_runner::Metric::new("answer", 42.0).line());
        }
        other => panic!("unknown crash kind {other}"),
    }
}

fn job(name: &str, crash: &str, deps: Vec<(String, usize)>) -> PlannedJob {
    let params = serde_json::json!({ "crash": crash });
    PlannedJob {
        name: name.into(),
        stage: Stage::Sync,
        key: ContentHash::of(format!("{name}{params}").as_bytes()),
        params,
        deps,
        raw_input: None,
    }
}

#[test]
fn crashing_jobs_fail_alone_and_their_dependants_are_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let wrapper = tmp.path().join("fake-dyad");
    let test_exe = std::env::current_exe().unwrap();
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\n# called as: fake-dyad job SPEC\nDYAD_TEST_JOB_SPEC=\"$2\" exec '{}' --exact job_process --nocapture --test-threads 1\n",
            test_exe.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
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
        artifacts: tmp.path().join("artifacts"),
        exe: wrapper,
        memory_limit_mb: Some(512),
        threads_per_job: 1,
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
