//! Software in the loop (issue 22.5), with the real binaries: `dyad-sil` starts the real
//! `dyad-node` on the authors' future model, walks a simulated patient with it over DDS on
//! loopback in real time, and replays the trial in process with the node's own engine fed at
//! the measured arrival times. The node's computation is deterministic, so the replay renders
//! the very same anchors: every difference between the DDS trial and an in-process trial is
//! the transport's latency. The MCAP holds every sample sent and every answer read.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Beside this test's own binary folder (`target/<profile>/deps/..`), where cargo puts the
/// workspace's binaries.
fn node_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let bin = exe.parent().unwrap().parent().unwrap().join("dyad-node");
    assert!(
        bin.exists(),
        "{} is missing: build the workspace (cargo build --workspace) first",
        bin.display()
    );
    bin
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn authors_model() -> PathBuf {
    let model = repo().join("../shared/models/authors/stacked_future_model.pt");
    assert!(
        model.exists(),
        "{} is missing (shared/ must sit beside the repository)",
        model.display()
    );
    model
}

/// Its own DDS domain per test process (60..=69: no other test of the workspace uses them).
fn domain() -> u16 {
    60 + (std::process::id() % 10) as u16
}

fn sil(out: &Path, patient: &str, seconds: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dyad-sil"))
        .args([
            "--experiment",
            repo().join("experiments/quick.toml").to_str().unwrap(),
        ])
        .args([
            "--patient",
            patient,
            "--seconds",
            seconds,
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--node", node_binary().to_str().unwrap()])
        .arg("--")
        .args([
            "--model",
            authors_model().to_str().unwrap(),
            "--target-offset",
            "-24",
        ])
        .args(["--interface", "127.0.0.1", "--domain-id", &domain().to_string()])
        // The DDS tests' stale timeout (deploy/node/tests/common): on a loaded 2-core machine
        // a process can be off the CPU for tens of ms, which would restart the window.
        .args(["--stale-timeout-ms", "500"])
        .output()
        .unwrap()
}

fn count_messages(mcap: &Path) -> std::collections::BTreeMap<String, usize> {
    let bytes = std::fs::read(mcap).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *counts.entry(m.unwrap().channel.topic.clone()).or_insert(0) += 1;
    }
    counts
}

#[test]
fn the_real_node_over_dds_walks_the_patient_as_its_engine_does_in_process() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sil");
    let run = sil(&out, "PT2", "20");
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stderr}\n{stdout}\nnode log:\n{}",
        std::fs::read_to_string(out.join("node.log")).unwrap_or_default()
    );
    println!("{stdout}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sil.json")).unwrap()).unwrap();
    let n = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));

    // About 20 s at 333 Hz less the standing start before the exoskeleton's clock runs; the
    // node answered nearly every sample (the rest: the window filling, or superseded).
    let sent = n("samples_sent");
    assert!(sent > 5000.0, "{sent} samples");
    assert!(n("samples_answered") > 0.95 * sent, "{r}");
    assert_eq!(n("publish_errors"), 0.0);
    assert_eq!(
        r["node_status"]["predictions"]
            .as_str()
            .unwrap()
            .parse::<f64>()
            .unwrap(),
        n("samples_answered")
    );

    // The replay is the DDS trial: the same anchors to the last bit for the whole trial.
    assert!(n("same_anchor_until_s") >= 20.0, "{r}");
    assert_eq!(n("sil_vs_replay_deg"), 0.0);
    assert_eq!(r["sil"], r["replay"]);
    assert!(r["sil"]["bounded"].as_bool().unwrap());
    // Loopback DDS and the node take about a millisecond; a sample waits for the grid's next
    // two points and the next grid step besides, so at the spring it is a few ms old.
    let (transport, at_spring) = (&r["transport"], &r["loop_latency"]);
    assert!(transport["median_ms"].as_f64().unwrap() > 0.0, "{r}");
    assert!(
        at_spring["median_ms"].as_f64().unwrap() >= transport["median_ms"].as_f64().unwrap(),
        "{r}"
    );

    // Every sample sent and every answer read is in the MCAP.
    let counts = count_messages(&out.join("sil.mcap"));
    assert_eq!(
        counts.get("/X2_SRA_A/joint_states").copied(),
        Some(sent as usize),
        "{counts:?}"
    );
    assert!(
        counts
            .get("/synthetic_therapist/joint_states")
            .copied()
            .unwrap_or(0) as f64
            >= n("samples_answered"),
        "{counts:?}"
    );
}

#[test]
fn a_patient_the_experiment_does_not_have_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sil");
    let run = sil(&out, "PT9", "20");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("--patient PT9: use PT1..PT8"), "{stderr}");
    assert!(!out.exists(), "nothing written");
}
