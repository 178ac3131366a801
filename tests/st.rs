//! The Synthetic Therapist's stages through `dyad run`: windows, the all-dyads and
//! leave-one-out folds, the Table-I-shaped table (`dyad table`), and the robot bundle checked by
//! PyTorch itself.

mod common;

use common::*;

#[test]
fn folds_table_and_a_bundle_pytorch_reproduces() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(
        tmp.path(),
        "st",
        "name = \"st\"\n[dataset.simulate]\ndyads = 3\nsessions = 1\nminutes = 1.5\n[ingest]\n[sync]\n\
         [windows]\nshift = 25\n[lstm]\nepochs = 2\nlearning_rate = 0.003\nnormalise = true\nschedule = \"cosine\"\n[package]\n",
    );
    let db = exp.db.clone();
    let out = exp.run_ok();
    for fold in [
        "lstm_all", "lstm_PT1", "lstm_PT2", "lstm_PT3", "evaluate", "package",
    ] {
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with(fold) && l.contains("done")),
            "{fold}: {out}"
        );
    }
    // The run ends with the table and the bundle path.
    assert!(out.contains("| all dyads |") && out.contains("| PT3 |"), "{out}");
    assert!(out.contains("| across leave-one-out folds |"), "{out}");
    let bundle = out
        .lines()
        .find_map(|l| l.strip_prefix("robot bundle: "))
        .expect("bundle path printed");

    // `dyad table` from the database, three formats, same numbers.
    let db_s = db.to_str().unwrap();
    let md = stdout(&dyad(&["table", "latest", "--db", db_s]));
    assert!(md.contains("| all dyads |"), "{md}");
    let csv = stdout(&dyad(&["table", "1", "--format", "csv", "--db", db_s]));
    // The model's four folds, then both baselines on the same four folds, each with its
    // across-folds row; then the model's bands by output row.
    let bands = csv.lines().filter(|l| l.starts_with("lstm_rows,")).count();
    assert_eq!(csv.lines().count(), 1 + 3 * (4 + 1) + bands, "{csv}");
    assert!(bands > 0, "{csv}");
    assert!(
        md.contains("| baseline: mirrored patient copy, all dyads |"),
        "{md}"
    );
    assert!(
        md.contains("| baseline: per-phase mean, across leave-one-out folds |"),
        "{md}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&stdout(&dyad(&["table", "1", "--format", "json", "--db", db_s]))).unwrap();
    let all = &json["rows"][0];
    assert_eq!(all["fold"], "all");
    let pos = all["position_mean"].as_f64().unwrap();
    assert!(
        csv.lines()
            .nth(1)
            .unwrap()
            .starts_with(&format!("lstm,all,{pos:.6}")),
        "{csv}"
    );
    // Trained at all: well below a model that predicts nothing (tens of degrees of gait).
    assert!((0.5..15.0).contains(&pos), "{pos}");
    assert!(all["position_floor_ratio"].as_f64().unwrap() > 1.0);
    // Baselines scored on real windows: finite, and neither is free (both well above the floor).
    for b in json["baselines"].as_array().unwrap() {
        let r = &b["rows"][0];
        assert_eq!(r["fold"], "all");
        assert!(r["position_floor_ratio"].as_f64().unwrap() > 1.5, "{b}");
    }
    let bad = dyad(&["table", "nope", "--db", db_s]);
    assert!(!bad.status.success() && stderr(&bad).contains("run id or `latest`"));

    // The bundle: PyTorch reproduces the golden vectors; so does our own loader.
    let bundle = std::path::Path::new(bundle);
    let bound = dyad_tolerance::LSTM_OUTPUT.to_string();
    let checked = python_check("check_bundle.py", &[bundle, std::path::Path::new(&bound)]);
    assert!(checked.starts_with("ok"), "{checked}");
    let v = dyad(&[
        "model",
        "verify",
        bundle.join("model.pt").to_str().unwrap(),
        "--golden",
        bundle.join("golden.json").to_str().unwrap(),
    ]);
    assert!(v.status.success(), "{}{}", stdout(&v), stderr(&v));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(bundle.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["fold"], "all");
    assert_eq!(
        manifest["training"]["windows_series_sha256"]
            .as_str()
            .unwrap()
            .len(),
        64
    );
    assert!(manifest["metrics"]["table"]["rows"].as_array().unwrap().len() == 4);
    // The typed format reads what the stage wrote and writes the same bytes back; the
    // libtorch version is the linked library's, not a typed-in string.
    let path = bundle.join("manifest.json");
    let typed = dyad_bundle::Manifest::read(&path).unwrap();
    typed.check().unwrap();
    assert_eq!(typed.to_json().unwrap(), std::fs::read(&path).unwrap());
    assert_eq!(typed.libtorch, dyad_package::LIBTORCH_VERSION);
    assert!(!typed.libtorch.contains("tch"), "{}", typed.libtorch);
    let golden = bundle.join("golden.json");
    let g = dyad_bundle::Golden::read(&golden).unwrap();
    assert_eq!(g.to_json().unwrap(), std::fs::read(&golden).unwrap());

    // One row module per horizon 0..=25 (output rows 24..=49); the node checks each against
    // its row of the golden outputs and refuses a bundle where one does not reproduce.
    let rows = manifest["row_modules"]["files"].as_object().unwrap();
    assert_eq!(rows.len(), 26, "{rows:?}");
    assert_eq!(rows["24"], "rows/row_24.pt");
    assert!(bundle.join("rows/row_49.pt").is_file());
    let node = std::path::Path::new(env!("CARGO_BIN_EXE_dyad")).with_file_name("dyad-node");
    let check = |dir: &std::path::Path| {
        std::process::Command::new(&node)
            .args(["--bundle", dir.to_str().unwrap(), "--check"])
            .output()
            .expect("dyad-node runs (built with the workspace)")
    };
    let ok = check(bundle);
    assert!(ok.status.success(), "{}{}", stdout(&ok), stderr(&ok));
    assert!(stderr(&ok).contains("26 row modules"), "{}", stderr(&ok));
    // The native kernel's weights (checked by the Python peer above too) run by default.
    assert_eq!(manifest["native"]["weights"], "lstm.safetensors");
    assert!(
        stderr(&ok).contains("the native kernel (") && stderr(&ok).contains("runs the predictions"),
        "{}",
        stderr(&ok)
    );
    let tampered = tmp.path().join("tampered");
    std::fs::create_dir_all(tampered.join("rows")).unwrap();
    for f in ["model.pt", "golden.json", "manifest.json", "lstm.safetensors"] {
        std::fs::copy(bundle.join(f), tampered.join(f)).unwrap();
    }
    for (_, f) in rows {
        let f = f.as_str().unwrap();
        std::fs::copy(bundle.join(f), tampered.join(f)).unwrap();
    }
    std::fs::copy(bundle.join("rows/row_31.pt"), tampered.join("rows/row_30.pt")).unwrap();
    let refused = check(&tampered);
    assert!(!refused.status.success());
    assert!(stderr(&refused).contains("row_30.pt"), "{}", stderr(&refused));
}

#[test]
fn the_identity_model_is_scored_beside_the_all_dyads_one_and_ships_for_one_patient() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(
        tmp.path(),
        "id",
        "name = \"id\"\n[dataset.simulate]\ndyads = 3\nsessions = 1\nminutes = 1.5\n[ingest]\n[sync]\n\
         [windows]\nshift = 25\n[lstm]\nepochs = 2\nlearning_rate = 0.003\nnormalise = true\n\
         leave_one_out = false\nidentity = true\n[calibrate]\nseconds = [0]\n\
         [package]\nfold = \"identity\"\npatient = \"PT2\"\n",
    );
    let out = exp.run_ok();
    assert!(out.contains("| all dyads, with identity |"), "{out}");
    assert!(out.contains("| all dyads, with identity | affine |"), "{out}");
    let bundle = std::path::PathBuf::from(
        out.lines()
            .find_map(|l| l.strip_prefix("robot bundle: "))
            .expect("bundle path printed"),
    );
    let manifest = dyad_bundle::Manifest::read(&bundle.join("manifest.json")).unwrap();
    assert_eq!(
        (manifest.fold.as_str(), manifest.patient.as_deref()),
        ("identity", Some("PT2"))
    );
    assert_eq!(manifest.calibrations.keys().collect::<Vec<_>>(), ["PT2"]);

    // The bundle's model is PT2's: the identity model's predictions for dyad 2, folded.
    let identity = dyad_lstm::TrainedLstm::load(&artifact_of(&exp.artifacts, &out, "lstm_identity")).unwrap();
    let golden = dyad_bundle::Golden::read(&bundle.join("golden.json")).unwrap();
    let x = tch::Tensor::from_slice(golden.input.values()).view([-1, 50, 8]);
    let want: Vec<f32> = Vec::try_from(identity.for_patient(2).predict_raw(&x).flatten(0, -1)).unwrap();
    let other: Vec<f32> = Vec::try_from(identity.for_patient(1).predict_raw(&x).flatten(0, -1)).unwrap();
    let diff = |a: &[f32]| {
        a.iter()
            .zip(golden.models["model.pt"].output.values())
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max)
    };
    assert!(diff(&want) <= dyad_tolerance::LSTM_OUTPUT, "{}", diff(&want));
    assert!(
        diff(&other) > 100.0 * dyad_tolerance::LSTM_OUTPUT,
        "PT1's is another model"
    );

    let node = std::path::Path::new(env!("CARGO_BIN_EXE_dyad")).with_file_name("dyad-node");
    let check = |patient: &str| {
        std::process::Command::new(&node)
            .args([
                "--bundle",
                bundle.to_str().unwrap(),
                "--check",
                "--patient",
                patient,
            ])
            .output()
            .expect("dyad-node runs (built with the workspace)")
    };
    let ok = check("PT2");
    assert!(ok.status.success(), "{}{}", stdout(&ok), stderr(&ok));
    let refused = check("PT1");
    assert!(!refused.status.success());
    assert!(
        stderr(&refused).contains("holds PT2's identity"),
        "{}",
        stderr(&refused)
    );
}
