//! Sync into a folder that already holds an earlier sync: built beside it, swapped in only
//! when complete; a folder sync did not write is refused, never replaced.

mod common;

use common::*;
use dyad_formats::Role;
use dyad_ingest::sync::{sync, SyncOptions, SyncReport};
use dyad_ingest::{ingest, IngestError, IngestOptions};
use std::path::{Path, PathBuf};

/// An ingest of `dyads` (patient and therapist CSVs each) in `tmp/data`.
fn ingested(tmp: &Path, dyads: &[u32]) -> PathBuf {
    let raw = tmp.join(format!("raw{dyads:?}"));
    for &d in dyads {
        csv(&raw, d, Role::Patient);
        csv(&raw, d, Role::Therapist);
    }
    let data = tmp.join(format!("data{dyads:?}"));
    ingest(&raw, &data, &IngestOptions { keep_going: false }, &|_| {}).unwrap();
    data
}

fn run(data: &Path, out: &Path, rate_hz: f64) -> Result<SyncReport, IngestError> {
    let opts = SyncOptions {
        rate_hz,
        ..Default::default()
    };
    sync(data, out, &opts, &|_, _| {})
}

#[test]
fn a_failed_resync_leaves_the_earlier_output_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ingested(tmp.path(), &[1, 2]);
    let out = tmp.path().join("synced");
    assert_eq!(run(&data, &out, 250.0).unwrap().sessions.len(), 2);
    let (before, around) = (snapshot(&out), outputs(tmp.path()));
    // Dyad 1 syncs again (at another rate), dyad 2's patient stream is broken.
    let broken = data.join("dyad2_session1_patient.parquet");
    std::fs::write(&broken, b"not parquet").unwrap();
    let err = run(&data, &out, 333.0).unwrap_err();
    assert_eq!(err.file(), broken, "{err}");
    assert!(snapshot(&out) == before, "the earlier output changed");
    assert_eq!(
        outputs(tmp.path()),
        around,
        "nothing left beside the output folder"
    );
}

#[test]
fn a_resync_replaces_the_earlier_output_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("synced");
    run(&ingested(tmp.path(), &[1, 2]), &out, 333.0).unwrap();
    assert_eq!(
        names(&out),
        [
            "dyad1_session1.parquet",
            "dyad2_session1.parquet",
            "sync_report.json"
        ]
    );
    let around = outputs(tmp.path());
    let r = run(&ingested(tmp.path(), &[1]), &out, 250.0).unwrap();
    assert_eq!(r.sessions.len(), 1);
    assert_eq!(
        names(&out),
        ["dyad1_session1.parquet", "sync_report.json"],
        "dyad 2 of the earlier sync is gone"
    );
    let report = std::fs::read_to_string(out.join("sync_report.json")).unwrap();
    assert!(report.contains("\"rate_hz\": 250.0"), "{report}");
    assert_eq!(
        outputs(tmp.path()).len(),
        around.len() + 1,
        "only the new data folder"
    );
}

#[test]
fn a_folder_sync_did_not_write_is_refused_and_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let data = ingested(tmp.path(), &[1]);
    let out = tmp.path().join("mine");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let err = run(&data, &out, 333.0).unwrap_err().to_string();
    assert!(
        err.contains("notes.txt") && err.contains("holds no earlier sync"),
        "{err}"
    );
    assert_eq!(names(&out), ["notes.txt"]);

    // Nor the ingest folder it reads.
    let before = snapshot(&data);
    let err = run(&data, &data, 333.0).unwrap_err().to_string();
    assert!(err.contains("manifest.json"), "{err}");
    assert!(snapshot(&data) == before);

    // An earlier sync with a foreign file beside it.
    let synced = tmp.path().join("synced");
    run(&data, &synced, 333.0).unwrap();
    std::fs::write(synced.join("notes.txt"), "mine").unwrap();
    let err = run(&data, &synced, 333.0).unwrap_err().to_string();
    assert!(err.contains("notes.txt") && err.contains("move it away"), "{err}");
    assert!(synced.join("notes.txt").exists() && synced.join("sync_report.json").exists());
}
