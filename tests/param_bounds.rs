//! `dyad queue` refuses exactly what a stage refuses. For every stage parameter with a range,
//! a value at each bound and one just past it go into an otherwise valid experiment file; the
//! experiment's verdict (`Experiment::parse`, what `dyad queue` runs first) must equal the
//! verdict of the stage's own validation (the pipeline crate's `validate`, fed the same table the
//! way the stage's job feeds it), at-bound values must pass and past-bound ones must fail, naming
//! `section.key`. One case goes through the real binary: `segment.min_contact_s = 1.0`, which
//! `dyad queue` used to accept and the segment job then refused minutes into a run.

mod common;

use dyad_params::{forcefield, gmm, lstm, outliers, package, segment, simulate, sync, vae, windows};
use dyad_runner::Experiment;
use std::path::Path;

/// Every stage table, so that each one's dependencies are present.
const BASE: &str = r#"name = "bounds"
[dataset.simulate]
dyads = 2
sessions = 1
minutes = 2.0
[ingest]
[sync]
[segment]
[outliers]
[vae]
[gmm]
[forcefield]
[windows]
[lstm]
[package]
"#;

/// `BASE` with `line` added to table `[section]`.
fn experiment_with(section: &str, line: &str) -> String {
    let header = format!("[{section}]\n");
    assert!(BASE.contains(&header), "{section}");
    BASE.replacen(&header, &format!("{header}{line}\n"), 1)
}

fn table<T: serde::de::DeserializeOwned>(line: &str) -> T {
    toml::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"))
}

/// The stage's own verdict on `line` in its table.
fn stage_accepts(section: &str, line: &str) -> bool {
    match section {
        "dataset.simulate" => {
            let t: simulate::SimulateDataset = table(line);
            dyad_sim::SimParams {
                dyads: t.dyads,
                sessions: t.sessions,
                minutes: t.minutes,
                seed: t.seed,
                format: dyad_sim::OutputFormat::Csv,
                therapist: t.therapist,
            }
            .validate()
            .is_ok()
        }
        // The sync job validates its table (the sync library itself checks nothing).
        "sync" => table::<sync::SyncParams>(line).validate().is_ok(),
        "segment" => dyad_strides::SegmentParams::validate(table::<segment::SegmentParams>(line)).is_ok(),
        "outliers" => dyad_strides::OutlierParams::validate(table::<outliers::OutlierParams>(line)).is_ok(),
        "vae" => dyad_vae::VaeParams::validate(table::<vae::VaeParams>(line)).is_ok(),
        "gmm" => {
            // As the gmm job: the table's checks, then the fit's.
            let t: gmm::GmmStage = table(line);
            let fit = dyad_gmm::GmmParams::from(&t);
            t.validate().is_ok() && fit.validate().is_ok()
        }
        "forcefield" => table::<forcefield::ForcefieldParams>(line).validate().is_ok(),
        "windows" => dyad_windows::WindowParams::check(&table::<windows::WindowParams>(line)).is_ok(),
        "lstm" => {
            let t: lstm::LstmStage = table(line);
            dyad_lstm::LstmParams {
                epochs: t.epochs,
                batch_size: t.batch_size,
                learning_rate: t.learning_rate,
                seed: t.seed,
                patience: t.patience,
                schedule: t.schedule,
                normalise: t.normalise,
                engine: t.engine(),
                device: t.device,
                identity: t.identity,
            }
            .validate()
            .is_ok()
        }
        "package" => table::<package::PackageParams>(line).validate().is_ok(),
        other => panic!("no stage {other}"),
    }
}

/// (section, key, values at a bound, values just past one). Several keys are set together where
/// a bound depends on another key (`max_stride_s` above `min_stride_s`).
const CASES: &[(&str, &str, &[&str], &[&str])] = &[
    ("dataset.simulate", "dyads", &["1", "64"], &["0", "65"]),
    ("dataset.simulate", "sessions", &["1", "20"], &["0", "21"]),
    (
        "dataset.simulate",
        "minutes",
        &["1.0", "120.0"],
        &["0.99", "120.01", "nan"],
    ),
    (
        "sync",
        "rate_hz",
        &["10.0", "2000.0"],
        &["9.99", "2000.01", "inf"],
    ),
    ("sync", "max_gap_ms", &["1.0", "1000.0"], &["0.99", "1000.01"]),
    ("sync", "min_episode_s", &["0.0", "600.0"], &["-0.01", "600.01"]),
    ("segment", "min_contact_s", &["0.0", "0.999"], &["-0.001", "1.0"]),
    ("segment", "min_swing_s", &["0.0", "0.999"], &["-0.001", "1.0"]),
    (
        "segment",
        "min_stride_s",
        &["0.05", "10.0\nmax_stride_s = 20.0"],
        &["0.049", "10.01\nmax_stride_s = 20.0"],
    ),
    (
        "segment",
        "max_stride_s",
        &["20.0", "0.51"],
        &["20.01", "0.5", "0.4"],
    ),
    ("outliers", "percentile", &["50.0", "100.0"], &["49.99", "100.01"]),
    ("vae", "harmonics", &["1", "49"], &["0", "50"]),
    ("vae", "hidden", &["4", "4096"], &["3", "4097"]),
    ("vae", "kl_weight", &["0.0", "1e9"], &["-1e-9", "inf"]),
    ("vae", "learning_rate", &["1e-12", "0.999"], &["0.0", "1.0"]),
    ("vae", "batch_size", &["1"], &["0"]),
    ("vae", "max_epochs", &["1"], &["0"]),
    ("vae", "patience", &["1"], &["0"]),
    ("vae", "validation_fraction", &["0.001", "0.999"], &["0.0", "1.0"]),
    ("gmm", "components", &["1", "100"], &["0", "101"]),
    ("gmm", "candidates", &["[1, 100]"], &["[0]", "[4, 101]"]),
    ("gmm", "max_iter", &["1"], &["0"]),
    ("gmm", "n_init", &["1"], &["0"]),
    ("gmm", "tolerance", &["1e-300"], &["0.0", "nan"]),
    ("gmm", "reg_covar", &["0.0"], &["-1e-300", "inf"]),
    ("forcefield", "grid_points", &["3", "200"], &["2", "201"]),
    ("forcefield", "glyph_points", &["2", "20"], &["1", "21"]),
    ("windows", "shift", &["1", "1000"], &["0", "1001"]),
    ("windows", "target_offset", &["-49", "100"], &["-50", "101"]),
    ("lstm", "epochs", &["1"], &["0"]),
    ("lstm", "batch_size", &["1"], &["0"]),
    ("lstm", "learning_rate", &["1e-12", "0.999"], &["0.0", "1.0"]),
    // "cuda" is left out on purpose: the runner cannot know whether the host that runs the
    // job (a Slurm node) has a GPU; the trainer checks that when the job starts.
    ("lstm", "device", &["\"cpu\""], &["\"gpu\""]),
    (
        "lstm",
        "engine",
        &["\"native\"", "\"libtorch\"", "\"libtorch\"\ndevice = \"cpu\""],
        // An engine name that is not one fails to parse, in both; the bound is the device.
        &["\"native\"\ndevice = \"cuda\""],
    ),
    (
        "package",
        "fold",
        &["\"all\"", "\"PT1\""],
        &["\"PT0\"", "\"pt1\""],
    ),
];

#[test]
fn the_experiment_refuses_exactly_what_each_stage_refuses_at_every_bound() {
    let mut checked = 0;
    for (section, key, at, past) in CASES {
        for (values, want) in [(at, true), (past, false)] {
            for v in values.iter() {
                let line = format!("{key} = {v}");
                // [dataset.simulate] needs its three sizes: the case's key replaces one.
                let (line_in_table, text) = if *section == "dataset.simulate" {
                    let sizes = ["dyads = 2", "sessions = 1", "minutes = 2.0"]
                        .into_iter()
                        .filter(|l| !l.starts_with(key))
                        .chain([line.as_str()])
                        .collect::<Vec<_>>()
                        .join("\n");
                    let text = BASE.replacen(
                        "[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 2.0\n",
                        &format!("[dataset.simulate]\n{sizes}\n"),
                        1,
                    );
                    (sizes, text)
                } else {
                    let text = experiment_with(section, &line);
                    (line.clone(), text)
                };
                let queued = Experiment::parse(Path::new("bounds.toml"), &text);
                let stage = stage_accepts(section, &line_in_table);
                assert_eq!(
                    queued.is_ok(),
                    stage,
                    "{section}.{key} = {v}: dyad queue says {:?}, the stage {}",
                    queued.as_ref().err().map(|e| e.to_string()),
                    if stage { "accepts" } else { "refuses" }
                );
                assert_eq!(
                    stage,
                    want,
                    "{section}.{key} = {v} is {} its range",
                    if want { "at" } else { "past" }
                );
                if let Err(e) = queued {
                    let e = e.to_string();
                    assert!(
                        e.contains(&format!("`{section}.{key}`")),
                        "{section}.{key} = {v}: {e}"
                    );
                }
                checked += 1;
            }
        }
    }
    assert!(checked >= 90, "{checked} cases");
}

#[test]
fn dyad_queue_refuses_a_contact_time_the_segment_stage_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let exp = dir.path().join("contact.toml");
    std::fs::write(&exp, experiment_with("segment", "min_contact_s = 1.0")).unwrap();
    let db = dir.path().join("dyad.sqlite");
    let out = common::dyad(&["queue", exp.to_str().unwrap(), "--db", db.to_str().unwrap()]);
    let err = common::stderr(&out);
    assert!(!out.status.success(), "queued: {}", common::stdout(&out));
    assert!(
        err.contains("`segment.min_contact_s` = 1") && err.contains("under 1 s"),
        "{err}"
    );
    assert!(!stage_accepts("segment", "min_contact_s = 1.0"));
}
