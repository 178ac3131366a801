//! No job outlives its run (issue 19.1): a job and what it started die when the run is
//! cancelled, when the job fails, and when the runner itself is killed with -9; and a resumed
//! runner does not start a key again while an earlier attempt of it is still alive.

use dyad_runner::{run_plan, JobState, RunOptions};
use std::time::Duration;

mod common;

use common::{alive, all_gone, family_pids, job};

/// Entry point of the fake job processes.
#[test]
fn job_process() {
    common::job_process();
}

/// Entry point of a runner process for the kill -9 test: runs one `family` job.
#[test]
fn runner_process() {
    let Ok(dir) = std::env::var("DYAD_TEST_RUNNER_DIR") else {
        return;
    };
    let dir = std::path::PathBuf::from(dir);
    let plan = vec![job("family", "family", vec![])];
    let _ = run_plan(&plan, &options(&dir, None), &mut |_| {});
}

fn options(
    dir: &std::path::Path,
    cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
) -> RunOptions {
    RunOptions {
        cancel,
        ..common::options(dir)
    }
}

#[test]
fn a_runner_killed_with_sigkill_takes_its_job_with_it() {
    let tmp = tempfile::tempdir().unwrap();
    let mut runner = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "runner_process", "--nocapture", "--test-threads", "1"])
        .env("DYAD_TEST_RUNNER_DIR", tmp.path())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pids = family_pids(&tmp.path().join("artifacts"), Duration::from_secs(60)).expect("the job started");
    assert!(alive(pids[0]) && alive(pids[1]));
    runner.kill().unwrap();
    runner.wait().unwrap();
    assert!(
        all_gone(&pids[..1], Duration::from_secs(10)),
        "the job {} outlived its runner",
        pids[0]
    );
    // The job's grandchild was re-parented away from the job when the job died; it still holds
    // the key's lock (inherited), so a resumed runner waits for it rather than reusing scratch.
    let _ = unsafe { libc::kill(pids[1] as i32, libc::SIGKILL) };
}

#[test]
fn a_cancel_kills_the_job_and_everything_it_started() {
    let tmp = tempfile::tempdir().unwrap();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let opts = options(tmp.path(), Some(cancel.clone()));
    let artifacts = opts.artifacts.clone();
    let watcher = std::thread::spawn(move || {
        let pids = family_pids(&artifacts, Duration::from_secs(60)).expect("the job started");
        cancel.store(true, std::sync::atomic::Ordering::SeqCst);
        (pids, std::time::Instant::now())
    });
    let plan = vec![job("family", "family", vec![])];
    let summary = run_plan(&plan, &opts, &mut |_| {}).unwrap();
    let (pids, cancelled_at) = watcher.join().unwrap();
    // Before jobs had their own process group, the grandchild outlived the cancel and held the
    // job's output pipe, so the run only ended when it did (its `sleep 120`).
    assert!(
        cancelled_at.elapsed() < Duration::from_secs(30),
        "the run ended {:?} after the cancel",
        cancelled_at.elapsed()
    );
    assert!(summary.cancelled);
    assert!(matches!(summary.outcomes[0].state, JobState::Failed { .. }));
    assert!(
        all_gone(&pids, Duration::from_secs(10)),
        "{pids:?} outlived the cancel"
    );
}

/// A key whose lock another process holds (an attempt a killed runner left, still dying) is not
/// started again until that attempt lets go; then it runs.
#[test]
fn a_resumed_runner_waits_for_an_earlier_attempt_of_its_key() {
    let tmp = tempfile::tempdir().unwrap();
    let opts = options(tmp.path(), None);
    let plan = vec![job("fine", "none", vec![])];
    let lock_dir = opts.artifacts.join("locks");
    std::fs::create_dir_all(&lock_dir).unwrap();
    // `flock` holds the key's lock for 2 s, as an earlier attempt's process would.
    let mut holder = std::process::Command::new("flock")
        .arg(lock_dir.join(&plan[0].key.0))
        .args(["sleep", "2"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let artifacts = opts.artifacts.clone();
    let run = std::thread::spawn(move || run_plan(&plan, &opts, &mut |_| {}).unwrap());
    // While the holder lives, no attempt of the key may begin: no staging folder, no object and
    // no finished run. (How long the run takes proves nothing: a slow machine starts a job late
    // anyway.)
    let count = |dir: &str| {
        std::fs::read_dir(artifacts.join(dir))
            .map(|d| d.count())
            .unwrap_or(0)
    };
    let mut began_early = None;
    while holder.try_wait().unwrap().is_none() {
        let seen = (count("staging"), count("objects"), run.is_finished());
        if seen != (0, 0, false) && holder.try_wait().unwrap().is_none() {
            began_early = Some(seen);
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    holder.wait().unwrap();
    let summary = run.join().unwrap();
    assert_eq!(
        began_early, None,
        "an attempt began while the earlier one held the key"
    );
    assert!(summary.succeeded(), "{:?}", summary.outcomes);
}

/// Two runs of one plan at once inside one process (two queue workers of one `dyad serve`):
/// before staging folders were named by runner and attempt, both used `<key>.<pid>` and each
/// could delete the other's. Now one attempt runs, the other run waits and finds it cached.
#[test]
fn two_runners_of_one_process_run_a_key_once() {
    let tmp = tempfile::tempdir().unwrap();
    let plan = vec![job("slow", "slow", vec![])];
    let opts = options(tmp.path(), None);
    let runs: Vec<_> = (0..2)
        .map(|_| {
            let (plan, opts) = (plan.clone(), opts.clone());
            std::thread::spawn(move || run_plan(&plan, &opts, &mut |_| {}).unwrap())
        })
        .collect();
    let mut states: Vec<JobState> = runs
        .into_iter()
        .map(|r| r.join().unwrap().outcomes[0].state.clone())
        .collect();
    states.sort_by_key(|s| format!("{s:?}"));
    assert_eq!(states, vec![JobState::Cached, JobState::Executed]);
}
