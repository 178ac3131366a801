//! `dyad model verify` on the authors' real TorchScript files: the binary links libtorch and
//! runs with no LD_LIBRARY_PATH (rpath), and reproduces PyTorch's golden outputs.

mod common;

use common::*;

#[test]
fn verifies_the_authors_models_without_library_path() {
    let a = authors();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dyad"))
        .env_remove("LD_LIBRARY_PATH")
        .args(["model", "verify", "--golden"])
        .arg(a.join("golden.json"))
        .arg(a.join("stacked_model.pt"))
        .arg(a.join("stacked_future_model.pt"))
        .output()
        .unwrap();
    let text = stdout(&out);
    assert!(out.status.success(), "{text}{}", stderr(&out));
    assert_eq!(text.matches("ok ").count(), 2, "{text}");
    assert_eq!(text.matches("sha256 matches").count(), 2, "{text}");
}

#[test]
fn a_model_missing_from_the_golden_file_is_an_error() {
    let tmp = tempfile::tempdir().unwrap();
    let copy = tmp.path().join("renamed.pt");
    std::fs::copy(authors().join("stacked_model.pt"), &copy).unwrap();
    let o = dyad(&[
        "model",
        "verify",
        "--golden",
        authors().join("golden.json").to_str().unwrap(),
        copy.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no entry for `renamed.pt`"), "{}", stderr(&o));
}
