//! The fake job processes of the runner's tests: the test binary itself, started through a
//! wrapper script that runs only its `job_process` test with the spec in the environment, so
//! each crash is a real one.
#![allow(dead_code)]

use dyad_runner::{ContentHash, PlannedJob, Stage};
use std::os::unix::fs::PermissionsExt;

/// Entry point of the fake job processes; in a normal test run (no spec given) it has nothing
/// to do.
pub fn job_process() {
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
        "sleep" => std::thread::sleep(std::time::Duration::from_secs(60)),
        "sleep_long" => std::thread::sleep(std::time::Duration::from_secs(600)),
        // Fails its first attempt, succeeds on the next: the scratch folder survives retries.
        "fail_once" => {
            let scratch = std::path::PathBuf::from(spec["scratch"].as_str().unwrap());
            std::fs::create_dir_all(&scratch).unwrap();
            if !scratch.join("tried").exists() {
                std::fs::write(scratch.join("tried"), "").unwrap();
                eprintln!("error: first attempt fails");
                std::process::exit(4)
            }
            std::fs::create_dir_all(&output).unwrap();
            println!("\n{}", dyad_runner::Metric::new("answer", 43.0).line());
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

pub fn job(name: &str, crash: &str, deps: Vec<(String, usize)>) -> PlannedJob {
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

/// A script that starts this test binary's `job_process` as the job process.
pub fn fake_dyad(dir: &std::path::Path) -> std::path::PathBuf {
    let wrapper = dir.join("fake-dyad");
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
    wrapper
}
