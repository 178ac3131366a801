//! `dyad simulate` end to end: the real binary, real files, checked by independent readers.

mod common;

use common::*;

#[test]
fn same_arguments_give_byte_identical_files() {
    let tmp = tempfile::tempdir().unwrap();
    let args = "--dyads 2 --sessions 2 --minutes 1 --format both";
    let (a, b, c) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("c"));
    for dir in [&a, &b] {
        let o = simulate(dir, &format!("{args} --seed 11"));
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (fa, fb) = (folder_contents(&a), folder_contents(&b));
    assert_eq!(
        fa.len(),
        2 * 2 * 2 + 2 * 2 + 1,
        "CSV per exoskeleton and MCAP per session, plus truth.json"
    );
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs with the same arguments");
    }
    assert!(simulate(&c, &format!("{args} --seed 12")).status.success());
    let fc = folder_contents(&c);
    assert!(
        fa.iter().zip(&fc).any(|((_, x), (_, y))| x != y),
        "a different seed must change the data"
    );
}

#[test]
fn bad_arguments_fail_clearly_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    for (args, field) in [
        ("--dyads 0", "dyads"),
        ("--minutes -2", "minutes"),
        ("--sessions 0", "sessions"),
        ("--minutes 0", "minutes"),
    ] {
        let o = simulate(&out, args);
        assert!(!o.status.success(), "{args} must fail");
        let err = stderr(&o);
        assert!(
            err.contains(field) && err.contains("use "),
            "error must name `{field}` and the fix: {err}"
        );
        assert!(!out.exists(), "{args} must not create the output folder");
    }

    let busy = tmp.path().join("busy");
    std::fs::create_dir(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), b"keep me").unwrap();
    for extra in ["", "--overwrite"] {
        let o = simulate(&busy, &format!("--dyads 1 --minutes 1 {extra}"));
        assert!(!o.status.success());
        let err = stderr(&o);
        assert!(
            err.contains("notes.txt") && err.contains(busy.to_str().unwrap()),
            "{err}"
        );
        assert_eq!(
            folder_contents(&busy),
            vec![("notes.txt".to_string(), b"keep me".to_vec())]
        );
    }
}

#[test]
fn overwrite_replaces_only_a_previous_simulation() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    assert!(simulate(&out, "--dyads 2 --sessions 1 --minutes 1")
        .status
        .success());
    let again = simulate(&out, "--dyads 1 --sessions 1 --minutes 1");
    assert!(
        !again.status.success() && stderr(&again).contains("--overwrite"),
        "{}",
        stderr(&again)
    );
    let o = simulate(&out, "--dyads 1 --sessions 1 --minutes 1 --overwrite");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(folder_contents(&out).len(), 3, "the old dyad's files are gone");
}

#[test]
fn summary_reports_what_was_written() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sim");
    let o = dyad(&[
        "simulate",
        "--out",
        out.to_str().unwrap(),
        "--dyads",
        "1",
        "--sessions",
        "1",
        "--minutes",
        "1",
    ]);
    assert!(o.status.success());
    let text = stdout(&o);
    for needle in ["simulated 1 dyads", "files       3", "noise floor", "truth.json"] {
        assert!(text.contains(needle), "summary lacks {needle:?}:\n{text}");
    }
    assert!(stderr(&o).contains("1/1 sessions"), "progress goes to stderr");
}

/// The acceptance run: 8 dyads × 1 session × 2 min; every injected property is checked
/// against the files by an independent pandas/numpy reader (tests/python/check_sim.py).
#[test]
fn injected_properties_are_visible_in_the_files() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    let o = simulate(&out, "--dyads 8 --sessions 1 --minutes 2");
    assert!(o.status.success(), "{}", stderr(&o));
    let names: Vec<String> = folder_contents(&out).into_iter().map(|(n, _)| n).collect();
    assert_eq!(
        names.iter().filter(|n| n.ends_with(".csv")).count(),
        16,
        "{names:?}"
    );
    assert!(names.contains(&"truth.json".to_string()));
    let report = python_check("check_sim.py", &[&out]);
    assert!(report.contains("all simulator checks passed"), "{report}");
}

/// MCAP read back by Python's mcap + mcap-ros2-support equals the CSV rows, and the CDR bytes
/// equal that library's own encoding of the same messages.
#[test]
fn mcap_decodes_to_the_csv_rows() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("both");
    let o = simulate(&out, "--dyads 1 --sessions 1 --minutes 1 --format both");
    assert!(o.status.success(), "{}", stderr(&o));
    let report = python_check("check_mcap.py", &[&out]);
    assert!(report.contains("MCAP matches CSV"), "{report}");
}

#[test]
fn mcap_only_writes_no_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("m");
    assert!(simulate(&out, "--dyads 1 --sessions 2 --minutes 1 --format mcap")
        .status
        .success());
    let names: Vec<String> = folder_contents(&out).into_iter().map(|(n, _)| n).collect();
    assert_eq!(names.len(), 3, "{names:?}");
    assert_eq!(names.iter().filter(|n| n.ends_with(".mcap")).count(), 2);
    assert!(names.contains(&"truth.json".to_string()));
}
