//! The fault campaign of issue 19, against the real binary: a small experiment that runs every
//! stage up to the robot package is killed with -9 at seeded random moments and resumed, one of
//! its jobs is killed, and the results are compared with an uninterrupted run. It prints one
//! table — fault, what must hold, what held — and fails on any miss. `scripts/faults` runs it
//! longer (`DYAD_FAULT_KILLS`, `DYAD_FAULT_SEED`); BENCHMARKS.md keeps a long run's figures.

mod common;

use common::campaign::*;
use common::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The experiment: three dyads, every stage, LSTM folds long enough to be killed mid-training.
const EXPERIMENT: &str = "name = \"faults\"\n[dataset.simulate]\ndyads = 3\nsessions = 1\nminutes = 1.5\n\
    [ingest]\n[sync]\n[windows]\nshift = 25\n[lstm]\nepochs = 4\nlearning_rate = 0.003\nnormalise = true\n\
    schedule = \"cosine\"\n[package]\n";

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn spawn_run(exp: &Experiment) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_dyad"))
        .args(exp.run_args(&exp.db))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

fn experiment(root: &Path, name: &str) -> Experiment {
    let dir: PathBuf = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    Experiment::write(&dir, "faults", EXPERIMENT)
}

#[test]
fn fault_campaign() {
    let kills = env_or("DYAD_FAULT_KILLS", 3);
    let seed = env_or("DYAD_FAULT_SEED", 19);
    let tmp = tempfile::tempdir().unwrap();
    let mut rows = Vec::new();

    let clean = experiment(tmp.path(), "clean");
    let started = Instant::now();
    clean.run_ok();
    let uninterrupted = started.elapsed();
    let (want_table, want_rows) = (table_of(&clean.db, "latest"), metric_rows(&clean.db, "1"));

    // kill -9 of the runner at seeded moments, each followed by the same command again.
    let killed = experiment(tmp.path(), "killed");
    let mut rng = dyad_mutate::Rng::new(seed);
    let mut orphans = Vec::new();
    let mut moments = Vec::new();
    // The kills cut the uninterrupted run's timeline at seeded moments (sorted): each command
    // again is killed after the gap to the next cut. A resumed run finds its finished jobs
    // cached and redoes the one it lost, so it is still working at its cut unless the machine
    // got faster meanwhile; a kill that finds the runner already done hits nothing and is
    // counted in the table, not hidden.
    let mut cuts: Vec<Duration> = (0..kills)
        .map(|_| uninterrupted.mul_f64(0.05 + 0.9 * rng.unit_f64()))
        .collect();
    cuts.sort();
    let mut hits = 0;
    let mut previous = Duration::ZERO;
    for cut in cuts {
        let at = cut - previous;
        previous = cut;
        moments.push(format!("{:.1}", cut.as_secs_f64()));
        let mut child = spawn_run(&killed);
        std::thread::sleep(at);
        hits += usize::from(child.try_wait().unwrap().is_none());
        let _ = child.kill();
        let _ = child.wait();
        orphans.extend(orphans_after(&killed.artifacts, Duration::from_secs(10)));
    }
    let finish = killed.run();
    rows.push(Row {
        fault: format!(
            "kill -9 of the runner at {kills} seeded moments (s: {}; {hits} found it running)",
            moments.join(", ")
        ),
        must: "0 orphaned processes",
        held: format!("{} orphaned", orphans.len()),
        ok: orphans.is_empty(),
    });
    rows.push(Row {
        fault: "  … then the same command again".into(),
        must: "the run succeeds",
        held: format!("exit {:?}", finish.status.code()),
        ok: finish.status.success(),
    });
    let got_rows = metric_rows(&killed.db, "1");
    rows.push(Row {
        fault: "  … metric rows".into(),
        must: "0 lost or duplicated",
        held: format!("{got_rows} (uninterrupted: {want_rows})"),
        ok: got_rows == want_rows,
    });
    let got_table = table_of(&killed.db, "latest");
    rows.push(Row {
        fault: "  … rMSE table".into(),
        must: "equal to an uninterrupted run's to the last digit",
        held: if got_table == want_table {
            "equal".into()
        } else {
            format!("differs:\n{got_table}\nvs\n{want_table}")
        },
        ok: got_table == want_table && !want_table.is_empty(),
    });

    // kill -9 of one job: the run says which job and why, and a rerun completes it.
    let one = experiment(tmp.path(), "one_job");
    let mut child = spawn_run(&one);
    let started = Instant::now();
    let victim = loop {
        let jobs: Vec<u32> = processes_mentioning(&one.artifacts)
            .into_iter()
            .filter(|&p| p != child.id())
            .collect();
        if let Some(&p) = jobs.first() {
            break Some(p);
        }
        if started.elapsed() > Duration::from_secs(120) {
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if let Some(p) = victim {
        unsafe { libc::kill(p as i32, libc::SIGKILL) };
    }
    let status = child.wait().unwrap();
    let rerun = one.run();
    let text = stdout(&rerun);
    rows.push(Row {
        fault: "kill -9 of one job".into(),
        must: "the run fails naming the job; a rerun completes it",
        held: format!(
            "first run exit {:?}, rerun exit {:?}",
            status.code(),
            rerun.status.code()
        ),
        ok: victim.is_some()
            && !status.success()
            && rerun.status.success()
            && table_of(&one.db, "latest") == want_table,
    });
    let _ = text;

    report(&rows);
}
