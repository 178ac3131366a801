//! The calibrate stage on three small dyads whose "therapist" is the patient 5 samples later
//! plus an offset of its own: a leave-one-out fold cannot know the held-out dyad's offset, a
//! calibration on its first seconds can.

use dyad_calibrate::{calibrate_stage, CalibrateJob, Calibrations, CALIBRATED_KEY, IDENTITY_KEY};
use dyad_calibration::{Correction, Method};
use dyad_lstm::{train, LstmParams, Schedule, TrainedLstm};
use dyad_stage::{Collected, Folders};
use dyad_windows::{fold_split, Fold, WindowParams, WindowSet, SERIES_FILE, WINDOWS_FILE};
use std::path::Path;

const ROWS: usize = 2400;
const OFFSETS: [f32; 3] = [0.3, -0.2, 0.1];

fn windows() -> WindowSet {
    let f = |c: usize, r: i64| ((r as f64) * (0.02 + 0.004 * c as f64)).sin() as f32;
    let params = WindowParams {
        shift: 10,
        ..WindowParams::default()
    };
    let dyads = OFFSETS
        .iter()
        .enumerate()
        .map(|(d, offset)| {
            let series = (0..ROWS as i64)
                .map(|r| r + 700 * d as i64)
                .flat_map(|r| {
                    (0..8)
                        .map(move |c| f(c, r))
                        .chain((0..8).map(move |c| f(c, r - 5) + offset))
                })
                .collect();
            (d as u32 + 1, series)
        })
        .collect();
    WindowSet::of_dyads(params, 333.0, dyads)
}

fn write_windows(set: &WindowSet, dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join(WINDOWS_FILE), serde_json::to_vec(set).unwrap()).unwrap();
    let bytes: Vec<u8> = set.series.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(dir.join(SERIES_FILE), bytes).unwrap();
}

fn fold(set: &WindowSet, fold: Fold, dir: &Path) -> TrainedLstm {
    let split = fold_split(set, fold);
    let params = LstmParams {
        epochs: 3,
        batch_size: 64,
        learning_rate: 3e-3,
        seed: 3,
        patience: 0,
        schedule: Schedule::Cosine,
        normalise: true,
        device: "cpu".into(),
        engine: dyad_lstm::Engine::Native,
        identity: fold == Fold::Identity,
    }
    .validate()
    .unwrap();
    let m = train(
        set,
        &split.train,
        &split.validation,
        &params,
        None,
        None,
        &mut |_| {},
    )
    .unwrap();
    std::fs::create_dir_all(dir).unwrap();
    m.save(dir).unwrap();
    m
}

/// Mean position rMSE (rad) of the metrics `key` with labels `pick`.
fn position(sink: &Collected, key: &str, pick: &[(&str, &str)]) -> f64 {
    let v: Vec<f64> = sink
        .metrics
        .iter()
        .filter(|m| m.key == key && m.labels["quantity"] == "position")
        .filter(|m| {
            pick.iter()
                .all(|(k, v)| m.labels.get(*k).map(String::as_str) == Some(*v))
        })
        .map(|m| m.value)
        .collect();
    assert_eq!(v.len(), 4, "{key} {pick:?}");
    v.iter().sum::<f64>() / 4.0
}

#[test]
fn a_held_out_patient_s_first_seconds_correct_what_the_fold_cannot_know() {
    tch::set_num_threads(1);
    let tmp = tempfile::tempdir().unwrap();
    let set = windows();
    write_windows(&set, &tmp.path().join("windows"));
    let pt1 = fold(&set, Fold::LeaveOut(1), &tmp.path().join("fold_PT1"));
    fold(&set, Fold::AllDyads, &tmp.path().join("fold_all"));
    let io = |out: &str| Folders {
        job: "calibrate".into(),
        inputs: ["windows", "fold_PT1", "fold_all"]
            .iter()
            .map(|n| (n.to_string(), tmp.path().join(n)))
            .collect(),
        output: tmp.path().join(out),
        scratch: None,
    };
    let job = |seconds: serde_json::Value| {
        CalibrateJob::validate(serde_json::json!({"dyads": [1, 2, 3], "seconds": seconds})).unwrap()
    };

    let mut sink = Collected::default();
    let out = calibrate_stage(&job(serde_json::json!([0, 2])), &io("out"), &mut sink).unwrap();
    let none = position(
        &sink,
        CALIBRATED_KEY,
        &[("fold", "PT1"), ("seconds", "0"), ("method", "none")],
    );
    let offset = position(
        &sink,
        CALIBRATED_KEY,
        &[("fold", "PT1"), ("seconds", "2"), ("method", "offset")],
    );
    let affine = position(
        &sink,
        CALIBRATED_KEY,
        &[("fold", "PT1"), ("seconds", "2"), ("method", "affine")],
    );
    // PT1's offset (+0.3 rad) lies outside the others' (−0.2, +0.1): the fold misses it by
    // about 0.35 rad (20 deg), which a calibration on the first 2 s removes.
    let bias_deg = 0.35f64.to_degrees();
    assert!(
        offset < 0.8 * none && affine < 0.8 * none,
        "none {none}, offset {offset}, affine {affine}"
    );
    assert!(
        none * none - offset * offset > 0.5 * bias_deg * bias_deg,
        "none {none}, offset {offset}"
    );
    // The richer option, the heads refit on the same span, an entry a bundle may carry too.
    let heads = position(
        &sink,
        CALIBRATED_KEY,
        &[("fold", "PT1"), ("seconds", "2"), ("method", "heads")],
    );
    assert!(heads < 0.8 * none, "none {none}, heads {heads}");
    let methods: Vec<&str> = out
        .entries
        .iter()
        .filter(|e| e.fold == "PT1")
        .map(|e| e.correction.method.name())
        .collect();
    assert_eq!(
        methods,
        ["offset", "affine", "heads"],
        "what a bundle may carry, at 2 s"
    );
    let refit = out
        .entries
        .iter()
        .find(|e| e.fold == "PT1" && e.heads.is_some())
        .unwrap();
    assert_eq!(refit.correction, Correction::identity(Method::Heads));
    let h = refit.heads.as_ref().unwrap();
    h.check(dyad_lstm::HIDDEN as usize).unwrap();
    assert_ne!(h.weights, pt1.native_weights().unwrap().raw_heads(), "refit");
    let entry = out
        .entries
        .iter()
        .find(|e| e.fold == "PT1" && e.correction.method == dyad_calibration::Method::Offset)
        .unwrap();
    assert_eq!(
        (entry.patient.as_str(), entry.dyad, entry.seconds),
        ("PT1", 1, Some(2.0))
    );
    assert!(entry.correction.offset[0] > 0.1, "{entry:?}");
    // Known patients: one correction per dyad on the all-dyads model, never worse than none.
    let known = position(&sink, IDENTITY_KEY, &[("fold", "all"), ("method", "offset")]);
    let without = position(&sink, IDENTITY_KEY, &[("fold", "all"), ("method", "none")]);
    assert!(known <= without * 1.01, "{known} vs {without}");
    let known_heads = position(&sink, IDENTITY_KEY, &[("fold", "all"), ("method", "heads")]);
    assert!(known_heads <= without * 1.01, "{known_heads} vs {without}");
    assert_eq!(
        out.entries.iter().filter(|e| e.fold == "all").count(),
        3 * 3,
        "3 dyads × (offset, affine, heads)"
    );
    // The file holds what the stage returned (JSON keeps f64 to its printed digits).
    let read = Calibrations::read(&tmp.path().join("out")).unwrap();
    let labels = |c: &Calibrations| {
        c.metrics
            .iter()
            .map(|m| (m.key.clone(), m.labels.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        (read.entries.len(), labels(&read)),
        (out.entries.len(), labels(&out))
    );

    // With 0 s as the only span the test windows are all of the patient's: the row is the
    // fold's own test rMSE.
    let mut only_zero = Collected::default();
    calibrate_stage(&job(serde_json::json!([0])), &io("zero"), &mut only_zero).unwrap();
    let rmse = pt1.rmse(&set, &fold_split(&set, Fold::LeaveOut(1)).test);
    for (f, want) in rmse.iter().enumerate().take(4) {
        let got = only_zero
            .metrics
            .iter()
            .find(|m| {
                m.key == CALIBRATED_KEY
                    && m.labels["fold"] == "PT1"
                    && m.labels["joint"] == (f + 1).to_string()
                    && m.labels["quantity"] == "position"
            })
            .unwrap()
            .value;
        // Not two implementations: the same model and windows, summed in another order.
        assert!(
            (got - want.to_degrees()).abs() <= 1e-9 * want.to_degrees(),
            "joint {}: {got} vs {}",
            f + 1,
            want.to_degrees()
        );
    }
}

#[test]
fn a_span_that_leaves_no_test_window_is_refused_naming_the_key() {
    tch::set_num_threads(1);
    let tmp = tempfile::tempdir().unwrap();
    let set = windows();
    write_windows(&set, &tmp.path().join("windows"));
    fold(&set, Fold::LeaveOut(2), &tmp.path().join("fold_PT2"));
    let io = Folders {
        job: "calibrate".into(),
        inputs: ["windows", "fold_PT2"]
            .iter()
            .map(|n| (n.to_string(), tmp.path().join(n)))
            .collect(),
        output: tmp.path().join("out"),
        scratch: None,
    };
    let job = CalibrateJob::validate(serde_json::json!({"dyads": [1, 2, 3], "seconds": [0, 60]})).unwrap();
    let e = calibrate_stage(&job, &io, &mut Collected::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("fold PT2") && e.contains("calibrate.seconds") && e.contains("7.2 s"),
        "{e}"
    );
    assert!(!tmp.path().join("out").exists(), "nothing written");
}

#[test]
fn the_calibrate_stage_scores_the_identity_fold_per_known_patient() {
    tch::set_num_threads(1);
    let tmp = tempfile::tempdir().unwrap();
    let set = windows();
    write_windows(&set, &tmp.path().join("windows"));
    fold(&set, Fold::AllDyads, &tmp.path().join("fold_all"));
    let identity = fold(&set, Fold::Identity, &tmp.path().join("fold_identity"));
    assert_eq!(identity.meta.patients, [1, 2, 3]);
    let io = Folders {
        job: "calibrate".into(),
        inputs: ["windows", "fold_all", "fold_identity"]
            .iter()
            .map(|n| (n.to_string(), tmp.path().join(n)))
            .collect(),
        output: tmp.path().join("out"),
        scratch: None,
    };
    let job = CalibrateJob::validate(serde_json::json!({"dyads": [1, 2, 3], "seconds": [0]})).unwrap();
    let mut sink = Collected::default();
    let out = calibrate_stage(&job, &io, &mut sink).unwrap();
    // `none` is the model itself, each test window scored with its own patient's identity.
    let none = position(&sink, IDENTITY_KEY, &[("fold", "identity"), ("method", "none")]);
    let rmse = identity.rmse(&set, &fold_split(&set, Fold::Identity).test);
    let want = (rmse[..4].iter().sum::<f64>() / 4.0).to_degrees();
    assert!((none - want).abs() < 1e-6 * want, "{none} vs {want} deg");
    let offset = position(&sink, IDENTITY_KEY, &[("fold", "identity"), ("method", "offset")]);
    assert!(offset <= none * 1.01, "{offset} vs {none}");
    // The heads refit toward each patient's own heads (its identity's output bias in them).
    let heads = position(&sink, IDENTITY_KEY, &[("fold", "identity"), ("method", "heads")]);
    assert!(heads <= none * 1.01, "{heads} vs {none}");
    assert_eq!(out.entries.iter().filter(|e| e.fold == "identity").count(), 3 * 3);
    assert_eq!(out.entries.iter().filter(|e| e.fold == "all").count(), 3 * 3);
}
