//! Issue 23: the quick set's all-dyads fold trained by both engines from the same seed, batch
//! order and learning rates (a two-run sweep over `lstm.engine`): the native engine's
//! validation loss follows libtorch's within `dyad_tolerance::TRAINING_CURVE_RELATIVE` at every
//! epoch, and both runs share every stage before the LSTM.

mod common;

use common::{dyad, stdout, sweep_stage, Experiment};
use dyad_tolerance::TRAINING_CURVE_RELATIVE;
use serde_json::Value;
use std::path::Path;

/// `experiments/quick.toml`'s data set, sync and windows and its `[lstm]` (5 epochs, cosine,
/// normalised), the all-dyads fold only, both engines.
fn quick_engines() -> String {
    let quick = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml");
    let mut exp: toml::Table = std::fs::read_to_string(quick).unwrap().parse().unwrap();
    for unused in [
        "segment",
        "outliers",
        "vae",
        "gmm",
        "forcefield",
        "calibrate",
        "package",
        "closedloop",
    ] {
        exp.remove(unused);
    }
    let lstm = exp["lstm"].as_table_mut().unwrap();
    lstm.insert("leave_one_out".into(), false.into());
    lstm.insert("identity".into(), false.into());
    let text = toml::to_string(&exp).unwrap();
    format!("{text}\n[sweep]\n\"lstm.engine\" = [\"libtorch\", \"native\"]\n")
}

/// The all-dyads fold's validation loss at each epoch of run `run`.
fn curve(store: &dyad_store::Store, run: i64) -> Vec<(i64, f64)> {
    let mut rows: Vec<(i64, f64)> = store
        .metrics(run)
        .unwrap()
        .into_iter()
        .filter(|m| m.key == "st_validation_loss" && m.labels.contains("\"all\""))
        .map(|m| (m.step.expect("an epoch's row has its step"), m.value))
        .collect();
    rows.sort_by_key(|r| r.0);
    rows
}

#[test]
fn the_native_engine_follows_libtorchs_validation_curve_on_the_quick_set() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(tmp.path(), "engines", &quick_engines());
    let out = exp.run_ok();
    assert!(out.contains("2 runs, 1..2"), "{out}");
    let json = stdout(&dyad(&[
        "sweep",
        "1",
        "--format",
        "json",
        "--db",
        exp.db.to_str().unwrap(),
    ]));
    let table: Value = serde_json::from_str(&json).unwrap();
    let stage = |name: &str| sweep_stage(&table, name);
    for shared in ["simulate", "ingest", "sync", "windows"] {
        assert_eq!(stage(shared), (1, 1), "{shared} is shared: {json}");
    }
    assert_eq!(stage("lstm"), (2, 0), "one fold per engine: {json}");

    let store = dyad_store::Store::open(&exp.db).unwrap();
    // Runs in the sweep's order: libtorch first.
    let (libtorch, native) = (curve(&store, 1), curve(&store, 2));
    assert_eq!(libtorch.len(), 5, "{libtorch:?}");
    assert_eq!(
        native.iter().map(|r| r.0).collect::<Vec<_>>(),
        libtorch.iter().map(|r| r.0).collect::<Vec<_>>()
    );
    for ((epoch, theirs), (_, ours)) in libtorch.iter().zip(&native) {
        let r = (ours - theirs).abs() / theirs;
        eprintln!("epoch {epoch}: libtorch {theirs:.6}, native {ours:.6}, relative {r:.2e}");
        assert!(
            r <= TRAINING_CURVE_RELATIVE,
            "epoch {epoch}: native {ours} against libtorch's {theirs} ({r:.2e} relative)"
        );
    }
    // Training learns: the last epoch well below the first.
    assert!(native[4].1 < 0.8 * native[0].1, "{native:?}");
}
