//! Opening models for the robot: the authors' published TorchScript files reproduce
//! golden.json through the node's own data path, and anything that does not check out
//! refuses to start with a message naming the problem.

mod common;

use common::{authors, bundle_from_authors, golden_rows, manifest, native_bundle};
use dyad_bundle::{FormatVersion, Manifest};
use dyad_node::{Bundle, Engine, Kernel, NodeError, Source};
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::GoldenFile;
use std::time::Duration;

fn open_authors(file: &str, target_offset: i64) -> Bundle {
    Bundle::open(&Source::Model {
        path: authors().join(file),
        golden: None,
        target_offset,
    })
    .unwrap()
}

/// Parameters under which the guard never alters an output (to compare raw numbers).
fn wide_open(bundle: &Bundle, future_distance: usize) -> dyad_node::Valid {
    common::wide_open(bundle, future_distance)
}

#[test]
fn the_authors_models_reproduce_golden_json_through_the_node() {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    for (file, offset, horizons) in [
        ("stacked_model.pt", -48, 0..=1),
        ("stacked_future_model.pt", -24, 0..=25),
    ] {
        let expected = &golden.models[file].output.values;
        let mut bundle = open_authors(file, offset);
        assert!(
            bundle.golden_max_abs_diff <= LSTM_OUTPUT,
            "{file}: {}",
            bundle.golden_max_abs_diff
        );
        for k in horizons {
            let row = bundle.layout.row(k);
            let valid = wide_open(&bundle, k);
            let layout = bundle.layout.clone();
            let mut engine = Engine::new(&mut bundle.model, layout, &valid);
            let out = run_golden_window(&mut engine);
            assert_row(&out, expected, row, &format!("{file} horizon {k}"));
        }
    }
}

#[test]
fn a_bundle_folder_opens_and_reads_its_manifest() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = bundle_from_authors(&tmp.path().join("b"), &manifest());
    let bundle = Bundle::open(&Source::Bundle(dir.clone())).unwrap();
    assert_eq!(bundle.layout.newest_output_row, 24);
    assert_eq!(bundle.layout.max_future_distance, 25);
    assert_eq!(bundle.layout.joints[3], "right_knee");
    assert_eq!(bundle.manifest_path, Some(dir.join("manifest.json")));
}

#[test]
fn a_bundle_that_holds_one_patient_s_identity_runs_for_that_patient_only() {
    let tmp = tempfile::tempdir().unwrap();
    let mut m = manifest();
    m.fold = "identity".into();
    m.patient = Some("PT3".into());
    let dir = bundle_from_authors(&tmp.path().join("b"), &m);
    let mut bundle = Bundle::open(&Source::Bundle(dir)).unwrap();
    assert_eq!(bundle.own_patient.as_deref(), Some("PT3"));
    for other in ["PT2", ""] {
        let e = bundle.select_patient(other).unwrap_err().to_string();
        assert!(
            e.contains("holds PT3's identity") && e.contains("patient = \"PT3\""),
            "{other:?}: {e}"
        );
    }
    // Its own patient needs no calibration: the identity is in the weights.
    bundle.select_patient("PT3").unwrap();
    assert!(bundle.patient.is_none());
}

fn refusal(source: &Source) -> String {
    match Bundle::open(source) {
        Ok(_) => panic!("{source:?} must be refused"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn golden_vectors_that_do_not_reproduce_refuse_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = bundle_from_authors(&tmp.path().join("b"), &manifest());
    let path = dir.join("golden.json");
    let mut golden: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let first = &mut golden["models"]["model.pt"]["output"][0][10][3];
    *first = serde_json::json!(first.as_f64().unwrap() + 1e-3);
    std::fs::write(&path, serde_json::to_vec(&golden).unwrap()).unwrap();
    let err = refusal(&Source::Bundle(dir.clone()));
    assert!(
        err.starts_with("refusing to start")
            && err.contains("does not reproduce")
            && err.contains("golden.json"),
        "{err}"
    );
    assert!(
        err.contains("max |diff| 1.0000") || err.contains("max |diff| 9.99"),
        "{err}"
    );
}

#[test]
fn a_model_with_the_wrong_output_shape_refuses_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = bundle_from_authors(&tmp.path().join("b"), &manifest());
    // A traced module (B, 50, 8) -> (B, 50, 4): loads fine, wrong contract.
    let x = tch::Tensor::zeros([1, 50, 8], (tch::Kind::Float, tch::Device::Cpu));
    let mut narrow = |xs: &[tch::Tensor]| vec![xs[0].narrow(2, 0, 4) * 2.0];
    let module = tch::CModule::create_by_tracing("Narrow", "forward", &[x], &mut narrow).unwrap();
    module.save(dir.join("model.pt")).unwrap();
    let err = refusal(&Source::Bundle(dir));
    assert!(
        err.contains("refusing to start") && err.contains("shape [1, 50, 4]"),
        "{err}"
    );
}

#[test]
fn files_that_are_not_models_refuse_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = bundle_from_authors(&tmp.path().join("b"), &manifest());
    std::fs::write(dir.join("model.pt"), b"not a TorchScript file").unwrap();
    let err = refusal(&Source::Bundle(dir.clone()));
    assert!(
        err.contains("cannot load TorchScript module") && err.contains("model.pt"),
        "{err}"
    );
    let err = refusal(&Source::Bundle(tmp.path().join("nowhere")));
    assert!(
        err.contains("manifest.json") && err.contains("--bundle takes a folder"),
        "{err}"
    );
}

/// `manifest()` edited by `edit`, in a bundle folder of its own under `dir`.
fn edited(dir: &std::path::Path, edit: impl FnOnce(&mut Manifest)) -> Source {
    let mut m = manifest();
    edit(&mut m);
    Source::Bundle(bundle_from_authors(dir, &m))
}

/// A bundle whose manifest.json is `manifest()`'s JSON edited by `edit` (for what the typed
/// manifest cannot hold: a missing field, a format that is not a version).
fn edited_json(
    dir: &std::path::Path,
    edit: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>),
) -> Source {
    let dir = bundle_from_authors(dir, &manifest());
    let mut m: serde_json::Value = serde_json::from_slice(&manifest().to_json().unwrap()).unwrap();
    edit(m.as_object_mut().unwrap());
    std::fs::write(dir.join("manifest.json"), serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    Source::Bundle(dir)
}

/// A change to a manifest that a test expects refused.
type Edit = fn(&mut Manifest);

#[test]
fn manifest_problems_name_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<(Edit, &str)> = vec![
        (
            (|m| m.inputs = vec!["patient_left_knee_rad".into(); 8]),
            "field `inputs`",
        ),
        ((|m| m.outputs.swap(0, 1)), "field `outputs`"),
        (
            // Consistent as a bundle, but not the node's 50 samples.
            (|m| {
                m.window = 100;
                m.target_offsets = [-24, 75];
            }),
            "field `window` is 100",
        ),
        (
            (|m| m.horizon.choices_samples = vec![0, 26]),
            "field `horizon.choices_samples` is [0, 26]",
        ),
        ((|m| m.rate_hz = -3.0), "field `rate_hz` is -3"),
        ((|m| m.joints.truncate(3)), "field `joints`"),
    ];
    for (i, (edit, want)) in cases.into_iter().enumerate() {
        let err = refusal(&edited(&tmp.path().join(i.to_string()), edit));
        assert!(
            err.contains(want) && err.contains("manifest.json"),
            "{want}: {err}"
        );
    }
    let err = refusal(&edited_json(&tmp.path().join("not-a-version"), |m| {
        m.insert("format".into(), serde_json::json!("something else 2"));
    }));
    assert!(err.contains("field `format` is \"something else 2\""), "{err}");
}

#[test]
fn a_manifest_of_another_major_format_version_is_refused_naming_format() {
    let tmp = tempfile::tempdir().unwrap();
    let source = edited(tmp.path(), |m| {
        m.format = FormatVersion { major: 2, minor: 0 };
    });
    let err = refusal(&source);
    assert!(
        err.starts_with("bundle ")
            && err.contains("manifest.json: field `format` is \"dyad synthetic-therapist bundle 2\"")
            && err.contains("reads major version 1"),
        "{err}"
    );
}

#[test]
fn a_manifest_missing_a_required_field_is_refused_naming_it() {
    let tmp = tempfile::tempdir().unwrap();
    for field in ["rate_hz", "horizon", "golden", "module", "joints", "window"] {
        let err = refusal(&edited_json(&tmp.path().join(field), |m| {
            m.remove(field).unwrap();
        }));
        assert!(
            err.contains("manifest.json") && err.contains(&format!("missing field `{field}`")),
            "{field}: {err}"
        );
    }
}

#[test]
fn a_manifest_of_a_higher_minor_version_with_new_fields_opens() {
    let tmp = tempfile::tempdir().unwrap();
    let source = edited_json(tmp.path(), |m| {
        m.insert(
            "format".into(),
            serde_json::json!("dyad synthetic-therapist bundle 1.4"),
        );
        m.insert("added_in_1_4".into(), serde_json::json!({"anything": true}));
    });
    let bundle = Bundle::open(&source).unwrap();
    assert_eq!(bundle.layout.newest_output_row, 24);
}

#[test]
fn a_bare_model_needs_golden_vectors_and_a_valid_target_offset() {
    let tmp = tempfile::tempdir().unwrap();
    let lone = tmp.path().join("stacked_model.pt");
    std::fs::copy(authors().join("stacked_model.pt"), &lone).unwrap();
    let err = refusal(&Source::Model {
        path: lone.clone(),
        golden: None,
        target_offset: -48,
    });
    assert!(
        err.contains("no golden vectors") && err.contains("--golden"),
        "{err}"
    );
    let ok = Bundle::open(&Source::Model {
        path: lone.clone(),
        golden: Some(authors().join("golden.json")),
        target_offset: -48,
    });
    assert!(ok.is_ok());
    let err = refusal(&Source::Model {
        path: lone,
        golden: Some(authors().join("golden.json")),
        target_offset: 3,
    });
    assert!(err.contains("target_offset"), "{err}");
    assert!(matches!(
        Bundle::open(&Source::Model {
            path: authors().join("stacked_model.pt"),
            golden: Some(tmp.path().join("missing.json")),
            target_offset: -48,
        }),
        Err(NodeError::Bundle { .. })
    ));
}

/// Every feature of `out` is golden output row `row` within the golden bound.
fn assert_row(out: &dyad_node::Output, expected: &[f32], row: usize, what: &str) {
    for f in 0..8 {
        let want = expected[row * 8 + f] as f64;
        assert!(
            (out.state[f] - want).abs() <= f64::from(LSTM_OUTPUT),
            "{what}, feature {f}: {} vs golden {want}",
            out.state[f]
        );
    }
}

/// Feeds the golden window sample by sample through `engine` and returns the output.
fn run_golden_window<P: dyad_node::Predictor>(engine: &mut Engine<P>) -> dyad_node::Output {
    let mut last = None;
    for (i, sample) in golden_rows().iter().enumerate() {
        last = engine
            .on_sample(Duration::from_micros(3003 * i as u64), sample)
            .output;
    }
    last.expect("a prediction once 50 samples are in")
}

#[test]
fn the_native_kernel_reproduces_the_authors_models_at_every_horizon() {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    for (file, offset, horizons) in [
        ("stacked_model.pt", -48, 0..=1),
        ("stacked_future_model.pt", -24, 0..=25),
    ] {
        let expected = &golden.models[file].output.values;
        let probe = open_authors(file, offset);
        let native = probe
            .native
            .as_ref()
            .expect("the authors' layout gives the native kernel its weights");
        assert!(
            native.max_abs_diff <= LSTM_OUTPUT,
            "{file}: {}",
            native.max_abs_diff
        );
        assert_eq!(probe.resolve_kernel(Kernel::Auto).unwrap(), Kernel::Native);
        for k in horizons {
            let row = probe.layout.row(k);
            let mut valid = wide_open(&probe, k);
            valid.params.kernel = Kernel::Native;
            let mut engine = open_authors(file, offset).into_engine(&valid).unwrap();
            assert!(engine.kernel().starts_with("native ("), "{}", engine.kernel());
            // The suite's second pass forces the portable path through the node as well.
            if std::env::var(dyad_kernel::KERNEL_VAR).as_deref() == Ok("portable") {
                assert_eq!(engine.kernel(), "native (portable)");
            }
            let out = run_golden_window(&mut engine);
            assert_row(&out, expected, row, &format!("{file} horizon {k}, native"));
        }
    }
}

#[test]
fn the_kernel_parameter_picks_what_runs_and_refuses_native_without_weights() {
    let tmp = tempfile::tempdir().unwrap();
    // A bundle folder as bundles were before package stage 4: TorchScript only.
    let dir = bundle_from_authors(&tmp.path().join("old"), &manifest());
    let old = Bundle::open(&Source::Bundle(dir.clone())).unwrap();
    assert!(old.native.is_none());
    assert_eq!(old.resolve_kernel(Kernel::Auto).unwrap(), Kernel::Torchscript);
    let err = old.resolve_kernel(Kernel::Native).unwrap_err().to_string();
    assert!(
        err.contains("kernel") && err.contains("native.weights") && err.contains("torchscript"),
        "{err}"
    );
    let mut valid = wide_open(&old, 1);
    valid.params.kernel = Kernel::Torchscript;
    let engine = Bundle::open(&Source::Bundle(dir))
        .unwrap()
        .into_engine(&valid)
        .unwrap();
    assert_eq!(engine.kernel(), "torchscript");

    // The same model with its weights beside it, as the package stage writes them.
    let dir = native_bundle(&tmp.path().join("new"));
    let new = Bundle::open(&Source::Bundle(dir.clone())).unwrap();
    let native = new.native.as_ref().expect("native.weights in the manifest");
    assert_eq!(native.source, dir.join("lstm.safetensors"));
    assert!(native.max_abs_diff <= LSTM_OUTPUT);
    let golden = GoldenFile::read(&dir.join("golden.json")).unwrap();
    let mut valid = wide_open(&new, 3);
    valid.params.kernel = Kernel::Auto;
    let mut engine = new.into_engine(&valid).unwrap();
    let out = run_golden_window(&mut engine);
    assert_row(
        &out,
        &golden.models["model.pt"].output.values,
        24 + 3,
        "bundle horizon 3, auto",
    );
}

#[test]
fn native_weights_that_do_not_reproduce_the_module_refuse_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = native_bundle(&tmp.path().join("b"));
    let path = dir.join("lstm.safetensors");
    let mut w = dyad_torchscript::read_weights(&path).unwrap();
    w.w_hh[123] += 0.05;
    dyad_torchscript::write_weights(&w, &path).unwrap();
    let err = refusal(&Source::Bundle(dir.clone()));
    assert!(
        err.starts_with("refusing to start")
            && err.contains("lstm.safetensors")
            && err.contains("does not reproduce"),
        "{err}"
    );
    std::fs::write(&path, b"not safetensors").unwrap();
    let err = refusal(&Source::Bundle(dir));
    assert!(err.contains("lstm.safetensors"), "{err}");
}
