//! The runner's side of its run's lease (`store/src/lease.rs`): while a run executes, one
//! thread renews the lease every [`Store::lease_interval`] and passes on cancel requests from
//! the store. When a renewal finds the run taken over (this process was stopped, or cut off
//! from the database, past the lease), it sets the run's cancel flag, so the jobs stop, and
//! returns [`Watched::LeaseLost`]; the store refuses this runner's writes to the run from then
//! on ([`dyad_store::StoreError::LeaseLost`]), so nothing it still does reaches the database.

use dyad_store::Store;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Between looks at the flags: a short sleep keeps the run's end prompt.
const TICK: Duration = Duration::from_millis(100);

/// Between queries for a cancel request.
const CANCEL_POLL: Duration = Duration::from_millis(500);

/// How a watch ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Watched {
    /// The run's owner said it is done (`done` was set).
    Done,
    /// Another runner holds the run now: this one must stop and write nothing more.
    LeaseLost,
}

/// Keeps `run`'s lease and passes a cancel request on to `cancel`, until `done`. The lease is
/// renewed through a cancel too, so a cancelled run still ends under its owner. A renewal that
/// fails with a database error is tried again at the next tick: the run is lost only when the
/// store says another runner holds it.
pub fn watch_cancel(store: &Store, run: i64, cancel: &AtomicBool, done: &AtomicBool) -> Watched {
    let interval = store.lease_interval();
    let tick = TICK.min(interval / 2);
    // The claim that made this store the run's owner renewed the lease.
    let (mut renewed, mut looked) = (Instant::now(), Instant::now());
    let mut cancel_seen = false;
    while !done.load(Ordering::SeqCst) {
        std::thread::sleep(tick);
        if renewed.elapsed() >= interval {
            match store.renew_lease(run) {
                Ok(true) => renewed = Instant::now(),
                Ok(false) => {
                    cancel.store(true, Ordering::SeqCst);
                    return Watched::LeaseLost;
                }
                Err(_) => {}
            }
        }
        if !cancel_seen && looked.elapsed() >= CANCEL_POLL {
            looked = Instant::now();
            if store.cancel_requested(run).unwrap_or(false) {
                cancel.store(true, Ordering::SeqCst);
                cancel_seen = true;
            }
        }
    }
    Watched::Done
}

/// Runs `plan` as run `run` of `store` with `opts`, keeping the run's lease and passing a cancel
/// request on to its jobs meanwhile ([`watch_cancel`]); `opts.cancel` is set here.
pub fn run_plan_watched(
    store: &Store,
    run: i64,
    plan: &[crate::PlannedJob],
    mut opts: crate::RunOptions,
    on_event: &mut dyn FnMut(crate::RunEvent),
) -> Result<crate::RunSummary, crate::RunError> {
    let cancel = std::sync::Arc::new(AtomicBool::new(false));
    opts.cancel = Some(cancel.clone());
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| watch_cancel(store, run, &cancel, &done));
        let summary = crate::run_plan(plan, &opts, on_event);
        done.store(true, Ordering::SeqCst);
        summary
    })
}

/// Runs `work` while keeping `run`'s lease (a worker plans the run it claimed before the
/// watcher of its execution starts: planning hashes the raw data, which can outlast a lease).
/// `None` when the lease was lost meanwhile: the caller must drop the run.
pub fn keep_lease_while<T>(store: &Store, run: i64, work: impl FnOnce() -> T) -> Option<T> {
    let (cancel, done) = (AtomicBool::new(false), AtomicBool::new(false));
    let (out, watched) = std::thread::scope(|scope| {
        let watcher = scope.spawn(|| watch_cancel(store, run, &cancel, &done));
        let out = work();
        done.store(true, Ordering::SeqCst);
        (out, watcher.join().expect("the lease watcher does not panic"))
    });
    (watched == Watched::Done).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_store::testing::{backends, TestStore};
    use dyad_store::{DbLocation, MetricRow, Provenance, StoreError};
    use std::io::{BufRead, BufReader};
    use std::process::{Child, ChildStdout, Command, Stdio};

    /// The lease interval of these tests: a stopped runner's run is orphaned after 0.9 s.
    const INTERVAL: Duration = Duration::from_millis(300);

    fn provenance() -> Provenance {
        Provenance {
            git_commit: "unknown".into(),
            host: "test".into(),
            details: "{}".into(),
            params: vec![],
        }
    }

    fn outwait_the_lease() {
        std::thread::sleep(INTERVAL * (dyad_store::LEASE_INTERVALS_TO_EXPIRY + 2));
    }

    #[test]
    fn a_watched_run_keeps_its_lease_and_a_lost_one_stops_its_runner() {
        for b in backends() {
            let s: TestStore = b.fresh();
            let owner = Store::open_at(s.location())
                .unwrap()
                .with_lease_interval(INTERVAL);
            let e = owner.experiment("x", "x", "x").unwrap();
            let run = owner.create_run(e, &provenance()).unwrap();
            let worker = Store::open_at(s.location()).unwrap();
            // Watched for longer than the lease: nobody may take it.
            let kept = keep_lease_while(&owner, run, || {
                outwait_the_lease();
                worker.claim_orphaned_run().unwrap()
            });
            assert_eq!(kept, Some(None), "{}: the watched run was taken", b.name());
            // Unwatched, it is taken over; its runner's watcher then learns it and stops the jobs.
            outwait_the_lease();
            assert_eq!(worker.claim_orphaned_run().unwrap().map(|q| q.id), Some(run));
            let (cancel, done) = (AtomicBool::new(false), AtomicBool::new(false));
            let t = Instant::now();
            assert_eq!(watch_cancel(&owner, run, &cancel, &done), Watched::LeaseLost);
            assert!(cancel.load(Ordering::SeqCst) && t.elapsed() < INTERVAL * 2);
            assert_eq!(
                keep_lease_while(&owner, run, || std::thread::sleep(INTERVAL * 2)),
                None
            );
        }
    }

    const ROLE_VAR: &str = "DYAD_LEASE_TEST_RUNNER";
    /// Starts each line the runner process says (the test harness writes on the same stdout).
    const SAY: &str = "runner: ";
    const DB_VAR: &str = "DYAD_LEASE_TEST_DB";

    /// Not a test by itself: the runner process of
    /// [`two_runner_processes_one_frozen_past_its_lease`], which runs this test binary again
    /// with [`ROLE_VAR`] set to the runner's name. It claims an orphaned or queued run, keeps
    /// its lease with [`watch_cancel`], and records a metric row every 30 ms (`A` until its
    /// lease is lost, `B` 10 rows and then the run's end), saying each step on stdout.
    #[test]
    fn lease_test_runner_process() {
        let Ok(name) = std::env::var(ROLE_VAR) else {
            return;
        };
        let location: DbLocation = std::env::var(DB_VAR).unwrap().parse().unwrap();
        let store = Store::open_at(&location).unwrap();
        assert_eq!(
            store.lease_interval(),
            INTERVAL,
            "set by the parent's environment"
        );
        let claimed = match store.claim_orphaned_run().unwrap() {
            Some(q) => Some(q),
            None => store.claim_queued_run().unwrap(),
        };
        let Some(q) = claimed else {
            println!("{SAY}nothing to claim");
            return;
        };
        println!("{SAY}claimed {}", q.id);
        let job = store.job(q.id, "train", "train", "k", &[]).unwrap();
        let (cancel, done) = (AtomicBool::new(false), AtomicBool::new(false));
        let mut refused = false;
        let watched = std::thread::scope(|scope| {
            let watcher = scope.spawn(|| watch_cancel(&store, q.id, &cancel, &done));
            for step in 0.. {
                if cancel.load(Ordering::SeqCst) || (name == "B" && step == 10) {
                    break;
                }
                let row = MetricRow {
                    key: "loss".into(),
                    value: step as f64,
                    step: Some(step),
                    labels: format!(r#"{{"writer":"{name}"}}"#),
                };
                match store.metrics_seen(q.id, job, &[row]) {
                    Ok(()) => println!("{SAY}wrote {step}"),
                    Err(StoreError::LeaseLost { .. }) => {
                        println!("{SAY}write refused");
                        refused = true;
                        break;
                    }
                    Err(e) => panic!("{e}"),
                }
                std::thread::sleep(Duration::from_millis(30));
            }
            done.store(true, Ordering::SeqCst);
            watcher.join().unwrap()
        });
        if watched == Watched::LeaseLost || refused {
            println!("{SAY}lease lost");
        } else {
            store.finish_run(q.id, "succeeded").unwrap();
            println!("{SAY}finished");
        }
    }

    fn runner(name: &str, location: &DbLocation) -> (Child, BufReader<ChildStdout>) {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "lease::tests::lease_test_runner_process",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(ROLE_VAR, name)
            .env(DB_VAR, location.to_string())
            .env(
                dyad_store::LEASE_INTERVAL_MS_VAR,
                INTERVAL.as_millis().to_string(),
            )
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let out = BufReader::new(child.stdout.take().unwrap());
        (child, out)
    }

    /// The runner's lines on stdout until `until` (included), or all of them; the test
    /// harness's own lines are left out.
    fn lines_until(out: &mut BufReader<ChildStdout>, until: &str) -> Vec<String> {
        let mut seen = vec![];
        for line in out.lines() {
            let line = line.unwrap();
            let Some(at) = line.find(SAY) else {
                continue;
            };
            let line = line[at + SAY.len()..].to_string();
            let last = line == until;
            seen.push(line);
            if last {
                break;
            }
        }
        seen
    }

    fn signal(child: &Child, sig: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid, which is not reaped yet.
        assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0);
    }

    fn rows_by(store: &Store, run: i64, writer: &str) -> usize {
        let label = format!(r#"{{"writer":"{writer}"}}"#);
        store
            .metrics(run)
            .unwrap()
            .iter()
            .filter(|m| m.labels == label)
            .count()
    }

    /// Issue 19.5: two runner processes on one database. Runner A claims a run and is frozen
    /// with SIGSTOP; after three lease intervals runner B takes the run over and ends it. A,
    /// thawed, learns it lost the lease, stops, and has written nothing after the takeover.
    #[test]
    fn two_runner_processes_one_frozen_past_its_lease() {
        for b in backends() {
            let s = b.fresh();
            let e = s.experiment("x", "x", "x").unwrap();
            let run = s.queue_run(e, &provenance()).unwrap();
            let (mut a, mut a_out) = runner("A", s.location());
            let started = lines_until(&mut a_out, "wrote 3");
            assert_eq!(
                started.first().map(String::as_str),
                Some(&*format!("claimed {run}"))
            );
            // Frozen just after a write, while it sleeps: its metric transaction is over.
            signal(&a, libc::SIGSTOP);
            let a_rows = rows_by(&s, run, "A");
            // A frozen inside a statement (its watcher renewing, a rare moment) holds a lock
            // that B waits on or skips: then A is thawed for a moment and frozen again.
            let mut b_said = vec![];
            for _try in 0..5 {
                outwait_the_lease();
                let (mut b_proc, mut b_out) = runner("B", s.location());
                b_said = lines_until(&mut b_out, "finished");
                assert!(
                    b_proc.wait().unwrap().success(),
                    "{}: B failed: {b_said:?}",
                    b.name()
                );
                if b_said.last().is_some_and(|l| l == "finished") {
                    break;
                }
                signal(&a, libc::SIGCONT);
                std::thread::sleep(Duration::from_millis(5));
                signal(&a, libc::SIGSTOP);
            }
            assert_eq!(
                b_said.first(),
                Some(&format!("claimed {run}")),
                "{}: {b_said:?}",
                b.name()
            );
            assert_eq!(b_said.last().map(String::as_str), Some("finished"));
            let r = s.run(run).unwrap().unwrap();
            assert_eq!((r.state.as_str(), r.resumes), ("succeeded", 1), "{}", b.name());

            signal(&a, libc::SIGCONT);
            let t = Instant::now();
            let a_said = lines_until(&mut a_out, "lease lost");
            assert!(a.wait().unwrap().success());
            assert_eq!(
                a_said.last().map(String::as_str),
                Some("lease lost"),
                "{}: {a_said:?}",
                b.name()
            );
            assert!(t.elapsed() < INTERVAL * 3, "A learnt it in {:?}", t.elapsed());
            assert_eq!(
                rows_by(&s, run, "A"),
                a_rows,
                "{}: A wrote after the takeover",
                b.name()
            );
            assert_eq!(rows_by(&s, run, "B"), 10);
            assert_eq!(
                s.run(run).unwrap().unwrap().state,
                "succeeded",
                "A's end is not written"
            );
        }
    }
}
