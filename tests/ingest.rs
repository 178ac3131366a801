//! `dyad ingest` end to end on simulated logs and on real malformed files made from them.

mod common;

use common::*;
use std::path::{Path, PathBuf};

/// A 1-dyad, 1-session, 1-minute simulation (CSV, or both formats) in `dir`.
fn simulated(dir: &Path, format: &str) -> PathBuf {
    let raw = dir.join(format!("raw-{format}"));
    let o = simulate(
        &raw,
        &format!("--dyads 1 --sessions 1 --minutes 1 --format {format}"),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    raw
}

fn ingest(raw: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "ingest",
        raw.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    dyad(&args)
}

fn file_with(dir: &Path, prefix: &str) -> PathBuf {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .unwrap()
}

#[test]
fn simulated_csvs_ingest_and_match_their_source_in_pandas() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = simulated(tmp.path(), "csv");
    let out = tmp.path().join("data");
    let o = ingest(&raw, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(raw.join("truth.json")).unwrap()).unwrap();
    let streams = manifest["streams"].as_array().unwrap();
    assert_eq!(streams.len(), 2);
    let rows = &truth["dyads"][0]["sessions"][0]["rows"];
    for s in streams {
        let role = s["role"].as_str().unwrap();
        assert_eq!(s["dyad"], 1);
        assert_eq!(s["session"], 1);
        assert_eq!(s["duplicates_dropped"], rows[format!("{role}_duplicated")]);
        assert_eq!(s["rows_read"], rows[format!("{role}_written")]);
        assert_eq!(s["sha256"].as_str().unwrap().len(), 64);
        let rate = s["estimated_rate_hz"].as_f64().unwrap();
        assert!((318.0..334.0).contains(&rate), "{rate}");
    }
    python_check("check_parquet.py", &[&out]);
}

#[test]
fn columns_in_any_order_with_extras_give_the_same_parquet() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = simulated(tmp.path(), "csv");
    let shuffled = tmp.path().join("shuffled");
    std::fs::create_dir(&shuffled).unwrap();
    for path in [file_with(&raw, "Patient"), file_with(&raw, "Therapist")] {
        let text = std::fs::read_to_string(&path).unwrap();
        let mut out = String::new();
        for (i, line) in text.lines().enumerate() {
            let mut cells: Vec<&str> = line.split(',').collect();
            cells.reverse();
            let extra = if i == 0 {
                vec!["  Extra_A", " MotorCurrent_1"]
            } else {
                vec!["1", "x"]
            };
            out.push_str(&[extra, cells].concat().join(","));
            out.push('\n');
        }
        std::fs::write(shuffled.join(path.file_name().unwrap()), out).unwrap();
    }
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    assert!(ingest(&raw, &a, &[]).status.success());
    let o = ingest(&shuffled, &b, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    for role in ["patient", "therapist"] {
        let name = format!("dyad1_session1_{role}.parquet");
        assert!(std::fs::read(a.join(&name)).unwrap() != [0u8; 0]);
        // Same data; the metadata names a different source path, so compare via pandas.
        python_check("check_parquet.py", &[&b]);
    }
}

#[test]
fn mcap_from_python_ingests_to_the_same_parquet_as_the_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = simulated(tmp.path(), "csv");
    let mcap_dir = tmp.path().join("mcap");
    std::fs::create_dir(&mcap_dir).unwrap();
    let mcap = mcap_dir.join("Dyad1_Session1_04-03-2024_09-05-19.mcap");
    python_check(
        "mcap_from_csv.py",
        &[&file_with(&raw, "Patient"), &file_with(&raw, "Therapist"), &mcap],
    );
    let (a, b) = (tmp.path().join("from-csv"), tmp.path().join("from-mcap"));
    assert!(ingest(&raw, &a, &[]).status.success());
    let o = ingest(&mcap_dir, &b, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let compare = tmp.path().join("compare.py");
    std::fs::write(
        &compare,
        "import sys, pandas as pd\nfor r in ('patient', 'therapist'):\n    x = pd.read_parquet(f'{sys.argv[1]}/dyad1_session1_{r}.parquet')\n    y = pd.read_parquet(f'{sys.argv[2]}/dyad1_session1_{r}.parquet')\n    pd.testing.assert_frame_equal(x, y, check_exact=True)\nprint('identical')\n",
    )
    .unwrap();
    let out = std::process::Command::new(venv_python())
        .arg(&compare)
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}{}", stdout(&out), stderr(&out));
}

#[test]
fn simulator_mcap_ingests_like_its_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = simulated(tmp.path(), "mcap");
    let out = tmp.path().join("data");
    let o = ingest(&raw, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["streams"].as_array().unwrap().len(), 2);
    assert!(m["streams"]
        .as_array()
        .unwrap()
        .iter()
        .all(|s| s["format"] == "mcap" && s["missing_columns"].as_array().unwrap().is_empty()));
}

struct Bad {
    name: &'static str,
    file: PathBuf,
    /// Substrings the one error message must contain.
    expect: Vec<String>,
}

/// Real malformed files, one per failure the issue lists, each beside good logs.
fn malformed(tmp: &Path) -> (PathBuf, Vec<Bad>) {
    let raw = simulated(tmp, "csv");
    let both = simulated(tmp, "mcap");
    let good = file_with(&raw, "Patient");
    let text = std::fs::read_to_string(&good).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let dir = tmp.join("bad");
    std::fs::create_dir(&dir).unwrap();
    let mut bad = Vec::new();
    let mut write = |name: &'static str, file: &str, content: Vec<u8>, expect: Vec<String>| {
        let p = dir.join(file);
        std::fs::write(&p, content).unwrap();
        bad.push(Bad {
            name,
            file: p,
            expect,
        });
    };
    let with_line = |n: usize, f: &dyn Fn(&str) -> String| -> Vec<u8> {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[n - 1] = f(&l[n - 1]);
        (l.join("\n") + "\n").into_bytes()
    };
    let set_cell = |line: &str, col: usize, v: &str| {
        let mut c: Vec<&str> = line.split(',').collect();
        c[col] = v;
        c.join(",")
    };
    // Missing required column: drop JointVelocities_3 (column index 7) everywhere.
    let dropped: String = lines
        .iter()
        .map(|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c.remove(7);
            c.join(",") + "\n"
        })
        .collect();
    write(
        "missing column",
        "Patient2_X2_SRA_A_01-01-2024_10-00-00.csv",
        dropped.into_bytes(),
        vec![":1:".into(), "JointVelocities_3".into()],
    );
    write(
        "non-numeric",
        "Patient3_X2_SRA_A_01-01-2024_10-00-00.csv",
        with_line(500, &|l| set_cell(l, 2, "abc")),
        vec![":500:".into(), "JointPositions_2".into(), "\"abc\"".into()],
    );
    write(
        "NaN",
        "Patient4_X2_SRA_A_01-01-2024_10-00-00.csv",
        with_line(300, &|l| set_cell(l, 1, "nan")),
        vec![":300:".into(), "JointPositions_1".into(), "finite".into()],
    );
    write(
        "inf",
        "Patient5_X2_SRA_A_01-01-2024_10-00-00.csv",
        with_line(301, &|l| set_cell(l, 6, "inf")),
        vec![":301:".into(), "JointVelocities_2".into()],
    );
    write(
        "time backwards",
        "Patient6_X2_SRA_A_01-01-2024_10-00-00.csv",
        with_line(400, &|l| set_cell(l, 0, "0.5")),
        vec![":400:".into(), "backwards".into()],
    );
    let cut = text.len() - 40;
    write(
        "truncated last line",
        "Patient7_X2_SRA_A_01-01-2024_10-00-00.csv",
        text.as_bytes()[..cut].to_vec(),
        vec![format!(":{}:", lines.len()), "truncated".into()],
    );
    write(
        "empty",
        "Patient8_X2_SRA_A_01-01-2024_10-00-00.csv",
        Vec::new(),
        vec!["empty".into()],
    );
    write(
        "unknown name",
        "session_notes.csv",
        text.as_bytes()[..2000].to_vec(),
        vec!["session_notes.csv".into(), "rename".into()],
    );
    let mcap = std::fs::read(file_with(&both, "Dyad1")).unwrap();
    let mut corrupt = mcap.clone();
    let mid = corrupt.len() / 2;
    corrupt[mid..mid + 64].iter_mut().for_each(|b| *b ^= 0xA5);
    write(
        "corrupted MCAP",
        "Dyad9_Session1_01-01-2024_10-00-00.mcap",
        corrupt,
        vec!["MCAP".into()],
    );
    write(
        "truncated MCAP",
        "Dyad11_Session1_01-01-2024_10-00-00.mcap",
        mcap[..mcap.len() / 3].to_vec(),
        vec!["MCAP".into()],
    );
    (raw, bad)
}

#[test]
fn every_malformed_file_fails_with_one_message_naming_file_line_and_column() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, bad) = malformed(tmp.path());
    for b in &bad {
        let dir = tmp.path().join(format!("only-{}", b.name.replace(' ', "-")));
        std::fs::create_dir(&dir).unwrap();
        for good in std::fs::read_dir(&raw).unwrap() {
            let good = good.unwrap().path();
            if good.extension().is_some_and(|e| e == "csv") {
                std::fs::copy(&good, dir.join(good.file_name().unwrap())).unwrap();
            }
        }
        std::fs::copy(&b.file, dir.join(b.file.file_name().unwrap())).unwrap();
        let out = tmp.path().join(format!("out-{}", b.name.replace(' ', "-")));
        let o = ingest(&dir, &out, &[]);
        let err = stderr(&o);
        assert!(!o.status.success(), "{}: must fail", b.name);
        assert!(!err.contains("panicked"), "{}: panicked: {err}", b.name);
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{}: one message, got:\n{err}",
            b.name
        );
        let file_name = b.file.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            err.contains(&file_name),
            "{}: message must name the file: {err}",
            b.name
        );
        for e in &b.expect {
            assert!(err.contains(e.as_str()), "{}: message lacks {e:?}: {err}", b.name);
        }
        let left: Vec<_> = std::fs::read_dir(&out)
            .map(|d| d.map(|e| e.unwrap().file_name()).collect())
            .unwrap_or_default();
        assert!(
            left.is_empty(),
            "{}: nothing may stay in the output, found {left:?}",
            b.name
        );
    }
}

#[test]
fn keep_going_ingests_the_good_files_and_lists_the_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let (raw, bad) = malformed(tmp.path());
    let mixed = tmp.path().join("mixed");
    std::fs::create_dir(&mixed).unwrap();
    for f in std::fs::read_dir(&raw)
        .unwrap()
        .map(|e| e.unwrap().path())
        .chain(bad.iter().map(|b| b.file.clone()))
    {
        std::fs::copy(&f, mixed.join(f.file_name().unwrap())).unwrap();
    }
    let out = tmp.path().join("data");
    let o = ingest(&mixed, &out, &["--keep-going"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        m["streams"].as_array().unwrap().len(),
        2,
        "the good patient and therapist logs"
    );
    let failed: Vec<String> = m["failures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["source"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(failed.len(), bad.len(), "{failed:?}");
    for b in &bad {
        assert!(
            failed
                .iter()
                .any(|f| f.ends_with(&*b.file.file_name().unwrap().to_string_lossy())),
            "{} not listed",
            b.name
        );
    }
    let parquet = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "parquet")
        })
        .count();
    assert_eq!(parquet, 2);
    python_check("check_parquet.py", &[&out]);
}

#[test]
fn reingest_replaces_an_earlier_ingest_but_not_foreign_files() {
    let tmp = tempfile::tempdir().unwrap();
    let raw = simulated(tmp.path(), "csv");
    let out = tmp.path().join("data");
    assert!(ingest(&raw, &out, &[]).status.success());
    std::fs::write(
        out.join(".partial-dyad1_session1_patient.parquet"),
        b"left by a crash",
    )
    .unwrap();
    let again = ingest(&raw, &out, &[]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert!(!out.join(".partial-dyad1_session1_patient.parquet").exists());
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    let refused = ingest(&raw, &out, &[]);
    assert!(
        !refused.status.success() && stderr(&refused).contains("notes.txt"),
        "{}",
        stderr(&refused)
    );
    assert!(out.join("notes.txt").exists());
    assert!(
        out.join("manifest.json").exists(),
        "nothing is removed when the folder is refused"
    );
}
