//! Training throughput (windows/s, all eight models, train + validation pass per epoch) of
//! `dyad_lstm::train` on a window set, for `bench/train_vs_pytorch.py`, which runs the same
//! epochs with a PyTorch DataLoader loop on the same windows and threads. glibc's allocator is
//! set as `dyad job` sets it (`dyad_lstm::keep_freed_memory`).
//! `train_bench WINDOWS_DIR EPOCHS THREADS [native|libtorch]` prints one JSON line.

use dyad_lstm::{Engine, LstmParams, Schedule};
use dyad_windows::{fold_split, read_windows, Fold};

fn main() {
    // As `dyad job` runs every stage (dyad_lstm::keep_freed_memory says why); the threshold
    // goes out with the result, for the PyTorch side to run with the same.
    let kept = dyad_lstm::keep_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    let engine = match args.get(4).map(String::as_str) {
        None | Some("native") => Engine::Native,
        Some("libtorch") => Engine::Libtorch,
        Some(other) => {
            eprintln!("engine {other:?}: use native or libtorch");
            std::process::exit(2);
        }
    };
    if !(4..=5).contains(&args.len()) {
        eprintln!("usage: train_bench WINDOWS_DIR EPOCHS THREADS [native|libtorch]");
        std::process::exit(2);
    }
    let set = read_windows(std::path::Path::new(&args[1])).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    let epochs: usize = args[2].parse().expect("EPOCHS is a number");
    let threads: i32 = args[3].parse().expect("THREADS is a number");
    tch::set_num_threads(threads);
    let split = fold_split(&set, Fold::AllDyads);
    let params = LstmParams {
        epochs,
        batch_size: 256,
        learning_rate: 3e-3,
        seed: 7,
        patience: 0,
        schedule: Schedule::Constant,
        normalise: true,
        device: "cpu".into(),
        engine,
        identity: false,
    }
    .validate()
    .expect("valid parameters");
    let model = dyad_lstm::train(
        &set,
        &split.train,
        &split.validation,
        &params,
        None,
        None,
        &mut |_| {},
    )
    .expect("training runs");
    let seconds: f64 = model.meta.history.iter().map(|e| e.seconds).sum();
    println!(
        "{}",
        serde_json::json!({
            "implementation": match engine {
                Engine::Native => "dyad (native)",
                Engine::Libtorch => "dyad (libtorch)",
            },
            "threads": threads,
            "epochs": epochs,
            "train_windows": split.train.len(),
            "validation_windows": split.validation.len(),
            "seconds": seconds,
            "windows_per_s": (split.train.len() * epochs) as f64 / seconds,
            "final_validation_loss": model.meta.history.last().map(|e| e.validation_loss),
            "allocator_threshold_bytes": kept.then_some(dyad_lstm::ALLOCATOR_THRESHOLD_BYTES),
        })
    );
}
