//! The manifest and golden files against the package stage's earlier untyped writer (same
//! bytes), and what a reader refuses.

use crate::testing::manifest;
use crate::{text, BundleError, Golden, GoldenEntry, Manifest, Native, RowModules, Windows};
use serde_json::{json, Value};
use std::path::Path;

const PATH: &str = "bundle/manifest.json";

fn parse(v: &Value) -> Result<Manifest, BundleError> {
    Manifest::from_json(&serde_json::to_vec_pretty(v).unwrap(), Path::new(PATH))
}

fn as_json(m: &Manifest) -> Value {
    serde_json::from_slice(&m.to_json().unwrap()).unwrap()
}

/// `manifest()` with row modules for rows 5..=49 (keys cross from one digit to two, where
/// string order and number order differ) and native weights, as a package stage 4 bundle.
fn full() -> Manifest {
    let mut m = manifest();
    m.target_offsets = [-5, 44];
    m.horizon.output_index_of_newest_input = 5;
    m.horizon.choices_samples = (0..=44).collect();
    m.row_modules = Some(RowModules {
        files: (5..50).map(|r| (r, format!("rows/row_{r:02}.pt"))).collect(),
        signature: text::ROW_MODULE_SIGNATURE.into(),
        r#use: text::ROW_MODULES_USE.into(),
    });
    m.native = Some(Native {
        weights: "lstm.safetensors".into(),
        weights_sha256: "a".repeat(64),
        layout: text::NATIVE_LAYOUT.into(),
        r#use: text::native_use(1e-5),
    });
    m.rate_hz = 333.3;
    m
}

#[test]
fn a_manifest_has_the_bytes_of_the_untyped_writer() {
    let m = full();
    // As `package` built it before the type (src/job/st.rs at 8921a2c), wording included.
    let files: serde_json::Map<String, Value> = (5..50)
        .map(|r: i64| (r.to_string(), json!(format!("rows/row_{r:02}.pt"))))
        .collect();
    let old = json!({
        "format": "dyad synthetic-therapist bundle 1",
        "module": "model.pt",
        "module_sha256": m.module_sha256,
        "signature": "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 50, 8] float32",
        "inputs": m.inputs, "outputs": m.outputs,
        "units": {"inputs": ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"],
                  "outputs": ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"]},
        "normalisation": "inside the module (training-split statistics)",
        "rate_hz": 333.3_f64, "window": 50_usize,
        "target_offsets": [-5_i64, 44_i64],
        "horizon": {"output_index_of_newest_input": 5_i64, "choices_samples": (0..=44_i64).collect::<Vec<_>>(),
            "rule": "the prediction k samples (k * 1000 / rate_hz ms) ahead is output row (newest-input index + k)"},
        "mirroring": "outputs are the therapist's joints in their own numbering: therapist joint 1 pairs with patient joint 3, 2 with 4, 3 with 1, 4 with 2",
        "joints": ["left_hip", "left_knee", "right_hip", "right_knee"],
        "libtorch": m.libtorch, "fold": m.fold,
        "training": {"params": m.training.params, "epochs_run": 2_usize, "best_epoch": 2_usize,
            "windows_series_sha256": m.training.windows_series_sha256, "train_windows": 100_usize},
        "metrics": {"test": m.metrics.test, "table": m.metrics.table},
        "golden": "golden.json",
        "row_modules": {"files": files,
            "signature": "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 8] float32: output row r of model.pt, computing steps 0..=r only",
            "use": "a node that publishes one horizon k runs the module of row (newest-input index + k): the LSTM is causal, so it skips the later steps"},
        "native": {"weights": "lstm.safetensors", "weights_sha256": "a".repeat(64),
            "layout": "safetensors, float32: w_ih (8, 200, 8), w_hh (8, 200, 50), b_ih and b_hh (8, 200), head_w (8, 50), head_b (8): PyTorch's nn.LSTM / nn.Linear parameters of the eight models stacked, gates in the order input, forget, cell, output; input_mean, input_std (8) and output_mean, output_std (8): y = head(LSTM((x - input_mean) / input_std)) * output_std + output_mean",
            "use": format!("the same numbers as model.pt (its golden outputs reproduce to {:e}); the node runs them with its own kernel instead of the TorchScript interpreter", 1e-5_f32)},
    });
    let want = serde_json::to_vec_pretty(&old).unwrap();
    let got = m.to_json().unwrap();
    assert_eq!(String::from_utf8(got).unwrap(), String::from_utf8(want).unwrap());
}

#[test]
fn a_written_manifest_reads_back_equal_and_rewrites_to_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    for m in [manifest(), full()] {
        let path = tmp.path().join("manifest.json");
        m.write(&path).unwrap();
        let back = Manifest::read(&path).unwrap();
        back.check().unwrap();
        assert_eq!(back, m);
        assert_eq!(back.to_json().unwrap(), std::fs::read(&path).unwrap());
    }
}

#[test]
fn another_major_version_is_refused_for_its_version_before_any_other_field() {
    let mut v = as_json(&manifest());
    v["format"] = json!("dyad synthetic-therapist bundle 2");
    // A version 2 manifest may lack what version 1 requires: the version is what to report.
    v.as_object_mut().unwrap().remove("rate_hz");
    let e = parse(&v).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!(
            "{PATH}: field `format` is \"dyad synthetic-therapist bundle 2\": "
        )) && e.contains("reads major version 1"),
        "{e}"
    );
    for (format, want) in [
        (
            json!("something else 2"),
            "\"something else 2\": expected \"dyad synthetic-therapist bundle MAJOR[.MINOR]\"",
        ),
        (json!(1), "field `format` is 1: "),
        (json!(null), "field `format` is missing: "),
    ] {
        v["format"] = format;
        let e = parse(&v).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
    v.as_object_mut().unwrap().remove("format");
    let e = parse(&v).unwrap_err().to_string();
    assert!(e.contains("field `format` is missing"), "{e}");
}

#[test]
fn a_higher_minor_version_with_fields_this_reader_does_not_know_is_read() {
    let mut v = as_json(&manifest());
    v["format"] = json!("dyad synthetic-therapist bundle 1.3");
    v["added_in_1_3"] = json!({"anything": [1, 2]});
    v["horizon"]["also_new"] = json!(true);
    let m = parse(&v).unwrap();
    m.check().unwrap();
    assert_eq!((m.format.major, m.format.minor), (1, 3));
    assert_eq!(m.horizon, manifest().horizon);
}

#[test]
fn a_missing_required_field_is_refused_naming_it_and_the_file() {
    for field in [
        "rate_hz",
        "horizon",
        "golden",
        "module",
        "inputs",
        "units",
        "window",
        "target_offsets",
        "joints",
        "libtorch",
        "fold",
        "training",
        "metrics",
        "mirroring",
        "normalisation",
    ] {
        let mut v = as_json(&manifest());
        v.as_object_mut().unwrap().remove(field);
        let e = parse(&v).unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, BundleError::Parse { .. }), "{text}");
        assert!(
            text.starts_with(PATH) && text.contains(&format!("missing field `{field}`")),
            "{text}"
        );
    }
    let mut v = as_json(&manifest());
    v["horizon"].as_object_mut().unwrap().remove("rule");
    let e = parse(&v).unwrap_err().to_string();
    assert!(e.contains("missing field `rule`"), "{e}");
}

#[test]
fn row_modules_and_native_weights_are_optional_and_row_keys_must_be_rows() {
    let mut v = as_json(&full());
    let m = parse(&v).unwrap();
    assert_eq!(m.row_modules.unwrap().files[&9], "rows/row_09.pt");
    v["row_modules"]["files"]["x"] = json!("rows/x.pt");
    let e = parse(&v).unwrap_err().to_string();
    assert!(e.contains("field `row_modules.files` has key \"x\""), "{e}");
    v["row_modules"]["files"] = json!({"07": "rows/row_07.pt"});
    assert!(
        parse(&v).is_err(),
        "a key must be written as the row it rewrites to"
    );
    let old = parse(&as_json(&manifest())).unwrap();
    assert_eq!((old.row_modules, old.native), (None, None));
}

#[test]
fn a_manifest_that_fails_its_check_is_not_written() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("manifest.json");
    let mut m = manifest();
    m.rate_hz = -3.0;
    let e = m.write(&path).unwrap_err().to_string();
    assert!(e.contains("field `rate_hz` is -3"), "{e}");
    assert!(!path.exists());
    let e = m.check().unwrap_err().in_file(&path).to_string();
    assert!(
        e.starts_with(&format!("{}: field `rate_hz`", path.display())),
        "{e}"
    );
}

#[test]
fn an_identity_bundle_names_its_patient_and_no_other_bundle_does() {
    let mut m = manifest();
    m.fold = "identity".into();
    let e = m.check().unwrap_err().to_string();
    assert!(
        e.contains("field `patient`") && e.contains("package.patient"),
        "{e}"
    );
    m.patient = Some("PT3".into());
    m.check().unwrap();
    assert_eq!(as_json(&m)["patient"], "PT3");
    m.fold = "all".into();
    let e = m.check().unwrap_err().to_string();
    assert!(e.contains("fold all holds no patient's identity"), "{e}");
    assert!(
        as_json(&manifest()).get("patient").is_none(),
        "absent from other bundles"
    );
}

fn golden(batch: usize) -> Golden {
    let values = |shift: f32| -> Vec<f32> {
        (0..batch * 400)
            .map(|i| (i as f32 * 0.37 + shift).sin())
            .collect()
    };
    Golden {
        note: Some(text::GOLDEN_NOTE.into()),
        input: Windows::new(values(0.0)).unwrap(),
        models: [(
            "model.pt".to_string(),
            GoldenEntry {
                sha256: Some("b".repeat(64)),
                output: Windows::new(values(1.0)).unwrap(),
            },
        )]
        .into(),
    }
}

#[test]
fn golden_vectors_have_the_bytes_of_the_untyped_writer_and_read_back() {
    let g = golden(4);
    // `nested` in src/job/st.rs at 8921a2c.
    let nested = |values: &[f32]| -> Value {
        Value::Array(
            values
                .chunks(400)
                .map(|w| Value::Array(w.chunks(8).map(|r| json!(r)).collect()))
                .collect(),
        )
    };
    let old = json!({
        "note": "Outputs of model.pt on the input below (raw units, float32, CPU), written by dyad package.",
        "input": nested(g.input.values()),
        "models": {"model.pt": {"sha256": "b".repeat(64), "output": nested(g.models["model.pt"].output.values())}},
    });
    assert_eq!(g.to_json().unwrap(), serde_json::to_vec_pretty(&old).unwrap());
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("golden.json");
    g.write(&path).unwrap();
    let back = Golden::read(&path).unwrap();
    assert_eq!(back, g, "every f32 survives its f64 digits");
    assert_eq!(back.input.batch(), 4);
}

#[test]
fn golden_input_may_be_one_bare_window_as_the_authors_wrote_it() {
    let g = golden(1);
    let mut v: Value = serde_json::from_slice(&g.to_json().unwrap()).unwrap();
    for input in [v["input"][0].clone(), v["input"].clone()] {
        v["input"] = input;
        v.as_object_mut().unwrap().remove("note");
        v["models"]["model.pt"].as_object_mut().unwrap().remove("sha256");
        let back = Golden::from_json(&serde_json::to_vec(&v).unwrap(), Path::new("golden.json")).unwrap();
        assert_eq!(back.input, g.input);
        assert_eq!((back.note, back.models["model.pt"].sha256.clone()), (None, None));
    }
}

#[test]
fn golden_problems_name_the_field() {
    let v: Value = serde_json::from_slice(&golden(2).to_json().unwrap()).unwrap();
    let refusal = |edit: &dyn Fn(&mut Value)| -> String {
        let mut v = v.clone();
        edit(&mut v);
        Golden::from_json(&serde_json::to_vec(&v).unwrap(), Path::new("g.json"))
            .unwrap_err()
            .to_string()
    };
    let e = refusal(&|v| v["input"][1][3][2] = json!("x"));
    assert!(
        e.starts_with("g.json: field `input` is not all numbers (found \"x\")"),
        "{e}"
    );
    let e = refusal(&|v| {
        v["input"][1].as_array_mut().unwrap().pop();
    });
    assert!(
        e.contains("field `input` is 792 numbers") && e.contains("multiple of 400"),
        "{e}"
    );
    let e = refusal(&|v| {
        v["models"]["model.pt"]["output"].as_array_mut().unwrap().pop();
    });
    assert!(
        e.contains("field `models.model.pt.output` is 1 windows: the input holds 2"),
        "{e}"
    );
    let e = refusal(&|v| {
        v.as_object_mut().unwrap().remove("input");
    });
    assert!(e.contains("missing field `input`"), "{e}");
    let e = refusal(&|v| {
        v["models"]["model.pt"].as_object_mut().unwrap().remove("output");
    });
    assert!(e.contains("missing field `output`"), "{e}");
}
