//! The trainer's model and the robot's kernel agree on the same weights. Here, at the top of the
//! crate ladder, because `dyad-lstm` (training) and `dyad-torchscript` / `dyad-kernel` (the
//! robot side) do not depend on each other. The grouped recurrence equals the authors' eight
//! LSTMs: their weights loaded into it reproduce golden.json (computed by PyTorch from their
//! TorchScript files) within the golden bound; traced by us, it runs in TorchScript with the
//! native kernel's numbers.

use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{authors_weights, Model};

mod common;

use common::authors;

#[test]
fn authors_weights_in_the_grouped_recurrence_reproduce_their_golden_outputs() {
    let golden: serde_json::Value =
        serde_json::from_slice(&std::fs::read(authors().join("golden.json")).unwrap()).unwrap();
    let input: Vec<f32> = golden["input"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32))
        .collect();
    let x = tch::Tensor::from_slice(&input).view([1, 50, 8]);
    for name in ["stacked_model.pt", "stacked_future_model.pt"] {
        let weights = authors_weights(&Model::load(&authors().join(name)).unwrap()).unwrap();
        let (lstm, _identity) = dyad_lstm::from_native_weights(&weights).unwrap();
        let y: Vec<f32> = Vec::try_from(tch::no_grad(|| lstm.forward(&x, None)).flatten(0, -1)).unwrap();
        let want: Vec<f64> = golden["models"][name]["output"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        assert_eq!(y.len(), want.len());
        let err = y
            .iter()
            .zip(&want)
            .map(|(a, b)| (*a as f64 - b).abs())
            .fold(0.0, f64::max);
        assert!(err < f64::from(LSTM_OUTPUT), "{name}: max |diff| {err}");
    }
}

#[test]
fn our_trace_of_the_authors_weights_gives_the_native_kernels_numbers() {
    let golden = dyad_torchscript::GoldenFile::read(&authors().join("golden.json")).unwrap();
    let model = Model::load(&authors().join("stacked_future_model.pt")).unwrap();
    let weights = authors_weights(&model).unwrap();
    let (lstm, identity) = dyad_lstm::from_native_weights(&weights).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let traced = dir.path().join("window.pt");
    dyad_lstm::trace(&lstm, &identity, dyad_lstm::Output::Window, &traced).unwrap();
    let ours = Model::load(&traced).unwrap().forward(&golden.input).unwrap();
    let mut kernel = dyad_kernel::NativeLstm::new(&weights).unwrap();
    let native = kernel.forward(&golden.input.values).unwrap();
    let d = dyad_torchscript::max_abs_diff(&native, &ours.values);
    assert!(
        d <= LSTM_OUTPUT,
        "native kernel ({}): max |diff| {d}",
        kernel.isa().name()
    );
}
