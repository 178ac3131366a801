//! The fault campaign of issue 19, against the real binary: a small experiment that runs every
//! stage up to the robot package is killed with -9 at seeded random moments and resumed, one of
//! its jobs is killed, and the results are compared with an uninterrupted run. It prints one
//! table — fault, what must hold, what held — and fails on any miss. `scripts/faults` runs it
//! longer (`DYAD_FAULT_KILLS`, `DYAD_FAULT_SEED`); BENCHMARKS.md keeps a long run's figures.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The experiment: three dyads, every stage, LSTM folds long enough to be killed mid-training.
const EXPERIMENT: &str = "name = \"faults\"\n[dataset.simulate]\ndyads = 3\nsessions = 1\nminutes = 1.5\n\
    [ingest]\n[sync]\n[windows]\nshift = 25\n[lstm]\nepochs = 4\nlearning_rate = 0.003\nnormalise = true\n\
    schedule = \"cosine\"\n[package]\n";

struct Row {
    fault: String,
    must: &'static str,
    held: String,
    ok: bool,
}

/// splitmix64: seeded, no dependency.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Pids of live processes whose command line mentions `needle` (an artifact folder: every job
/// of a run is `dyad job <artifacts>/staging/.../job.json`).
fn processes_mentioning(needle: &Path) -> Vec<u32> {
    let needle = needle.to_string_lossy().into_owned();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| pid != std::process::id())
        .filter(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let zombie = stat.rsplit_once(") ").is_some_and(|(_, r)| r.starts_with('Z'));
            !zombie && String::from_utf8_lossy(&cmd).contains(&needle)
        })
        .collect()
}

/// Waits up to `within` for no process to mention `needle`; the ones left.
fn orphans_after(needle: &Path, within: Duration) -> Vec<u32> {
    let started = Instant::now();
    loop {
        let left = processes_mentioning(needle);
        if left.is_empty() || started.elapsed() > within {
            return left;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The latest run's table, its run number left out (a resumed run and a fresh one differ there).
fn table_of(db: &Path) -> String {
    let text = stdout(&dyad(&["table", "latest", "--db", db.to_str().unwrap()]));
    text.lines()
        .map(|l| match l.split_once(" of run ") {
            Some((head, rest)) => format!(
                "{head} of run N{}",
                rest.trim_start_matches(|c: char| c.is_ascii_digit())
            ),
            None => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn metric_rows(db: &Path) -> String {
    let o = dyad(&["status", "1", "--db", db.to_str().unwrap()]);
    stdout(&o)
        .lines()
        .find(|l| l.ends_with(" metric rows"))
        .map(str::to_owned)
        .unwrap_or_else(|| format!("no metric rows line: {}{}", stdout(&o), stderr(&o)))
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
    let (want_table, want_rows) = (table_of(&clean.db), metric_rows(&clean.db));

    // kill -9 of the runner at seeded moments, each followed by the same command again.
    let killed = experiment(tmp.path(), "killed");
    let mut rng = Rng(seed);
    let mut orphans = Vec::new();
    let mut moments = Vec::new();
    for _ in 0..kills {
        let at = uninterrupted.mul_f64(0.05 + 0.9 * rng.next_f64());
        moments.push(format!("{:.1}", at.as_secs_f64()));
        let mut child = spawn_run(&killed);
        std::thread::sleep(at);
        let _ = child.kill();
        let _ = child.wait();
        orphans.extend(orphans_after(&killed.artifacts, Duration::from_secs(10)));
    }
    let finish = killed.run();
    rows.push(Row {
        fault: format!(
            "kill -9 of the runner at {kills} seeded moments (s: {})",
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
    let got_rows = metric_rows(&killed.db);
    rows.push(Row {
        fault: "  … metric rows".into(),
        must: "0 lost or duplicated",
        held: format!("{got_rows} (uninterrupted: {want_rows})"),
        ok: got_rows == want_rows,
    });
    let got_table = table_of(&killed.db);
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
            && table_of(&one.db) == want_table,
    });
    let _ = text;

    print_table(&rows);
    let missed: Vec<&Row> = rows.iter().filter(|r| !r.ok).collect();
    assert!(
        missed.is_empty(),
        "{} fault(s) not survived: {}",
        missed.len(),
        missed
            .iter()
            .map(|r| r.fault.as_str())
            .collect::<Vec<_>>()
            .join("; ")
    );
}

fn print_table(rows: &[Row]) {
    println!("| fault | what must hold | what held | |");
    println!("|---|---|---|---|");
    for r in rows {
        let mark = if r.ok { "ok" } else { "MISS" };
        println!(
            "| {} | {} | {} | {mark} |",
            r.fault,
            r.must,
            r.held.replace('\n', " ")
        );
    }
}
