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
    let db = artifacts.with_extension("sqlite");
    dyad(&[
        "run",
        exp.to_str().unwrap(),
        "--artifacts",
        artifacts.to_str().unwrap(),
        "--db",
        db.to_str().unwrap(),
    ])
}

fn metric_rows(db: &Path, run: i64) -> usize {
    let o = dyad(&["status", &run.to_string(), "--db", db.to_str().unwrap()]);
    let text = stdout(&o);
    text.lines()
        .find_map(|l| l.strip_suffix(" metric rows"))
        .unwrap_or_else(|| panic!("{text}{}", stderr(&o)))
        .parse()
        .unwrap()
}

/// kill -9 the runner while a job runs, then run the same command again: finished jobs are not
/// re-executed, the run completes, and the metric rows equal those of an uninterrupted run.
#[test]
fn a_killed_runner_resumes_without_losing_or_duplicating_metrics() {
    use std::io::BufRead;
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(
        tmp.path(),
        "resume",
        "name = \"resume\"\n[dataset.simulate]\ndyads = 4\nsessions = 1\nminutes = 3.0\n[ingest]\n[sync]\n",
    );
    let db = exp.db.clone();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dyad"))
        .args(exp.run_args(&db))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut seen = Vec::new();
    for line in std::io::BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        let done = line.trim_start().starts_with("simulate") && line.contains("done");
        seen.push(line);
        if done {
            break;
        }
    }
    child.kill().unwrap(); // SIGKILL, while ingest runs
    child.wait().unwrap();
    assert!(
        seen.iter().any(|l| l.contains("simulate") && l.contains("done")),
        "{seen:?}"
    );

    let o = exp.run();
    let text = stdout(&o);
    assert!(o.status.success(), "{text}{}", stderr(&o));
    assert!(text.contains("resuming an interrupted run"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.trim_start().starts_with("simulate") && l.contains("cached")),
        "simulate must not run again: {text}"
    );
    let status = stdout(&dyad(&["status", "--db", db.to_str().unwrap()]));
    let runs: Vec<Vec<&str>> = status
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(runs.len(), 1, "one run: {status}");
    assert_eq!(
        (runs[0][1], runs[0][2], runs[0][8]),
        ("resume", "succeeded", "1"),
        "resumed once: {status}"
    );

    // The same experiment uninterrupted (all cached now) in a fresh database: same metric rows.
    let fresh_db = tmp.path().join("fresh.sqlite");
    assert!(exp.run_into(&fresh_db).status.success());
    let resumed = metric_rows(&db, 1);
    assert!(resumed > 0);
    assert_eq!(
        resumed,
        metric_rows(&fresh_db, 1),
        "no metric row lost or duplicated"
    );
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
        out.contains("ingest") && out.contains("FAILED: exit code 1"),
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

fn db_args<'a>(db: &'a Path, art: &'a Path) -> [&'a str; 4] {
    ["--db", db.to_str().unwrap(), "--artifacts", art.to_str().unwrap()]
}

#[test]
fn queued_runs_are_taken_in_order_by_a_worker() {
    let tmp = tempfile::tempdir().unwrap();
    let (art, db) = (tmp.path().join("artifacts"), tmp.path().join("runs.sqlite"));
    let first = write_experiment(tmp.path(), 333.0);
    let second = tmp.path().join("second.toml");
    std::fs::write(
        &second,
        "name = \"second\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[ingest]\n",
    )
    .unwrap();
    for exp in [&first, &second] {
        let mut args = vec!["queue", exp.to_str().unwrap()];
        args.extend(db_args(&db, &art));
        let o = dyad(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(stdout(&o).contains("queued run"), "{}", stdout(&o));
    }
    let o = dyad(&["status", "--db", db.to_str().unwrap()]);
    assert_eq!(stdout(&o).matches(" queued ").count(), 2, "{}", stdout(&o));
    let mut args = vec!["worker", "--exit-when-empty"];
    args.extend(db_args(&db, &art));
    let o = dyad(&args);
    let text = stdout(&o);
    assert!(o.status.success(), "{text}{}", stderr(&o));
    let (a, b) = (
        text.find("run 1 of tiny").unwrap(),
        text.find("run 2 of second").unwrap(),
    );
    assert!(a < b, "queue order: {text}");
    assert!(text.contains("2 runs succeeded, 0 failed"), "{text}");
    // The second run reuses the first one's simulate and ingest artifacts.
    assert!(text.contains("0 executed, 2 cached"), "{text}");
    let o = dyad(&["status", "--db", db.to_str().unwrap()]);
    assert_eq!(stdout(&o).matches(" succeeded ").count(), 2, "{}", stdout(&o));
    // Provenance and artifacts are recorded for a queued run too.
    let o = dyad(&["status", "2", "--db", db.to_str().unwrap()]);
    let text = stdout(&o);
    assert!(text.contains("2 artifacts"), "{text}");
    assert!(text.contains("dataset: 4 raw files, manifest sha256 "), "{text}");
}

#[test]
fn a_queued_experiment_is_validated_before_it_is_queued() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = tmp.path().join("typo.toml");
    std::fs::write(
        &exp,
        "name = \"t\"\n[dataset.simulate]\ndyads = 0\nsessions = 1\nminutes = 1.0\n",
    )
    .unwrap();
    let db = tmp.path().join("runs.sqlite");
    let o = dyad(&["queue", exp.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("dataset.simulate.dyads"), "{}", stderr(&o));
    assert!(!db.exists(), "nothing is queued, no database made");
}

/// Two other processes read the database (runs, one run's jobs and metrics) again and again
/// while the runner writes it: every read succeeds and the run completes.
#[test]
fn readers_in_other_processes_never_block_or_break_the_runner() {
    let tmp = tempfile::tempdir().unwrap();
    let (art, db) = (tmp.path().join("artifacts"), tmp.path().join("runs.sqlite"));
    let exp = tmp.path().join("busy.toml");
    std::fs::write(
        &exp,
        "name = \"busy\"\n[dataset.simulate]\ndyads = 4\nsessions = 1\nminutes = 2.0\n[ingest]\n[sync]\n",
    )
    .unwrap();
    let mut args = vec!["run", exp.to_str().unwrap()];
    args.extend(db_args(&db, &art));
    let runner = std::process::Command::new(env!("CARGO_BIN_EXE_dyad"))
        .args(&args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    while !db.exists() {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let readers: Vec<_> = [vec!["status"], vec!["status", "1"]]
        .into_iter()
        .map(|extra| {
            let (db, done) = (db.clone(), done.clone());
            std::thread::spawn(move || {
                let mut reads = 0;
                while !done.load(std::sync::atomic::Ordering::SeqCst) {
                    let mut args = extra.clone();
                    args.extend(["--db", db.to_str().unwrap()]);
                    let o = dyad(&args);
                    let err = stderr(&o);
                    // Before the runner's first commit the run may not exist yet.
                    assert!(
                        o.status.success() || err.contains("run 1 not found"),
                        "read failed: {err}"
                    );
                    reads += 1;
                }
                reads
            })
        })
        .collect();
    let out = runner.wait_with_output().unwrap();
    done.store(true, std::sync::atomic::Ordering::SeqCst);
    let reads: Vec<usize> = readers.into_iter().map(|r| r.join().unwrap()).collect();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        reads.iter().all(|&n| n >= 3),
        "reads while the runner wrote: {reads:?}"
    );
    let o = dyad(&["status", "1", "--db", db.to_str().unwrap()]);
    assert!(stdout(&o).contains("succeeded"), "{}", stdout(&o));
}
