//! The modules `scripts/bench-inference` times: our traced window module and one row module,
//! made from the authors' weights (`shared/models/authors/stacked_future_model.pt`, which has
//! no normalisation: the same model as their file, in our formulation) and, when a bundle and
//! candidate model folders are given, from the trained model whose predictions are that
//! bundle's golden vectors. Each module is loaded back and checked against the golden outputs
//! (PyTorch's, for the authors'); one JSON line per module.
//! `trace_inference OUT_DIR ROW [BUNDLE_DIR MODEL_DIR...]`

use dyad_lstm::{from_native_weights, trace, Output, TrainedLstm};
use dyad_torchscript::{authors_weights, Model};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use tch::Tensor;

/// The bound between two f32 implementations of the LSTMs (the golden check's).
const BOUND: f64 = dyad_tolerance::LSTM_OUTPUT as f64;

fn numbers(v: &Value, out: &mut Vec<f32>) {
    match v {
        Value::Array(items) => items.iter().for_each(|i| numbers(i, out)),
        Value::Number(n) => out.push(n.as_f64().expect("a number") as f32),
        other => panic!("expected numbers, found {other}"),
    }
}

/// (input (B, 50, 8), output (B, 50, 8)) of entry `name` of a golden file.
fn golden(path: &Path, name: &str) -> (Tensor, Tensor) {
    let v: Value = serde_json::from_slice(&std::fs::read(path).expect("golden file")).expect("JSON");
    let (mut x, mut y) = (vec![], vec![]);
    numbers(&v["input"], &mut x);
    numbers(&v["models"][name]["output"], &mut y);
    (
        Tensor::from_slice(&x).view([-1, 50, 8]),
        Tensor::from_slice(&y).view([-1, 50, 8]),
    )
}

fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().max().double_value(&[])
}

/// Loads `path` back and reports its largest max |diff| from `want` on `x` over several calls
/// (the executor optimises the graph after profiling the first ones).
fn check(label: &str, path: &Path, x: &Tensor, want: &Tensor) {
    let module = tch::CModule::load(path).expect("traced module loads");
    let d = (0..5)
        .map(|_| max_diff(&tch::no_grad(|| module.forward_ts(&[x])).expect("forward"), want))
        .fold(0.0, f64::max);
    println!(
        "{}",
        json!({"module": label, "path": path, "max_abs_diff": d, "bound": BOUND, "within_bound": d <= BOUND})
    );
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 || args.len() == 3 {
        eprintln!("usage: trace_inference OUT_DIR ROW [BUNDLE_DIR MODEL_DIR...]");
        std::process::exit(2);
    }
    tch::set_num_threads(1);
    let out = PathBuf::from(&args[0]);
    let row: usize = args[1].parse().expect("ROW is a number");
    std::fs::create_dir_all(&out).expect("OUT_DIR");
    let authors = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/models/authors");
    let file = "stacked_future_model.pt";
    let weights = Model::load(&authors.join(file))
        .and_then(|m| authors_weights(&m))
        .expect("the authors' module loads, in their layout");
    let (lstm, identity) = from_native_weights(&weights).expect("the authors' weights");
    let (x, y) = golden(&authors.join("golden.json"), file);
    let (window, rows) = (
        out.join("authors_window.pt"),
        out.join(format!("authors_row{row}.pt")),
    );
    trace(&lstm, &identity, Output::Window, &window).expect("trace");
    trace(&lstm, &identity, Output::Row(row), &rows).expect("trace");
    check("ours, authors' weights, window", &window, &x, &y);
    check("ours, authors' weights, row", &rows, &x, &y.select(1, row as i64));

    let Some(bundle) = args.get(2).map(PathBuf::from) else {
        return;
    };
    let (x, y) = golden(&bundle.join("golden.json"), "model.pt");
    let found = args[3..].iter().find_map(|dir| {
        let m = TrainedLstm::load(Path::new(dir)).ok()?;
        (max_diff(&m.predict_raw(&x), &y) <= BOUND).then_some(m)
    });
    let Some(model) = found else {
        eprintln!(
            "none of the model folders reproduces {}/golden.json",
            bundle.display()
        );
        std::process::exit(1);
    };
    let (window, rows) = (
        out.join("model_window.pt"),
        out.join(format!("model_row{row}.pt")),
    );
    model.trace(&window).expect("trace");
    model.trace_row(&rows, row).expect("trace");
    check("ours, bundle's model, window", &window, &x, &y);
    check("ours, bundle's model, row", &rows, &x, &y.select(1, row as i64));
}
