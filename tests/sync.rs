//! simulate → ingest → sync on the real binary; the recovered clock offsets are checked
//! against truth.json by an independent reader (tests/python/check_sync.py).

mod common;

use common::*;

#[test]
fn offsets_within_one_sample_of_truth_for_every_session() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, data, synced) = (
        tmp.path().join("raw"),
        tmp.path().join("data"),
        tmp.path().join("synced"),
    );
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    let o = dyad(&[
        "simulate",
        "--out",
        &p(&raw),
        "--dyads",
        "8",
        "--sessions",
        "1",
        "--minutes",
        "2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dyad(&["ingest", &p(&raw), "--out", &p(&data), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = dyad(&["sync", &p(&data), "--out", &p(&synced)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = stdout(&o);
    assert!(
        summary.contains("synced 8 sessions") && summary.contains("offset (s)"),
        "{summary}"
    );
    let report = python_check("check_sync.py", &[&raw, &synced]);
    assert!(report.contains("sync checks passed"), "{report}");
}

#[test]
fn sync_of_a_partly_bad_folder_uses_what_ingested() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, data, synced) = (
        tmp.path().join("raw"),
        tmp.path().join("data"),
        tmp.path().join("synced"),
    );
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    assert!(dyad(&[
        "simulate",
        "--out",
        &p(&raw),
        "--dyads",
        "2",
        "--sessions",
        "1",
        "--minutes",
        "1",
        "--quiet"
    ])
    .status
    .success());
    // Break dyad 2's therapist log: its session cannot be synced, dyad 1's can.
    let bad = std::fs::read_dir(&raw)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|f| f.file_name().unwrap().to_string_lossy().starts_with("Therapist2"))
        .unwrap();
    std::fs::write(&bad, b"time, JointPositions_1\n0.0, 0.1\n").unwrap();
    let o = dyad(&["ingest", &p(&raw), "--out", &p(&data), "--keep-going", "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("JointPositions_2"), "{}", stderr(&o));
    let o = dyad(&["sync", &p(&data), "--out", &p(&synced), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(synced.join("sync_report.json")).unwrap()).unwrap();
    assert_eq!(report["sessions"].as_array().unwrap().len(), 1);
    assert!(report["skipped"][0]
        .as_str()
        .unwrap()
        .contains("dyad 2 session 1"));
}

#[test]
fn sync_without_an_ingest_says_what_to_run() {
    let tmp = tempfile::tempdir().unwrap();
    let o = dyad(&[
        "sync",
        tmp.path().to_str().unwrap(),
        "--out",
        tmp.path().join("s").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("manifest.json"), "{}", stderr(&o));
}
