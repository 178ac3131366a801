//! The authors' published TorchScript models (shared/models/authors, made by nobody here)
//! reproduce PyTorch 2.13's golden outputs when run through tch, and so does the native kernel
//! on their weights, on each instruction set this CPU has.

use dyad_kernel::{Isa, NativeLstm};
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{authors_weights, max_abs_diff, GoldenFile, Model, Window};
use std::path::PathBuf;

fn authors() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/models/authors");
    assert!(
        dir.join("golden.json").exists(),
        "{} is missing (shared/ must sit beside the repository)",
        dir.display()
    );
    dir
}

#[test]
fn both_author_models_reproduce_pytorch_within_the_golden_bound() {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    assert_eq!(golden.models.len(), 2);
    for name in ["stacked_model.pt", "stacked_future_model.pt"] {
        let model = Model::load(&authors().join(name)).unwrap();
        let v = golden.verify(&model, LSTM_OUTPUT).unwrap();
        eprintln!("{name}: tch vs golden, max |diff| {:.2e}", v.max_abs_diff);
        assert!(
            v.passed(),
            "{name}: max |diff| {} (tolerance {LSTM_OUTPUT:e}), sha256 {} vs {:?}",
            v.max_abs_diff,
            v.sha256,
            v.expected_sha256
        );
    }
}

#[test]
fn a_wrong_golden_output_is_caught() {
    let mut golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    let model = Model::load(&authors().join("stacked_model.pt")).unwrap();
    let entry = golden.models.get_mut("stacked_model.pt").unwrap();
    entry.output.values[17] += 1e-3;
    let v = golden.verify(&model, LSTM_OUTPUT).unwrap();
    assert!(!v.passed() && v.max_abs_diff > 9e-4);
}

#[test]
fn batches_run_independently() {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    let model = Model::load(&authors().join("stacked_future_model.pt")).unwrap();
    let single = model.forward(&golden.input).unwrap();
    let doubled = Window::new([golden.input.values.clone(), golden.input.values.clone()].concat()).unwrap();
    let out = model.forward(&doubled).unwrap();
    assert_eq!(out.batch, 2);
    // oneDNN may block a batch of 2 differently from a batch of 1: the same model through
    // another kernel path, so the bound between two implementations applies.
    let n = single.values.len();
    for i in 0..n {
        assert!(
            (out.values[i] - single.values[i]).abs() < LSTM_OUTPUT
                && (out.values[n + i] - single.values[i]).abs() < LSTM_OUTPUT
        );
    }
}

#[test]
fn bad_files_give_errors_that_name_them() {
    let tmp = std::env::temp_dir().join(format!("dyad-bad-model-{}.pt", std::process::id()));
    std::fs::write(&tmp, b"not a model").unwrap();
    let err = Model::load(&tmp)
        .err()
        .expect("garbage must not load")
        .to_string();
    assert!(err.contains(&tmp.display().to_string()), "{err}");
    std::fs::remove_file(&tmp).unwrap();
    assert!(Window::new(vec![0.0; 399]).is_err());
}

/// The authors' weights in the native kernel on `isa`: their golden vectors, and tch's outputs
/// on the golden input and on 16 more gait-sized windows, within the golden bound.
fn kernel_reproduces_the_authors_models(isa: Isa) {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    let windows: Vec<f32> =
        (0..16)
            .flat_map(|b| {
                golden.input.values.iter().enumerate().map(move |(i, v)| {
                    v * (0.6 + 0.05 * b as f32) + 0.1 * ((i * 7 + b * 13) as f32 * 0.37).sin()
                })
            })
            .collect();
    for name in ["stacked_model.pt", "stacked_future_model.pt"] {
        let path = authors().join(name);
        let model = Model::load(&path).unwrap();
        let mut kernel = NativeLstm::with_isa(&authors_weights(&model).unwrap(), isa).unwrap();
        let v = golden
            .verify_native(&mut kernel, name, &path, LSTM_OUTPUT)
            .unwrap();
        let x = Window::new(windows.clone()).unwrap();
        let d = max_abs_diff(
            &kernel.forward(&x.values).unwrap(),
            &model.forward(&x).unwrap().values,
        );
        eprintln!(
            "{name} on {}: kernel vs golden {:.2e}, kernel vs tch on 16 windows {d:.2e}",
            isa.name(),
            v.max_abs_diff
        );
        assert!(
            v.max_abs_diff <= LSTM_OUTPUT,
            "{name} on {}: kernel vs golden max |diff| {}",
            isa.name(),
            v.max_abs_diff
        );
        assert!(
            d <= LSTM_OUTPUT,
            "{name} on {}: kernel vs tch max |diff| {d}",
            isa.name()
        );
    }
}

#[test]
fn the_portable_kernel_reproduces_the_authors_models() {
    kernel_reproduces_the_authors_models(Isa::Portable);
}

#[test]
fn the_avx2_kernel_reproduces_the_authors_models() {
    if !Isa::Avx2Fma.available() {
        eprintln!("skipped: no AVX2+FMA on this CPU");
        return;
    }
    kernel_reproduces_the_authors_models(Isa::Avx2Fma);
}
