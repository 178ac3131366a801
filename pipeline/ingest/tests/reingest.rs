//! Ingest into a folder that already holds an earlier ingest: the new output is built beside
//! the old one and swapped in only when complete, and two sources of one stream are refused
//! before anything is converted.

mod common;

use common::*;
use dyad_formats::Role;
use dyad_ingest::{ingest, IngestOptions, IngestProgress, Manifest};
use std::path::Path;
use std::sync::Mutex;

fn run(
    raw: &Path,
    out: &Path,
    keep_going: bool,
) -> (Result<Manifest, dyad_ingest::IngestError>, Vec<IngestProgress>) {
    let seen = Mutex::new(Vec::new());
    let r = ingest(raw, out, &IngestOptions { keep_going }, &|p| {
        seen.lock().unwrap().push(p)
    });
    (r, seen.into_inner().unwrap())
}

/// `tmp/old` holds a good ingest of dyad 1 (patient and therapist CSVs) and dyad 2.
fn earlier_output(tmp: &Path) -> std::path::PathBuf {
    let raw = tmp.join("raw-old");
    for dyad in [1, 2] {
        csv(&raw, dyad, Role::Patient);
        csv(&raw, dyad, Role::Therapist);
    }
    let out = tmp.join("data");
    run(&raw, &out, false).0.unwrap();
    assert_eq!(names(&out).len(), 5, "{:?}", names(&out));
    out
}

#[test]
fn a_failed_reingest_leaves_the_earlier_output_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let out = earlier_output(tmp.path());
    let (before, around) = (snapshot(&out), outputs(tmp.path()));
    // The second file (by name) is corrupt.
    let raw = tmp.path().join("raw-new");
    csv(&raw, 1, Role::Patient);
    let bad = corrupt_csv(&raw, 1, Role::Therapist);
    let err = run(&raw, &out, false).0.unwrap_err();
    assert_eq!(err.file(), bad, "{err}");
    assert!(
        snapshot(&out) == before,
        "the earlier output changed: now {:?}",
        names(&out)
    );
    assert_eq!(
        outputs(tmp.path()),
        around,
        "nothing left beside the output folder"
    );
}

#[test]
fn a_reingest_replaces_the_earlier_output_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let out = earlier_output(tmp.path());
    let around = outputs(tmp.path());
    let raw = tmp.path().join("raw-new");
    csv(&raw, 1, Role::Patient);
    csv(&raw, 1, Role::Therapist);
    let m = run(&raw, &out, false).0.unwrap();
    assert_eq!(m.streams.len(), 2);
    assert_eq!(
        names(&out),
        [
            "dyad1_session1_patient.parquet",
            "dyad1_session1_therapist.parquet",
            "manifest.json"
        ],
        "dyad 2 of the earlier ingest is gone"
    );
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("raw-new"), "{manifest}");
    assert_eq!(outputs(tmp.path()), around);
}

#[test]
fn keep_going_swaps_in_the_good_files_and_lists_the_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let out = earlier_output(tmp.path());
    let around = outputs(tmp.path());
    let raw = tmp.path().join("raw-new");
    csv(&raw, 1, Role::Patient);
    let bad = corrupt_csv(&raw, 1, Role::Therapist);
    let m = run(&raw, &out, true).0.unwrap();
    assert_eq!(m.streams.len(), 1);
    assert_eq!(m.failures.len(), 1);
    assert_eq!(m.failures[0].source, bad);
    assert!(m.failures[0].error.contains("oops"), "{}", m.failures[0].error);
    assert_eq!(names(&out), ["dyad1_session1_patient.parquet", "manifest.json"]);
    assert_eq!(outputs(tmp.path()), around);
}

#[test]
fn a_folder_with_foreign_files_is_refused_and_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let out = earlier_output(tmp.path());
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let before = snapshot(&out);
    let raw = tmp.path().join("raw-new");
    csv(&raw, 1, Role::Patient);
    let (r, progress) = run(&raw, &out, false);
    let err = r.unwrap_err().to_string();
    assert!(err.contains("notes.txt") && err.contains("move it away"), "{err}");
    assert!(progress.is_empty(), "refused before converting");
    assert!(snapshot(&out) == before);

    let other = tmp.path().join("other");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("a.parquet"), "not ours").unwrap();
    let err = run(&raw, &other, false).0.unwrap_err().to_string();
    assert!(err.contains("holds no earlier ingest"), "{err}");
    assert_eq!(names(&other), ["a.parquet"]);
}

#[test]
fn every_duplicate_stream_is_refused_before_anything_is_converted() {
    let tmp = tempfile::tempdir().unwrap();
    let out = earlier_output(tmp.path());
    let (before, around) = (snapshot(&out), outputs(tmp.path()));
    let raw = tmp.path().join("raw-new");
    let p = csv(&raw, 1, Role::Patient);
    let t = csv(&raw, 1, Role::Therapist);
    let session = session_mcap(&raw, 1, &Role::ALL, &[], true);
    let (r, progress) = run(&raw, &out, false);
    let err = r.unwrap_err().to_string();
    for (csv, role) in [(&p, "patient"), (&t, "therapist")] {
        let named = |f: &Path| err.contains(&*f.to_string_lossy());
        assert!(
            named(csv) && named(&session) && err.contains(role),
            "{role}: {err}"
        );
    }
    assert!(progress.is_empty(), "converted {} files first", progress.len());
    assert!(
        snapshot(&out) == before,
        "the earlier output changed: now {:?}",
        names(&out)
    );
    assert_eq!(outputs(tmp.path()), around);

    // Into a new folder: it gets nothing.
    let fresh = tmp.path().join("fresh");
    assert!(run(&raw, &fresh, false).0.is_err());
    assert!(!fresh.exists() || names(&fresh).is_empty());
    assert_eq!(outputs(tmp.path()), around);
}

#[test]
fn keep_going_converts_the_first_source_of_a_duplicated_stream_only() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let p = csv(&raw, 1, Role::Patient);
    let t = csv(&raw, 1, Role::Therapist);
    // Patient only, though it declares a therapist channel that never got a message.
    let session = session_mcap(&raw, 1, &[Role::Patient], &[Role::Therapist], true);
    let out = tmp.path().join("data");
    let (r, progress) = run(&raw, &out, true);
    let m = r.unwrap();
    let sources: Vec<(&str, &Path)> = m.streams.iter().map(|s| (s.role, s.source.as_path())).collect();
    assert_eq!(
        sources,
        [("patient", session.as_path()), ("therapist", t.as_path())]
    );
    assert_eq!(m.failures.len(), 1, "{:?}", m.failures);
    assert_eq!(m.failures[0].source, p);
    assert!(
        m.failures[0].error.contains(&*session.to_string_lossy()),
        "{}",
        m.failures[0].error
    );
    assert_eq!(progress.len(), 2, "the patient CSV is not converted");
    assert!(progress.iter().all(|e| e.total == 2));
}

#[test]
fn a_session_mcap_without_a_summary_is_scanned_for_its_robots() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    let t = csv(&raw, 1, Role::Therapist);
    let session = session_mcap(&raw, 1, &Role::ALL, &[], false);
    let (r, progress) = run(&raw, &tmp.path().join("data"), false);
    let err = r.unwrap_err();
    assert!(
        matches!(
            err,
            dyad_ingest::IngestError::DuplicateStream {
                role: "therapist",
                ..
            }
        ),
        "{err}"
    );
    let text = err.to_string();
    assert!(
        text.contains(&*t.to_string_lossy()) && text.contains(&*session.to_string_lossy()),
        "{text}"
    );
    assert!(progress.is_empty());

    // Alone it ingests both robots.
    std::fs::remove_file(&t).unwrap();
    let m = run(&raw, &tmp.path().join("data"), false).0.unwrap();
    assert_eq!(m.streams.len(), 2);
}
