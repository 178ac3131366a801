//! simulate → ingest → sync on the real binary; the recovered clock offsets are checked
//! against truth.json by an independent reader (tests/python/check_sync.py).

mod common;

use common::*;
use std::path::{Path, PathBuf};

fn p(x: &Path) -> String {
    x.to_str().unwrap().to_string()
}

/// simulate (`sim_args`) → `tamper` with the raw folder → ingest (`ingest_args`) → sync.
/// Returns the raw and synced folders and the sync summary.
fn pipeline(
    tmp: &Path,
    sim_args: &str,
    ingest_args: &[&str],
    tamper: impl FnOnce(&Path),
) -> (PathBuf, PathBuf, String) {
    let (raw, data, synced) = (tmp.join("raw"), tmp.join("data"), tmp.join("synced"));
    let o = simulate(&raw, sim_args);
    assert!(o.status.success(), "{}", stderr(&o));
    tamper(&raw);
    let o = dyad(&[&["ingest", &p(&raw), "--out", &p(&data), "--quiet"], ingest_args].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dyad(&["sync", &p(&data), "--out", &p(&synced)]);
    assert!(o.status.success(), "{}", stderr(&o));
    (raw, synced, stdout(&o))
}

fn report(synced: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(synced.join("sync_report.json")).unwrap()).unwrap()
}

#[test]
fn offsets_within_one_sample_of_truth_for_every_session() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, synced, summary) = pipeline(tmp.path(), "--dyads 8 --sessions 1 --minutes 2", &[], |_| {});
    assert!(
        summary.contains("synced 8 sessions") && summary.contains("offset (s)"),
        "{summary}"
    );
    let check = python_check("check_sync.py", &[&raw, &synced]);
    assert!(check.contains("sync checks passed"), "{check}");
}

#[test]
fn sync_of_a_partly_bad_folder_uses_what_ingested() {
    let tmp = tempfile::tempdir().unwrap();
    // Break dyad 2's therapist log: its session cannot be synced, dyad 1's can.
    let (_, synced, _) = pipeline(
        tmp.path(),
        "--dyads 2 --sessions 1 --minutes 1",
        &["--keep-going"],
        |raw| {
            let bad = std::fs::read_dir(raw)
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|f| f.file_name().unwrap().to_string_lossy().starts_with("Therapist2"))
                .unwrap();
            std::fs::write(&bad, b"time, JointPositions_1\n0.0, 0.1\n").unwrap();
        },
    );
    let r = report(&synced);
    assert_eq!(r["sessions"].as_array().unwrap().len(), 1);
    assert!(
        r["skipped"][0].as_str().unwrap().contains("dyad 2 session 1"),
        "{r}"
    );
}

#[test]
fn sync_without_an_ingest_says_what_to_run() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dyad(&["sync", &p(tmp.path()), "--out", &p(&tmp.path().join("s"))]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("manifest.json") && stderr(&o).contains("dyad ingest"),
        "{}",
        stderr(&o)
    );
}

/// Without the therapist's stamps the network delay no longer cancels (~3.5 ms off); the
/// cross-correlation of the mirrored-joint springs must bring every session back within a sample.
#[test]
fn one_sided_stamps_are_refined_by_cross_correlation() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, synced, _) = pipeline(tmp.path(), "--dyads 8 --sessions 1 --minutes 2", &[], |raw| {
        for f in std::fs::read_dir(raw).unwrap().map(|e| e.unwrap().path()) {
            if !f.file_name().unwrap().to_string_lossy().starts_with("Therapist") {
                continue;
            }
            let text = std::fs::read_to_string(&f).unwrap();
            let header: Vec<&str> = text.lines().next().unwrap().split(',').map(str::trim).collect();
            let k = header
                .iter()
                .position(|h| *h == "TimeInteractionSubscription")
                .unwrap();
            let stripped: String = text
                .lines()
                .map(|l| {
                    let mut c: Vec<&str> = l.split(',').collect();
                    c.remove(k);
                    c.join(",") + "\n"
                })
                .collect();
            std::fs::write(&f, stripped).unwrap();
        }
    });
    for s in report(&synced)["sessions"].as_array().unwrap() {
        assert_eq!(s["stamps"], "patient_log_only");
        assert_eq!(s["residual_lag_applied"], true, "{s}");
    }
    let check = python_check("check_sync.py", &[&raw, &synced]);
    assert!(check.contains("sync checks passed"), "{check}");
}
