//! A full disk while a job writes its output (issue 19.6 and the fault campaign): the job fails
//! with an error that says so, nothing is committed, and the same run succeeds once there is
//! space again. The artifact store lives on a size-limited tmpfs, which needs root (CI runs as
//! root); elsewhere the test says why it did not run.

use dyad_runner::{run_plan, JobState, RunOptions};
use std::path::{Path, PathBuf};

mod common;

/// Entry point of the fake job processes.
#[test]
fn job_process() {
    common::job_process();
}

/// A tmpfs mounted for one test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmpfs(at.into()))
    }

    fn resize(&self, size: &str) {
        let status = std::process::Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(status.success(), "remount {size}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_fails_the_job_commits_nothing_and_the_run_resumes_once_there_is_space() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(disk) = Tmpfs::mount(&tmp.path().join("disk"), "1m") else {
        eprintln!("skipped: mounting a tmpfs needs root (CI runs this as root)");
        assert!(
            std::env::var_os("DYAD_REQUIRE_ROOT_TESTS").is_none(),
            "a tmpfs could not be mounted"
        );
        return;
    };
    let params = serde_json::json!({ "crash": "big", "bytes": 3 << 20 });
    let plan = vec![dyad_runner::PlannedJob {
        name: "big".into(),
        stage: dyad_runner::Stage::Sync,
        key: dyad_runner::ContentHash::of(params.to_string().as_bytes()),
        params,
        deps: vec![],
        raw_input: None,
    }];
    let opts = RunOptions {
        artifacts: disk.0.join("artifacts"),
        ..common::options(tmp.path())
    };
    let summary = run_plan(&plan, &opts, &mut |_| {}).unwrap();
    match &summary.outcomes[0].state {
        JobState::Failed { stderr_tail, .. } => {
            assert!(stderr_tail.contains("No space left on device"), "{stderr_tail}")
        }
        other => panic!("a 3 MiB output on a 1 MiB disk: {other:?}"),
    }
    let objects = std::fs::read_dir(opts.artifacts.join("objects")).unwrap().count();
    let staging = std::fs::read_dir(opts.artifacts.join("staging")).unwrap().count();
    assert_eq!(
        (objects, staging),
        (0, 0),
        "nothing committed, nothing half-written left"
    );

    disk.resize("16m");
    let summary = run_plan(&plan, &opts, &mut |_| {}).unwrap();
    assert!(summary.succeeded(), "{:?}", summary.outcomes);
    assert_eq!(summary.outcomes[0].state, JobState::Executed);
    let again = run_plan(&plan, &opts, &mut |_| {}).unwrap();
    assert_eq!(
        again.outcomes[0].state,
        JobState::Cached,
        "the object is complete"
    );
}
