//! A cache hit only for a complete object (issue 19.6): an object whose files no longer match what
//! was committed (a file cut short by a crash before commits were flushed, a hand edit, a file
//! gone) is run again and replaced, never taken as the job's result.

use dyad_runner::{run_plan, JobState};

mod common;

use common::{job, options};

/// Entry point of the fake job processes.
#[test]
fn job_process() {
    common::job_process();
}

#[test]
fn an_object_whose_file_was_cut_or_removed_runs_again() {
    for damage in ["cut", "removed"] {
        let tmp = tempfile::tempdir().unwrap();
        let opts = options(tmp.path());
        let plan = vec![job("fine", "none", vec![])];
        let first = run_plan(&plan, &opts, &mut |_| {}).unwrap();
        assert_eq!(first.outcomes[0].state, JobState::Executed);
        let result = opts
            .artifacts
            .join("objects")
            .join(&plan[0].key.0)
            .join("result.txt");
        assert_eq!(std::fs::read_to_string(&result).unwrap(), "ok");
        match damage {
            "cut" => std::fs::write(&result, "o").unwrap(),
            _ => std::fs::remove_file(&result).unwrap(),
        }
        let again = run_plan(&plan, &opts, &mut |_| {}).unwrap();
        assert_eq!(
            again.outcomes[0].state,
            JobState::Executed,
            "{damage}: a damaged object was taken as a cache hit"
        );
        assert_eq!(
            std::fs::read_to_string(&result).unwrap(),
            "ok",
            "{damage}: the object is whole again"
        );
        let third = run_plan(&plan, &opts, &mut |_| {}).unwrap();
        assert_eq!(
            third.outcomes[0].state,
            JobState::Cached,
            "{damage}: then it is a cache hit"
        );
    }
}
