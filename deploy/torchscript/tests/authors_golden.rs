//! The authors' published TorchScript models (shared/models/authors, made by nobody here)
//! reproduce PyTorch 2.13's golden outputs when run through tch.

use dyad_torchscript::{GoldenFile, Model, Window};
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
fn both_author_models_reproduce_pytorch_to_1e_5() {
    let golden = GoldenFile::read(&authors().join("golden.json")).unwrap();
    assert_eq!(golden.models.len(), 2);
    for name in ["stacked_model.pt", "stacked_future_model.pt"] {
        let model = Model::load(&authors().join(name)).unwrap();
        let v = golden.verify(&model, 1e-5).unwrap();
        assert!(
            v.passed(),
            "{name}: max |diff| {} (tolerance 1e-5), sha256 {} vs {:?}",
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
    let v = golden.verify(&model, 1e-5).unwrap();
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
    let n = single.values.len();
    for i in 0..n {
        assert!(
            (out.values[i] - single.values[i]).abs() < 1e-6
                && (out.values[n + i] - single.values[i]).abs() < 1e-6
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
