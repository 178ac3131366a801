//! A patient's calibration that refits the model's heads (issue 21): the node runs them in its
//! native kernel, checks them against their golden vectors first, and refuses what cannot
//! run them. The golden vectors here come from the TorchScript module, not the kernel: heads
//! that scale each output's raw head by s and add d around the output's mean m give
//! y' = s·(y − m) + m + d for every row, whatever the hidden state.

mod common;

use common::{bundle_from_authors, golden_rows, manifest, native_bundle};
use dyad_bundle::{CalibrationMethod, Correction, Heads, PatientCalibration, Windows};
use dyad_node::{Bundle, Kernel, Source};
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::GoldenFile;
use std::path::Path;
use std::time::Duration;

const SCALE: [f64; 8] = [1.1, 0.9, 1.0, 1.2, 0.8, 1.0, 1.05, 0.95];
const SHIFT: [f64; 8] = [0.05, -0.03, 0.02, 0.0, 0.1, -0.1, 0.0, 0.04];

fn heads_of(dir: &Path) -> Heads {
    let model = dyad_torchscript::Model::load(&dir.join("model.pt")).unwrap();
    let mut weights = dyad_torchscript::authors_weights(&model).unwrap();
    weights.identity_normalisation();
    let mut raw = weights.raw_heads();
    for (f, w) in raw.iter_mut().enumerate() {
        w.iter_mut().for_each(|v| *v *= SCALE[f]);
        *w.last_mut().unwrap() += SHIFT[f];
    }
    Heads {
        weights: raw,
        ridge_per_row: vec![1e-2; 8],
    }
}

/// The module's outputs, each row moved as the heads move it.
fn moved(y: &[f32]) -> Vec<f32> {
    y.iter()
        .enumerate()
        .map(|(i, v)| (SCALE[i % 8] * f64::from(*v) + SHIFT[i % 8]) as f32)
        .collect()
}

/// Adds PT7's heads calibration, its golden vectors the module's outputs moved.
fn add_heads(dir: &Path) -> Vec<f32> {
    let calibration = PatientCalibration::new(
        "PT7",
        (
            Correction::identity(CalibrationMethod::Heads),
            Some(heads_of(dir)),
        ),
        "a test".into(),
        Some(60.0),
        100,
    );
    let model = dyad_torchscript::Model::load(&dir.join("model.pt")).unwrap();
    let mut from_module = |_: &Heads, input: &Windows| {
        let w = dyad_torchscript::Window::new(input.values().to_vec()).map_err(|e| e.to_string())?;
        Ok(moved(&model.forward(&w).map_err(|e| e.to_string())?.values))
    };
    dyad_bundle::add_calibration(dir, &calibration, Some(&mut from_module)).unwrap();
    let golden = GoldenFile::read(&dir.join("golden.json")).unwrap();
    golden.models["calibration/PT7.json"].output.values.clone()
}

#[test]
fn a_patient_s_heads_run_in_the_native_kernel_and_reproduce_their_golden_vectors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = native_bundle(&tmp.path().join("b"));
    let expected = add_heads(&dir);
    let mut bundle = Bundle::open(&Source::Bundle(dir.clone())).unwrap();
    assert_eq!(bundle.check_calibrations().unwrap().len(), 1);
    bundle.select_patient("PT7").unwrap();
    let p = bundle.patient.as_ref().unwrap();
    assert!(
        p.heads.is_some() && p.max_abs_diff <= LSTM_OUTPUT,
        "{}",
        p.max_abs_diff
    );
    assert_eq!(bundle.native.as_ref().unwrap().heads_of.as_deref(), Some("PT7"));
    // Checking every calibration again leaves the chosen patient's heads in the kernel.
    bundle.check_calibrations().unwrap();
    assert_eq!(bundle.native.as_ref().unwrap().heads_of.as_deref(), Some("PT7"));

    // TorchScript's modules hold the model's own heads: refused, naming the fix.
    let err = bundle
        .resolve_kernel(Kernel::Torchscript)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("PT7") && err.contains("native kernel") && err.contains("kernel = \"auto\""),
        "{err}"
    );
    assert_eq!(bundle.resolve_kernel(Kernel::Auto).unwrap(), Kernel::Native);

    // The engine, sample by sample, gives the golden window's rows as the heads move them.
    let mut valid = common::wide_open(&bundle, 3);
    valid.params.kernel = Kernel::Auto;
    let row = bundle.layout.row(3);
    let mut engine = bundle.into_engine(&valid).unwrap();
    let mut last = None;
    for (i, sample) in golden_rows().iter().enumerate() {
        last = engine
            .on_sample(Duration::from_micros(3003 * i as u64), sample)
            .output;
    }
    let out = last.unwrap();
    for f in 0..8 {
        let want = f64::from(expected[row * 8 + f]);
        assert!(
            (out.state[f] - want).abs() <= f64::from(LSTM_OUTPUT),
            "feature {f}: {} vs {want}",
            out.state[f]
        );
    }

    // Back to no patient: the model's own heads.
    let mut bundle = Bundle::open(&Source::Bundle(dir)).unwrap();
    bundle.select_patient("PT7").unwrap();
    bundle.select_patient("").unwrap();
    assert_eq!(bundle.native.as_ref().unwrap().heads_of, None);
}

#[test]
fn heads_that_do_not_reproduce_or_cannot_run_refuse_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = native_bundle(&tmp.path().join("b"));
    add_heads(&dir);
    // Golden vectors that the heads do not give.
    let path = dir.join("golden.json");
    let mut g: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let first = &mut g["models"]["calibration/PT7.json"]["output"][0][0][0];
    *first = serde_json::json!(first.as_f64().unwrap() + 0.01);
    std::fs::write(&path, g.to_string()).unwrap();
    let mut bundle = Bundle::open(&Source::Bundle(dir.clone())).unwrap();
    let err = bundle.select_patient("PT7").unwrap_err().to_string();
    assert!(
        err.contains("PT7.json") && err.contains("does not reproduce"),
        "{err}"
    );

    // A bundle without weights for the native kernel cannot run a patient's heads.
    let old = bundle_from_authors(&tmp.path().join("old"), &manifest());
    std::fs::create_dir_all(old.join("calibration")).unwrap();
    let copied = |f: &str| std::fs::copy(dir.join(f), old.join(f)).unwrap();
    copied("calibration/PT7.json");
    let mut m = dyad_bundle::Manifest::read(&old.join("manifest.json")).unwrap();
    let sha256 = dyad_files::sha256_file(&old.join("calibration/PT7.json"))
        .unwrap()
        .0;
    m.calibrations.insert(
        "PT7".into(),
        dyad_bundle::CalibrationRef {
            file: "calibration/PT7.json".into(),
            sha256,
        },
    );
    m.write(&old.join("manifest.json")).unwrap();
    let mut g = dyad_bundle::Golden::read(&old.join("golden.json")).unwrap();
    let pinned = dyad_bundle::Golden::read(&dir.join("golden.json")).unwrap();
    g.models.insert(
        "calibration/PT7.json".into(),
        pinned.models["calibration/PT7.json"].clone(),
    );
    g.write(&old.join("golden.json")).unwrap();
    let mut bundle = Bundle::open(&Source::Bundle(old)).unwrap();
    let err = bundle.select_patient("PT7").unwrap_err().to_string();
    assert!(
        err.contains("only the native kernel runs") && err.contains("--method affine"),
        "{err}"
    );
}
