//! `dyad run`: stages as child-process jobs with a content-hash cache (the real binary).

mod common;

use common::*;
use std::path::Path;

fn write_experiment(dir: &Path, rate_hz: f64) -> std::path::PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(
        &path,
        format!("name = \"tiny\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[ingest]\n[sync]\nrate_hz = {rate_hz:.1}\n"),
    )
    .unwrap();
    path
}

fn run(exp: &Path, artifacts: &Path) -> std::process::Output {
    dyad(&[
        "run",
        exp.to_str().unwrap(),
        "--artifacts",
        artifacts.to_str().unwrap(),
    ])
}

#[test]
fn reruns_are_cached_and_a_changed_stage_recomputes_only_itself_and_dependants() {
    let tmp = tempfile::tempdir().unwrap();
    let art = tmp.path().join("artifacts");
    let exp = write_experiment(tmp.path(), 333.0);
    let first = run(&exp, &art);
    assert!(first.status.success(), "{}{}", stdout(&first), stderr(&first));
    assert!(
        stdout(&first).contains("3 executed, 0 cached"),
        "{}",
        stdout(&first)
    );
    let again = run(&exp, &art);
    assert!(
        stdout(&again).contains("0 executed, 3 cached"),
        "{}",
        stdout(&again)
    );
    let exp = write_experiment(tmp.path(), 250.0);
    let changed = run(&exp, &art);
    let text = stdout(&changed);
    assert!(
        changed.status.success() && text.contains("1 executed, 2 cached"),
        "{text}"
    );
    assert!(
        text.lines()
            .any(|l| l.trim_start().starts_with("sync") && l.contains("done")),
        "{text}"
    );
    // No staging leftovers once everything finished.
    assert_eq!(std::fs::read_dir(art.join("staging")).unwrap().count(), 0);
}

#[test]
fn a_failing_job_is_reported_and_its_dependants_skipped() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = tmp.path().join("raw");
    std::fs::create_dir(&raw).unwrap();
    std::fs::write(
        raw.join("Patient1_X2_SRA_A_01-01-2024_10-00-00.csv"),
        "time, JointPositions_1\n0.0, 0.1\n",
    )
    .unwrap();
    let exp = tmp.path().join("bad.toml");
    std::fs::write(
        &exp,
        "name = \"bad\"\n[dataset]\nraw = \"raw\"\n[ingest]\n[sync]\n",
    )
    .unwrap();
    let o = run(&exp, &tmp.path().join("artifacts"));
    assert!(!o.status.success());
    let (out, err) = (stdout(&o), stderr(&o));
    assert!(
        out.contains("ingest") && out.contains("FAILED (exit code 1)"),
        "{out}"
    );
    assert!(out.contains("skipped: ingest did not succeed"), "{out}");
    assert!(
        err.contains("JointPositions_2") && err.contains("did not complete"),
        "stderr tail kept: {err}"
    );
}

#[test]
fn a_bad_experiment_file_fails_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = tmp.path().join("typo.toml");
    std::fs::write(
        &exp,
        "name = \"t\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[sync]\nrate = 3\n",
    )
    .unwrap();
    let art = tmp.path().join("artifacts");
    let started = std::time::Instant::now();
    let o = run(&exp, &art);
    assert!(!o.status.success() && started.elapsed().as_secs_f64() < 2.0);
    assert!(
        stderr(&o).contains("typo.toml") && stderr(&o).contains("rate"),
        "{}",
        stderr(&o)
    );
    assert!(!art.exists(), "nothing ran");
}
