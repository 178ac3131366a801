//! A by-hand timing of the rMSE-table read (`run_metrics_with_keys`), the API's fast path, on a
//! store of 1000 runs and about a million metric rows, on every backend under test (PostgreSQL
//! when DYAD_TEST_POSTGRES_URL is set). Ignored: it prints numbers and asserts nothing about
//! speed. `cargo test -p dyad-store --features testing --test table_timing -- --ignored --nocapture`

use dyad_store::{MetricRow, Provenance, Store};
use std::time::Instant;

const RUNS: i64 = 1000;
/// Per run: 80 table rows (the keys the table reads) and the rest a training curve.
const CURVE: i64 = 920;
const KEYS: [&str; 3] = ["st_rmse", "st_baseline_rmse", "noise_floor"];

fn rows(run: i64) -> Vec<MetricRow> {
    let table = (0..80).map(|i| MetricRow {
        key: KEYS[i % 3].into(),
        value: run as f64 + 1.0 / (i as f64 + 3.0),
        step: None,
        labels: format!(r#"{{"fold":"PT{}","target":"t{}"}}"#, i % 8, i / 8),
    });
    let curve = (0..CURVE).map(|i| MetricRow {
        key: "loss".into(),
        value: 1.0 / (i as f64 + 1.0),
        step: Some(i),
        labels: r#"{"fold":"PT1"}"#.into(),
    });
    table.chain(curve).collect()
}

fn time_table(s: &Store) {
    let started = Instant::now();
    let e = s.experiment("bench", "name = \"bench\"", "bench").unwrap();
    let p = Provenance {
        git_commit: "unknown".into(),
        host: "bench".into(),
        details: "{}".into(),
        params: vec![],
    };
    let mut ids = Vec::new();
    for r in 0..RUNS {
        let run = s.create_run(e, &p).unwrap();
        let job = s.job(run, "evaluate", "evaluate", &format!("k{r}"), &[]).unwrap();
        s.job_finished(run, job, "succeeded", 1.0, None, &rows(r))
            .unwrap();
        s.finish_run(run, "succeeded").unwrap();
        ids.push(run);
    }
    eprintln!(
        "filled {} runs x {} metrics in {:.1?}",
        RUNS,
        80 + CURVE,
        started.elapsed()
    );
    for pass in 0..3 {
        let started = Instant::now();
        let mut n = 0;
        for &run in &ids {
            let (_, got) = s.run_metrics_with_keys(run, &KEYS).unwrap().unwrap();
            n += got.len();
        }
        let each = started.elapsed() / ids.len() as u32;
        eprintln!(
            "pass {pass}: {} table reads, {n} rows, {each:.1?} per read",
            ids.len()
        );
    }
}

#[test]
#[ignore = "a timing to run by hand"]
fn table_read() {
    for backend in dyad_store::testing::backends() {
        eprintln!("{}:", backend.name());
        time_table(&backend.fresh());
    }
}
