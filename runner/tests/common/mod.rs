//! The fake job processes of the runner's tests: the test binary itself, started through a
//! wrapper script that runs only its `job_process` test with the spec in the environment, so
//! each crash is a real one.
#![allow(dead_code)]

use dyad_runner::{ContentHash, Executor, PlannedJob, RunOptions, Stage};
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
        // Starts a grandchild (`sleep`, in the job's process group), writes both pids to
        // `pids` in its scratch folder, then sleeps: a job that left something running.
        "family" => {
            let scratch = std::path::PathBuf::from(spec["scratch"].as_str().unwrap());
            std::fs::create_dir_all(&scratch).unwrap();
            // Never waited for on purpose: what the runner must kill when it kills the job.
            #[allow(clippy::zombie_processes)]
            let grandchild = std::process::Command::new("sleep").arg("120").spawn().unwrap();
            let pids = format!("{} {}", std::process::id(), grandchild.id());
            std::fs::write(scratch.join("pids.tmp"), pids).unwrap();
            std::fs::rename(scratch.join("pids.tmp"), scratch.join("pids")).unwrap();
            std::thread::sleep(std::time::Duration::from_secs(120));
        }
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
        // Writes `bytes` of output (a job that may meet a full disk), then reports as "none".
        "big" => {
            std::fs::create_dir_all(&output).unwrap();
            let bytes = spec["params"]["bytes"].as_u64().unwrap() as usize;
            if let Err(e) = std::fs::write(output.join("big.bin"), vec![7u8; bytes]) {
                eprintln!("error: writing {}: {e}", output.join("big.bin").display());
                std::process::exit(5)
            }
            println!("\n{}", dyad_runner::Metric::new("answer", 44.0).line());
        }
        "exit" => {
            eprintln!("error: input folder is empty");
            std::process::exit(3)
        }
        "slow" | "none" => {
            if spec["params"]["crash"] == "slow" {
                std::thread::sleep(std::time::Duration::from_secs(1));
            }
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

/// Whether `pid` names a live process (a zombie is not one).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rsplit_once(") ")
            .is_some_and(|(_, rest)| !rest.starts_with('Z'))
    })
}

/// The pids a `family` job wrote into its scratch folder under `artifacts`, once it has.
pub fn family_pids(artifacts: &std::path::Path, within: std::time::Duration) -> Option<Vec<u32>> {
    let started = std::time::Instant::now();
    while started.elapsed() < within {
        for entry in std::fs::read_dir(artifacts.join("scratch"))
            .into_iter()
            .flatten()
            .flatten()
        {
            if let Ok(text) = std::fs::read_to_string(entry.path().join("pids")) {
                return Some(text.split(' ').map(|p| p.parse().unwrap()).collect());
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    None
}

/// Waits until none of `pids` is alive; false if one still is after `within`.
pub fn all_gone(pids: &[u32], within: std::time::Duration) -> bool {
    let started = std::time::Instant::now();
    while pids.iter().any(|&p| alive(p)) {
        if started.elapsed() > within {
            return false;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    true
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

/// Options of a run of fake jobs in `dir` (its `artifacts` folder): one job at a time, locally,
/// no limits, no cancel flag; tests change what they need with `..options(dir)`.
pub fn options(dir: &std::path::Path) -> RunOptions {
    RunOptions {
        jobs: 1,
        artifacts: dir.join("artifacts"),
        exe: fake_dyad(dir),
        memory_limit_mb: None,
        threads_per_job: 1,
        cancel: None,
        executor: Executor::Local,
    }
}
