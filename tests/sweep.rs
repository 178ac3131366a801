//! Issue 25 end to end: a `[sweep]` file run by the real binary makes one ordinary run per
//! combination, the stages they share run once, and `dyad sweep` ranks them as scipy and Holm
//! do (and MLflow's client finds them by their tag); a sweep cancelled over HTTP leaves no run
//! running and no job process behind.

mod common;

use common::campaign::orphans_after;
use common::server::{serve, TOKEN};
use common::{dyad, python_check, stderr, stdout, sweep_stage, Experiment};
use serde_json::{json, Value};
use std::path::Path;
use std::time::{Duration, Instant};

/// `experiments/quick.toml` as shipped (the quick set: 8 simulated dyads, the VAE, mixtures and
/// force field), with one LSTM epoch and without the stages after the table, which the sweep
/// does not ask about; and `spec` as its `[sweep]`.
fn quick_sweep(spec: &str) -> String {
    let quick = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml");
    let mut exp: toml::Table = std::fs::read_to_string(quick).unwrap().parse().unwrap();
    for later in ["calibrate", "package", "closedloop"] {
        exp.remove(later);
    }
    let lstm = exp["lstm"].as_table_mut().unwrap();
    lstm.insert("epochs".into(), 1.into());
    lstm.insert("identity".into(), false.into());
    format!("{}\n[sweep]\n{spec}\n", toml::to_string(&exp).unwrap())
}

#[test]
fn three_learning_rates_by_two_shifts_share_their_stages_and_rank_as_scipy_says() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = "\"lstm.learning_rate\" = [1e-3, 3e-3, 1e-2]\n\"windows.shift\" = [40, 80]";
    let exp = Experiment::write(tmp.path(), "sweep", &quick_sweep(spec));
    let out = exp.run_ok();
    assert!(out.contains("sweep 1 of quick: 6 runs, 1..6"), "{out}");
    let db = exp.db.to_str().unwrap();

    let json = stdout(&dyad(&["sweep", "1", "--format", "json", "--db", db]));
    let table: Value = serde_json::from_str(&json).unwrap();
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6, "{json}");
    assert!(rows
        .iter()
        .all(|r| r["state"] == "succeeded" && r["folds"].as_array().unwrap().len() == 8));
    let stage = |name: &str| sweep_stage(&table, name);
    for shared in [
        "simulate",
        "ingest",
        "sync",
        "segment",
        "outliers",
        "vae",
        "gmm",
        "forcefield",
    ] {
        assert_eq!(
            stage(shared),
            (1, 5),
            "{shared} runs once, the others are cache hits"
        );
    }
    assert_eq!(stage("windows"), (2, 4), "one windows job per shift");
    assert_eq!(
        stage("lstm"),
        (6 * 9, 0),
        "every combination trains its own folds"
    );
    let md = stdout(&dyad(&["sweep", "1", "--db", db]));
    assert!(md.contains("| 1 best |") && md.contains("p (Holm)"), "{md}");
    let csv = stdout(&dyad(&[
        "sweep", "1", "--format", "csv", "--by", "velocity", "--db", db,
    ]));
    assert_eq!(csv.lines().count(), 7, "{csv}");

    std::fs::create_dir_all(tmp.path().join("experiments")).unwrap();
    let path = tmp.path().join("sweep.json");
    std::fs::write(&path, &json).unwrap();
    let server = serve(tmp.path(), None, &["--workers", "0"]);
    let url = format!("http://{}", server.addr);
    let said = python_check("check_sweep.py", &[&path, Path::new(&url), Path::new("quick")]);
    assert!(said.contains("sweep ok: 6 rows, 5 comparisons"), "{said}");
    let over_http: Value = server.get("/api/v1/sweeps/1").json();
    assert_eq!(over_http, table, "the API answers the CLI's table");
}

#[test]
fn a_bad_sweep_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    for (spec, says) in [
        (
            "\"lstm.learnig_rate\" = [1e-3]",
            "`sweep.\"lstm.learnig_rate\"` = 0.001: learnig_rate is not a key here; use one of epochs",
        ),
        (
            "\"windows.shift\" = []",
            "`sweep.\"windows.shift\"` = []: give one value or more",
        ),
        (
            "\"lstm.learning_rate\" = [1e-3, 2.0]",
            "`sweep.\"lstm.learning_rate\"` = 2.0: use a value in (0, 1)",
        ),
        (
            "seed = [1, 2, 3, 4, 5, 6, 7, 8, 9]\n\"windows.shift\" = [10, 20, 30, 40, 50, 60, 70, 80]",
            "the sweep makes 72 runs, over the limit of 64",
        ),
    ] {
        let exp = Experiment::write(tmp.path(), "bad", &quick_sweep(spec));
        for verb in ["run", "queue"] {
            let o = dyad(&[verb, exp.file.to_str().unwrap(), "--db", exp.db.to_str().unwrap()]);
            assert!(
                !o.status.success() && stderr(&o).contains(says),
                "{verb} {spec}: {}",
                stderr(&o)
            );
            assert!(
                !exp.db.exists() && !exp.artifacts.exists(),
                "nothing was made: {spec}"
            );
        }
    }
    let exp = Experiment::write(tmp.path(), "small", &quick_sweep("\"lstm.epochs\" = [1, 2, 3]"));
    let args = [
        "queue",
        exp.file.to_str().unwrap(),
        "--db",
        exp.db.to_str().unwrap(),
        "--max-sweep-runs",
        "2",
    ];
    let o = dyad(&args);
    assert!(
        stderr(&o).contains("the sweep makes 3 runs, over the limit of 2"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn cancelling_a_sweep_over_http_leaves_no_run_running_and_no_job_behind() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("experiments")).unwrap();
    let server = serve(tmp.path(), Some(TOKEN), &["--workers", "1"]);
    // Minutes of simulated data per run, so the first run is still simulating when cancelled.
    let toml = "name = \"slow\"\n[dataset.simulate]\ndyads = 8\nsessions = 3\nminutes = 10.0\n\
                [ingest]\n[sync]\n[sweep]\n\"dataset.simulate.seed\" = [1, 2, 3]\n";
    let queued = server.write("POST", "/api/v1/runs", &json!({ "toml": toml }));
    assert_eq!(queued.status, 201, "{}", queued.text());
    let sweep = queued.json()["sweep"]["id"].as_i64().unwrap();
    let runs: Vec<i64> = serde_json::from_value(queued.json()["sweep"]["runs"].clone()).unwrap();
    let started = Instant::now();
    while !server.get(&format!("/api/v1/runs/{}", runs[0])).json()["job_list"]
        .as_array()
        .unwrap()
        .iter()
        .any(|j| j["state"] == "running")
    {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no job of run {} started",
            runs[0]
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let cancel = server.write("POST", &format!("/api/v1/sweeps/{sweep}/cancel"), &json!({}));
    assert_eq!(cancel.status, 202, "{}", cancel.text());
    let said: Vec<(Value, Value)> = cancel.json()["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["state"].clone(), r["cancel_requested"].clone()))
        .collect();
    assert_eq!(
        said,
        [
            (json!("running"), json!(true)),
            (json!("cancelled"), json!(false)),
            (json!("cancelled"), json!(false))
        ]
    );
    for run in &runs {
        let done = server.wait_for(*run, Duration::from_secs(30));
        assert_eq!(done["state"], "cancelled", "{done}");
        let jobs = done["job_list"].as_array().unwrap();
        assert!(
            jobs.iter()
                .all(|j| j["state"] != "running" && j["state"] != "pending"),
            "{done}"
        );
    }
    let orphans = orphans_after(&tmp.path().join("artifacts/staging"), Duration::from_secs(10));
    assert!(orphans.is_empty(), "`dyad job` processes left: {orphans:?}");
    let states = server.get(&format!("/api/v1/sweeps/{sweep}")).json();
    let all: Vec<&str> = states["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["state"].as_str().unwrap())
        .collect();
    assert_eq!(all, ["cancelled"; 3], "{states}");
    let again = server.write("POST", &format!("/api/v1/sweeps/{sweep}/cancel"), &json!({}));
    assert_eq!(again.status, 200, "{}", again.text());
}
