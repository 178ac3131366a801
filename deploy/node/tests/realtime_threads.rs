//! Which threads of a running node are real-time: with `realtime_priority` set, exactly the
//! input thread and the engine thread run under SCHED_FIFO, and every other thread — the DDS
//! participant's, the spinner, this test's — under normal scheduling, because the policy is
//! given only after those threads exist (they would inherit it otherwise) and with
//! SCHED_RESET_ON_FORK. Read from the kernel per thread (sched_getscheduler on each tid of
//! /proc/self/task). Where SCHED_FIFO cannot be granted (not root, no CAP_SYS_NICE, no rtprio
//! limit) the node refuses to start; the test then says so and checks the node's own record
//! of what each thread requested, and when.
//!
//! One test in its own binary: the record is per process.

mod common;

use common::authors;
use dyad_node::realtime::{self, thread_name, thread_policy, threads};
use dyad_node::{Bundle, Params, Source};
use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const PRIORITY: u8 = 10;

fn policy_name(p: i32) -> &'static str {
    match p {
        libc::SCHED_OTHER => "SCHED_OTHER",
        libc::SCHED_FIFO => "SCHED_FIFO",
        libc::SCHED_RR => "SCHED_RR",
        libc::SCHED_BATCH => "SCHED_BATCH",
        libc::SCHED_IDLE => "SCHED_IDLE",
        _ => "other",
    }
}

#[test]
fn only_the_input_and_engine_threads_are_real_time() {
    realtime::clear_thread_records();
    let domain = 150 + (std::process::id() % 40) as u16;
    let params = Params {
        domain_id: domain,
        interfaces: vec!["127.0.0.1".into()],
        stale_timeout_ms: common::TEST_STALE_TIMEOUT_MS,
        realtime_priority: PRIORITY,
        ..Params::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let node = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("node-engine".into())
            .spawn(move || {
                let bundle = Bundle::open(&Source::Model {
                    path: authors().join("stacked_future_model.pt"),
                    golden: None,
                    target_offset: -24,
                })
                .unwrap();
                let valid = params.validate(&bundle.layout).unwrap();
                dyad_node::node::run(bundle, &valid, &stop)
            })
            .unwrap()
    };
    // Both sample-path threads have asked (or the node stopped first).
    let deadline = Instant::now() + Duration::from_secs(60);
    while realtime::thread_records().len() < 2 && !node.is_finished() {
        assert!(Instant::now() < deadline, "no SCHED_FIFO request within 60 s");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Let the node settle into its loop before looking.
    std::thread::sleep(Duration::from_millis(200));
    let records = realtime::thread_records();
    let roles: BTreeSet<&str> = records.iter().map(|r| r.role).collect();
    assert_eq!(roles, BTreeSet::from(["engine", "input"]), "{records:#?}");
    assert_eq!(
        records.len(),
        2,
        "one request per sample-path thread: {records:#?}"
    );
    for r in &records {
        assert_eq!((r.policy, r.priority), (libc::SCHED_FIFO, PRIORITY), "{r:#?}");
        let name = match r.role {
            "engine" => "node-engine",
            _ => "dyad-node-input",
        };
        assert_eq!(r.name, name, "{r:#?}");
        // The DDS participant's threads and the spinner existed before the request (none of
        // them was created by, and inherited from, a real-time thread): this test's two, the
        // engine, two of RustDDS, the spinner and the input thread. Before the fix the policy
        // was set with only the first three alive.
        assert!(
            r.threads_before.len() >= 6,
            "{}: only {:?} existed before its request",
            r.role,
            r.threads_before
        );
    }
    let input = records.iter().find(|r| r.role == "input").unwrap();
    let engine = records.iter().find(|r| r.role == "engine").unwrap();
    assert!(
        engine.threads_before.iter().any(|(tid, _)| *tid == input.tid),
        "the engine asks after the input thread exists"
    );
    let granted = records.iter().all(|r| r.granted.is_ok());
    if granted {
        let rt: BTreeSet<i32> = records.iter().map(|r| r.tid).collect();
        let now = threads();
        let mut table = Vec::new();
        for (tid, name) in &now {
            let Some(policy) = thread_policy(*tid) else {
                continue;
            };
            table.push(format!("{tid:>8} {name:<18} {}", policy_name(policy)));
            if rt.contains(tid) {
                assert_eq!(policy, libc::SCHED_FIFO, "{name} ({tid}) lost SCHED_FIFO");
            } else {
                assert_eq!(
                    policy,
                    libc::SCHED_OTHER,
                    "{name} ({tid}) is {} but is not on the sample path",
                    policy_name(policy)
                );
            }
        }
        for tid in &rt {
            assert!(
                thread_name(*tid).is_some(),
                "real-time thread {tid} is gone while the node runs"
            );
        }
        let others = now.len() - rt.len();
        assert!(
            others >= 4,
            "expected DDS, spinner and test threads too: {table:#?}"
        );
        // Named now (a thread takes its name once it runs): each existed before both requests.
        for prefix in ["RustDDS", "ros2-spinner"] {
            let found: Vec<i32> = now
                .iter()
                .filter(|(_, n)| n.starts_with(prefix))
                .map(|(t, _)| *t)
                .collect();
            assert!(!found.is_empty(), "no {prefix} thread: {table:#?}");
            for r in &records {
                for tid in &found {
                    assert!(
                        r.threads_before.iter().any(|(t, _)| t == tid),
                        "{prefix} thread {tid} started after the {} thread's request",
                        r.role
                    );
                }
            }
        }
        eprintln!("threads of the running node:\n{}", table.join("\n"));
        stop.store(true, Ordering::Relaxed);
        node.join().unwrap().unwrap();
    } else {
        eprintln!(
            "SCHED_FIFO is not granted here ({}): checked the policy each thread requested, \
             from the node's record, not the kernel's",
            records[0].granted.as_ref().unwrap_err()
        );
        let err = node.join().unwrap().unwrap_err().to_string();
        assert!(
            err.contains("realtime_priority") && err.contains("CAP_SYS_NICE"),
            "{err}"
        );
        let tids: BTreeSet<i32> = records.iter().map(|r| r.tid).collect();
        assert_eq!(tids.len(), 2, "two different threads asked");
    }
}
