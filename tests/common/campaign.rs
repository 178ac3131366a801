//! What the fault campaigns of issue 19 share (`tests/faults.rs`, `tests/serve_workers.rs`):
//! the table they print — fault, what must hold, what held — and the checks behind its rows.

use super::{dyad, stderr, stdout};
use std::ffi::OsStr;
use std::path::Path;
use std::time::{Duration, Instant};

pub struct Row {
    pub fault: String,
    pub must: &'static str,
    pub held: String,
    pub ok: bool,
}

/// Pids of live processes whose command line mentions `needle` (an artifact folder: every job
/// of a run is `dyad job <artifacts>/staging/.../job.json`).
pub fn processes_mentioning(needle: &Path) -> Vec<u32> {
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
pub fn orphans_after(needle: &Path, within: Duration) -> Vec<u32> {
    let started = Instant::now();
    loop {
        let left = processes_mentioning(needle);
        if left.is_empty() || started.elapsed() > within {
            return left;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A run's table (`run`: an id or `latest`), its run number left out (a resumed run and a
/// fresh one differ there). `db` is what `--db` takes: a SQLite path or a PostgreSQL URL.
pub fn table_of(db: impl AsRef<OsStr>, run: &str) -> String {
    let db = db.as_ref().to_str().unwrap();
    let text = stdout(&dyad(&["table", run, "--db", db]));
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

/// The `N metric rows` line of `dyad status RUN`.
pub fn metric_rows(db: impl AsRef<OsStr>, run: &str) -> String {
    let db = db.as_ref().to_str().unwrap();
    let o = dyad(&["status", run, "--db", db]);
    stdout(&o)
        .lines()
        .find(|l| l.ends_with(" metric rows"))
        .map(str::to_owned)
        .unwrap_or_else(|| format!("no metric rows line: {}{}", stdout(&o), stderr(&o)))
}

/// Prints the table and fails naming every row that did not hold.
pub fn report(rows: &[Row]) {
    print_table(rows);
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
