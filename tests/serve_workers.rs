//! Issue 19's fault campaign, server side: the real `dyad serve --workers 2` on a fresh store,
//! once per backend under test (SQLite always, PostgreSQL when `DYAD_TEST_POSTGRES_URL` names a
//! server; required where `DYAD_REQUIRE_POSTGRES=1`, as in CI), with four runs queued at once
//! over HTTP: two of one small experiment, which race for the same cache keys, and two with
//! other seeds. Each run is compared with a solo `dyad run` of its experiment on a fresh store.
//! It prints one table — fault, what must hold, what held — and fails on any miss.

mod common;

use common::campaign::*;
use common::server::{serve_on, Server};
use common::*;
use dyad_store::testing::{backends, Backend};
use dyad_store::DbLocation;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

/// The seeds of the four runs, in the order they are queued: the first two are the same
/// experiment, so both workers take one of them and they race for every key.
const SEEDS: [u64; 4] = [1, 1, 2, 3];

/// Small enough for seconds a run: two dyads, one minute, the all-dyads LSTM fold and evaluate.
fn experiment(seed: u64) -> String {
    format!(
        "name = \"workers\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\nseed = {seed}\n\
         [ingest]\n[sync]\n[windows]\nshift = 25\n[lstm]\nepochs = 2\nleave_one_out = false\n"
    )
}

/// What a solo run of one seed gives: its table and its metric rows.
struct Solo {
    table: String,
    metric_rows: String,
}

/// One solo run per seed, each on a fresh store of its own (so they run side by side).
fn solo_runs(root: &Path) -> BTreeMap<u64, Solo> {
    let seeds: std::collections::BTreeSet<u64> = SEEDS.into_iter().collect();
    std::thread::scope(|s| {
        let runs: Vec<_> = seeds
            .iter()
            .map(|&seed| (seed, s.spawn(move || solo_run(root, seed))))
            .collect();
        runs.into_iter()
            .map(|(seed, run)| (seed, run.join().unwrap()))
            .collect()
    })
}

fn solo_run(root: &Path, seed: u64) -> Solo {
    let dir = root.join(format!("solo_{seed}"));
    std::fs::create_dir_all(&dir).unwrap();
    let exp = Experiment::write(&dir, "workers", &experiment(seed));
    exp.run_ok();
    Solo {
        table: table_of(&exp.db, "latest"),
        metric_rows: metric_rows(&exp.db, "1"),
    }
}

/// What `--db` takes for a test store: its SQLite path or its PostgreSQL URL as is.
fn db_arg(location: &DbLocation) -> String {
    match location {
        DbLocation::Sqlite(path) => path.display().to_string(),
        DbLocation::Postgres(url) => url.to_string(),
    }
}

/// When a run was running, from the store's times: its first job's start (a cached job has only
/// an end) to the run's end. The times are ISO text of one form, so they sort as text.
fn running_interval(run: &Value) -> (String, String) {
    let start = run["job_list"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|j| j["started_at"].as_str().or(j["finished_at"].as_str()))
        .min()
        .unwrap_or_default()
        .to_string();
    (start, run["finished_at"].as_str().unwrap_or_default().to_string())
}

/// The most runs running at one moment.
fn most_at_once(intervals: &[(String, String)]) -> usize {
    let mut events: Vec<(&str, i32)> = intervals
        .iter()
        .flat_map(|(s, e)| [(s.as_str(), 1), (e.as_str(), -1)])
        .collect();
    // At one instant an end comes before a start: touching is not overlapping.
    events.sort();
    let (mut now, mut most) = (0, 0);
    for (_, step) in events {
        now += step;
        most = most.max(now);
    }
    most as usize
}

fn overlap(a: &(String, String), b: &(String, String)) -> bool {
    a.0 < b.1 && b.0 < a.1
}

fn cache_keys(run: &Value) -> Vec<String> {
    let mut keys: Vec<String> = run["job_list"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["cache_key"].as_str().unwrap_or_default().to_string())
        .collect();
    keys.sort();
    keys
}

/// Every file or folder under `dir` whose name is a crash-safe write's temporary.
fn temporaries(dir: &Path) -> Vec<String> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if dyad_files::is_temporary(&name) {
            found.push(entry.path().display().to_string());
        }
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            found.extend(temporaries(&entry.path()));
        }
    }
    found
}

fn queue(server: &Server, seed: u64) -> i64 {
    let r = server.write("POST", "/api/v1/runs", &json!({"toml": experiment(seed)}));
    assert_eq!(r.status, 201, "{}", r.text());
    r.json()["id"].as_i64().unwrap()
}

fn campaign(backend: &Backend, root: &Path, solos: &BTreeMap<u64, Solo>, rows: &mut Vec<Row>) {
    let mut store = backend.fresh();
    let db = db_arg(store.location());
    drop(store.take());
    let dir = root.join(backend.name());
    std::fs::create_dir_all(dir.join("experiments")).unwrap();
    let artifacts = dir.join("artifacts");
    let server = serve_on(&db, &dir, Some(common::server::TOKEN), &["--workers", "2"]);

    let started = Instant::now();
    let ids: Vec<i64> = SEEDS.iter().map(|&seed| queue(&server, seed)).collect();
    let runs: Vec<Value> = ids
        .iter()
        .map(|&id| server.wait_for(id, Duration::from_secs(300)))
        .collect();
    let seconds = started.elapsed().as_secs_f64();
    let states: Vec<&str> = runs.iter().map(|r| r["state"].as_str().unwrap()).collect();
    rows.push(Row {
        fault: format!(
            "`dyad serve --workers 2` ({}), 4 runs queued at once over HTTP: seeds {SEEDS:?}",
            backend.name()
        ),
        must: "all four runs succeed",
        held: format!("{} in {seconds:.1} s", states.join(", ")),
        ok: states.iter().all(|s| *s == "succeeded"),
    });

    concurrency_rows(&runs, rows);
    result_rows(&db, &ids, solos, rows);
    leftover_rows(&server, &artifacts, rows);
}

/// Whether both workers ran, and the two seed-1 runs side by side, on the same keys.
fn concurrency_rows(runs: &[Value], rows: &mut Vec<Row>) {
    let intervals: Vec<(String, String)> = runs.iter().map(running_interval).collect();
    let most = most_at_once(&intervals);
    let twins_raced = overlap(&intervals[0], &intervals[1]);
    rows.push(Row {
        fault: "  … the runs' start and end times".into(),
        must: "both workers used: two runs at once (the two seed-1 runs among them), never more",
        held: format!("at most {most} at once; the seed-1 runs overlapped: {twins_raced}"),
        ok: most == 2 && twins_raced,
    });

    let keys: Vec<Vec<String>> = runs.iter().map(cache_keys).collect();
    let same_keys = keys[0] == keys[1] && !keys[0].is_empty();
    let others_differ = keys[2..]
        .iter()
        .all(|k| k.iter().all(|key| !keys[0].contains(key)));
    rows.push(Row {
        fault: "  … cache keys".into(),
        must: "the seed-1 runs share every key; seeds 2, 3 share none with them",
        held: format!(
            "same: {same_keys}, others disjoint: {others_differ}; the seed-1 runs' jobs executed {} + {}, cached {} + {}",
            runs[0]["jobs"]["executed"],
            runs[1]["jobs"]["executed"],
            runs[0]["jobs"]["cached"],
            runs[1]["jobs"]["cached"]
        ),
        ok: same_keys && others_differ,
    });
}

/// Each run's table and metric rows: the seed-1 runs against each other, all against solo runs.
fn result_rows(db: &str, ids: &[i64], solos: &BTreeMap<u64, Solo>, rows: &mut Vec<Row>) {
    let tables: Vec<String> = ids.iter().map(|id| table_of(db, &id.to_string())).collect();
    let twins_equal = tables[0] == tables[1] && !tables[0].is_empty();
    rows.push(Row {
        fault: "  … the two seed-1 runs' rMSE tables".into(),
        must: "equal to the last digit",
        held: if twins_equal {
            "equal".into()
        } else {
            format!("differ:\n{}\nvs\n{}", tables[0], tables[1])
        },
        ok: twins_equal,
    });
    let unlike_solo: Vec<i64> = ids
        .iter()
        .zip(SEEDS)
        .zip(&tables)
        .filter(|((_, seed), table)| **table != solos[seed].table || table.is_empty())
        .map(|((id, _), _)| *id)
        .collect();
    rows.push(Row {
        fault: "  … each run's rMSE table".into(),
        must: "equal to a solo run's of its experiment on a fresh store",
        held: format!(
            "{} of {} equal; differ: runs {unlike_solo:?}",
            ids.len() - unlike_solo.len(),
            ids.len()
        ),
        ok: unlike_solo.is_empty(),
    });

    let counts: Vec<String> = ids.iter().map(|id| metric_rows(db, &id.to_string())).collect();
    let wrong = ids
        .iter()
        .zip(SEEDS)
        .zip(&counts)
        .filter(|((_, seed), n)| **n != solos[seed].metric_rows)
        .count();
    let solo_counts: Vec<&str> = SEEDS.iter().map(|s| solos[s].metric_rows.as_str()).collect();
    let counts_of = |lines: Vec<&str>| {
        let n: Vec<&str> = lines.iter().map(|l| l.trim_end_matches(" metric rows")).collect();
        n.join(", ")
    };
    rows.push(Row {
        fault: "  … metric rows, each run against its solo run".into(),
        must: "0 lost or duplicated",
        held: format!(
            "{wrong} runs off; metric rows {} (solo runs: {})",
            counts_of(counts.iter().map(String::as_str).collect()),
            counts_of(solo_counts)
        ),
        ok: wrong == 0,
    });
}

/// What the runs left behind: job processes, staging folders, temporaries, runs in `running`.
fn leftover_rows(server: &Server, artifacts: &Path, rows: &mut Vec<Row>) {
    let orphans = orphans_after(&artifacts.join("staging"), Duration::from_secs(10));
    rows.push(Row {
        fault: "  … processes afterwards".into(),
        must: "0 orphaned `dyad job` processes",
        held: format!("{} orphaned", orphans.len()),
        ok: orphans.is_empty(),
    });
    let staging = std::fs::read_dir(artifacts.join("staging")).map_or(0, |d| d.count());
    let temps = temporaries(artifacts);
    rows.push(Row {
        fault: "  … the artifact store afterwards".into(),
        must: "0 staging folders, 0 temporary files",
        held: format!("{staging} staging, {} temporary {temps:?}", temps.len()),
        ok: staging == 0 && temps.is_empty(),
    });
    let running = server.get("/api/v1/runs?state=running").json();
    rows.push(Row {
        fault: "  … run states afterwards".into(),
        must: "no run left in `running`",
        held: format!("{} running", running["total"]),
        ok: running["total"] == 0,
    });
}

#[test]
fn two_serve_workers_run_four_runs_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let solos = solo_runs(tmp.path());
    let mut rows = vec![Row {
        fault: "solo `dyad run` of each experiment on a fresh store".into(),
        must: "the reference tables exist",
        held: format!(
            "{} experiments in {:.1} s",
            solos.len(),
            started.elapsed().as_secs_f64()
        ),
        ok: solos.values().all(|s| !s.table.is_empty()),
    }];
    for backend in backends() {
        campaign(&backend, tmp.path(), &solos, &mut rows);
    }
    report(&rows);
}
