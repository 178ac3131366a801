//! `use_sim_time` (issue 20.4): `dyad-node play` publishes a recorded session with `/clock` at a
//! fifth of real time, so samples arrive 15 ms apart on the wall clock but 3 ms apart on the
//! recording's. A node with a 10 ms stale timeout and `-p use_sim_time:=true` runs on `/clock`:
//! it answers every full window and never goes stale. The same node without it sees a 15 ms
//! silence after every sample and never predicts: the control that shows the clock is used.

mod common;
#[path = "common/dds.rs"]
mod dds;
#[path = "common/session.rs"]
mod session;

use common::authors;
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

/// Recording seconds played: 500 samples, 7.5 s on the wall at speed 0.2.
const SECONDS: &str = "1.5";
const SPEED: &str = "0.2";

/// The node's stop line: `stopped after N samples: P predictions, ... S stale events, ...`.
#[derive(Debug)]
struct Stopped {
    samples: u64,
    predictions: u64,
    stale_events: u64,
    skipped: u64,
}

fn number_before(line: &str, what: &str) -> u64 {
    let at = line.find(what).unwrap_or_else(|| panic!("no {what:?} in {line}"));
    line[..at]
        .split_whitespace()
        .last()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number before {what:?} in {line}"))
}

fn parse(stderr: &str) -> Stopped {
    let line = stderr
        .lines()
        .find(|l| l.contains("stopped after"))
        .unwrap_or_else(|| panic!("the node did not report: {stderr}"));
    Stopped {
        samples: number_before(line, "samples:"),
        predictions: number_before(line, "predictions"),
        stale_events: number_before(line, "stale events"),
        skipped: number_before(line, "skipped and"),
    }
}

/// Plays `session` to a node started with `node_args`; the node's report once play ended.
fn played(session: &Path, domain: u16, node_args: &[&str]) -> (Stopped, u64) {
    let model = authors().join("stacked_future_model.pt");
    let d = domain.to_string();
    let mut node = Command::new(env!("CARGO_BIN_EXE_dyad-node"))
        .args(["--model", model.to_str().unwrap(), "--target-offset", "-24"])
        .args([
            "--interface",
            "127.0.0.1",
            "--domain-id",
            &d,
            "--stale-timeout-ms",
            "10",
        ])
        .args(node_args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let play = Command::new(env!("CARGO_BIN_EXE_dyad-node"))
        .args([
            "play",
            session.to_str().unwrap(),
            "--speed",
            SPEED,
            "--seconds",
            SECONDS,
        ])
        .args(["--interface", "127.0.0.1", "--domain-id", &d])
        .output()
        .unwrap();
    // SAFETY: signalling a child we own.
    unsafe { libc::kill(node.id() as i32, libc::SIGTERM) };
    let status = node.wait().unwrap();
    let mut stderr = String::new();
    node.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    let play_out = String::from_utf8_lossy(&play.stdout).to_string();
    assert!(
        play.status.success(),
        "play failed: {play_out}{}",
        String::from_utf8_lossy(&play.stderr)
    );
    assert!(status.success(), "node: {stderr}");
    let published = number_before(&play_out, "samples and /clock");
    (parse(&stderr), published)
}

#[test]
fn a_replay_slower_than_real_time_runs_on_the_recordings_clock() {
    let tmp = tempfile::tempdir().unwrap();
    let mcap = tmp.path().join("session.mcap");
    session::write_session(&mcap, 1000, 0..0);

    let (sim, published) = played(
        &mcap,
        dds::domain(110),
        &["--ros-args", "-p", "use_sim_time:=true", "--"],
    );
    assert_eq!(published, 500, "{SECONDS} s at 333 Hz");
    assert_eq!(sim.samples, published, "every sample reached the node: {sim:?}");
    assert_eq!(sim.stale_events, 0, "on /clock time nothing went stale: {sim:?}");
    assert_eq!(
        sim.predictions + sim.skipped,
        published - 49,
        "every full window answered or skipped: {sim:?}"
    );

    let (wall, _) = played(&mcap, dds::domain(111), &[]);
    assert_eq!(wall.samples, published, "{wall:?}");
    assert_eq!(
        wall.predictions, 0,
        "15 ms apart on the wall, 10 ms stale timeout: {wall:?}"
    );
    assert!(wall.stale_events > 100, "{wall:?}");
    eprintln!("use_sim_time: {sim:?}; without: {wall:?}");
}
