//! Where each job of a run stands, in one struct per job, and the two questions the run loop
//! asks of all of them: which jobs are ready to start, and which are settled without running
//! (a cache hit, or a dependency that did not succeed).

use crate::exec::{JobOutcome, JobState};
use crate::plan::{ContentHash, PlannedJob};

#[derive(Debug, Default)]
pub(crate) struct JobSlot {
    phase: Phase,
    /// Attempts started so far, the one under way included.
    attempts: u32,
}

#[derive(Debug, Default)]
enum Phase {
    /// Not started, or back after a failed attempt that goes again.
    #[default]
    Waiting,
    Running,
    Done(JobOutcome),
}

impl JobSlot {
    /// An attempt starts. A job never runs twice at once: that would race on its staging folder.
    pub fn begin(&mut self) {
        assert!(matches!(self.phase, Phase::Waiting), "begin: {self:?}");
        self.phase = Phase::Running;
        self.attempts += 1;
    }

    /// The attempt under way failed and the job goes again.
    pub fn retry(&mut self) {
        assert!(matches!(self.phase, Phase::Running), "retry: {self:?}");
        self.phase = Phase::Waiting;
    }

    /// A job's outcome is final: a second one would be recorded twice.
    pub fn finish(&mut self, outcome: JobOutcome) {
        assert!(!matches!(self.phase, Phase::Done(_)), "finish: {self:?}");
        self.phase = Phase::Done(outcome);
    }

    pub fn attempts(&self) -> u32 {
        self.attempts
    }

    /// The number of the attempt after this failed one, while the stage's `retries` allow one.
    pub fn next_attempt(&self, retries: u32) -> Option<u32> {
        (self.attempts <= retries).then_some(self.attempts + 1)
    }

    pub fn outcome(&self) -> Option<&JobOutcome> {
        match &self.phase {
            Phase::Done(o) => Some(o),
            Phase::Waiting | Phase::Running => None,
        }
    }

    pub fn into_outcome(self) -> Option<JobOutcome> {
        match self.phase {
            Phase::Done(o) => Some(o),
            Phase::Waiting | Phase::Running => None,
        }
    }

    fn waiting(&self) -> bool {
        matches!(self.phase, Phase::Waiting)
    }

    fn state(&self) -> Option<&JobState> {
        self.outcome().map(|o| &o.state)
    }

    fn succeeded(&self) -> bool {
        matches!(self.state(), Some(JobState::Cached | JobState::Executed))
    }

    fn did_not_succeed(&self) -> bool {
        matches!(
            self.state(),
            Some(JobState::Failed { .. } | JobState::Skipped { .. })
        )
    }
}

/// Waiting jobs whose dependencies all have their outputs, in plan order.
pub(crate) fn ready(plan: &[PlannedJob], slots: &[JobSlot]) -> Vec<usize> {
    (0..plan.len())
        .filter(|&i| slots[i].waiting() && plan[i].deps.iter().all(|(_, d)| slots[*d].succeeded()))
        .collect()
}

/// The state of a waiting job that needs no running, once all its dependencies are done:
/// skipped after the first of them that did not succeed, else cached when `is_object` says its
/// key is already in the store (asked only then: it looks at the disk).
pub(crate) fn settled(
    plan: &[PlannedJob],
    slots: &[JobSlot],
    i: usize,
    is_object: impl FnOnce(&ContentHash) -> bool,
) -> Option<JobState> {
    let job = &plan[i];
    if !slots[i].waiting() || job.deps.iter().any(|(_, d)| slots[*d].outcome().is_none()) {
        return None;
    }
    if let Some((_, d)) = job.deps.iter().find(|(_, d)| slots[*d].did_not_succeed()) {
        return Some(JobState::Skipped {
            because: format!("{} did not succeed", plan[*d].name),
        });
    }
    is_object(&job.key).then_some(JobState::Cached)
}

/// A job for tests: a sync job keyed by its name, its inputs named `in<dependency>`.
#[cfg(test)]
pub(crate) fn test_job(name: &str, deps: &[usize]) -> PlannedJob {
    PlannedJob {
        name: name.into(),
        stage: crate::plan::Stage::Sync,
        key: ContentHash::of(name.as_bytes()),
        params: serde_json::json!({ "name": name }),
        deps: deps.iter().map(|&d| (format!("in{d}"), d)).collect(),
        raw_input: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::Stage;
    use test_job as job;

    fn done(state: JobState) -> JobSlot {
        let mut s = JobSlot::default();
        s.finish(JobOutcome {
            name: String::new(),
            stage: Stage::Sync,
            key: ContentHash::of(b""),
            state,
            seconds: 0.0,
            metrics: vec![],
            output: "o".into(),
        });
        s
    }

    fn failed() -> JobState {
        JobState::Failed {
            exit: "exit code 3".into(),
            stderr_tail: String::new(),
        }
    }

    fn running() -> JobSlot {
        let mut s = JobSlot::default();
        s.begin();
        s
    }

    #[test]
    fn a_failed_attempt_goes_again_while_retries_allow() {
        let mut s = JobSlot::default();
        s.begin();
        assert_eq!(
            (s.attempts(), s.next_attempt(0), s.next_attempt(1)),
            (1, None, Some(2))
        );
        s.retry();
        assert!(s.waiting());
        s.begin();
        assert_eq!(
            (s.attempts(), s.next_attempt(1), s.next_attempt(2)),
            (2, None, Some(3))
        );
        s.finish(done(JobState::Executed).into_outcome().unwrap());
        assert_eq!(s.outcome().map(|o| &o.state), Some(&JobState::Executed));
    }

    #[test]
    #[should_panic(expected = "begin")]
    fn a_running_job_does_not_start_again() {
        running().begin();
    }

    #[test]
    #[should_panic(expected = "finish")]
    fn an_outcome_is_final() {
        done(JobState::Cached).finish(done(JobState::Executed).into_outcome().unwrap());
    }

    #[test]
    #[should_panic(expected = "retry")]
    fn only_a_running_job_retries() {
        JobSlot::default().retry();
    }

    #[test]
    fn ready_jobs_wait_for_every_dependency_to_succeed() {
        let plan = vec![job("a", &[]), job("b", &[]), job("c", &[0, 1]), job("d", &[])];
        let slots = vec![done(JobState::Cached), running(), JobSlot::default(), running()];
        assert!(ready(&plan, &slots).is_empty(), "c waits for b; b and d run");
        let slots = vec![
            done(JobState::Cached),
            done(JobState::Executed),
            JobSlot::default(),
            done(failed()),
        ];
        assert_eq!(ready(&plan, &slots), vec![2]);
        let slots = vec![
            done(failed()),
            done(JobState::Executed),
            JobSlot::default(),
            JobSlot::default(),
        ];
        assert_eq!(ready(&plan, &slots), vec![3], "c can never run");
    }

    #[test]
    fn a_job_is_skipped_after_its_first_failed_dependency_or_cached_when_its_object_exists() {
        let plan = vec![job("a", &[]), job("b", &[]), job("c", &[0, 1])];
        let skipped = |because: &str| {
            Some(JobState::Skipped {
                because: because.into(),
            })
        };
        let slots = vec![done(failed()), running(), JobSlot::default()];
        assert_eq!(settled(&plan, &slots, 2, |_| true), None, "b is not done yet");
        let slots = vec![done(JobState::Executed), done(failed()), JobSlot::default()];
        assert_eq!(settled(&plan, &slots, 2, |_| true), skipped("b did not succeed"));
        let slots = vec![done(skipped("x").unwrap()), done(failed()), JobSlot::default()];
        assert_eq!(settled(&plan, &slots, 2, |_| true), skipped("a did not succeed"));
        let slots = vec![
            done(JobState::Executed),
            done(JobState::Cached),
            JobSlot::default(),
        ];
        assert_eq!(
            settled(&plan, &slots, 2, |k| *k == plan[2].key),
            Some(JobState::Cached)
        );
        assert_eq!(
            settled(&plan, &slots, 2, |_| false),
            None,
            "c is ready, not settled"
        );
        assert_eq!(settled(&plan, &slots, 0, |_| true), None, "a is done already");
        let slots = vec![running(), JobSlot::default(), JobSlot::default()];
        assert_eq!(settled(&plan, &slots, 0, |_| true), None, "a runs");
        assert_eq!(settled(&plan, &slots, 1, |_| true), Some(JobState::Cached));
    }
}
