//! Milliseconds per training step (batch 256, forward + backward + Adam) of the grouped
//! recurrence against eight separate `nn::lstm` modules, same libtorch, same thread count.
//! `cargo run --release -p dyad-lstm --example step_bench [threads]`

use tch::{nn, nn::Module, nn::OptimizerConfig, nn::RNN, Device, Kind, Tensor};

fn time(label: &str, steps: usize, mut f: impl FnMut()) {
    f();
    let t = std::time::Instant::now();
    for _ in 0..steps {
        f();
    }
    let ms = t.elapsed().as_secs_f64() * 1000.0 / steps as f64;
    println!(
        "{label}: {ms:.1} ms per step, {:.0} windows/s",
        256.0 / ms * 1000.0
    );
}

fn main() {
    // As `dyad job` runs libtorch (dyad_lstm::keep_freed_memory says why).
    dyad_lstm::keep_freed_memory();
    let threads: i32 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1);
    tch::set_num_threads(threads);
    println!("threads {threads}");
    let x = Tensor::randn([256, 50, 8], (Kind::Float, Device::Cpu));
    let y = Tensor::randn([256, 50, 8], (Kind::Float, Device::Cpu));
    let vs = nn::VarStore::new(Device::Cpu);
    let g = dyad_lstm::GroupedLstm::new(&vs.root(), 0);
    let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
    time("grouped", 10, || {
        let loss = g.forward(&x, None).mse_loss(&y, tch::Reduction::Mean);
        opt.backward_step(&loss);
    });
    let vs2 = nn::VarStore::new(Device::Cpu);
    let models: Vec<(nn::LSTM, nn::Linear)> = (0..8)
        .map(|i| {
            let p = vs2.root() / format!("m{i}");
            (
                nn::lstm(
                    &p / "lstm",
                    8,
                    50,
                    nn::RNNConfig {
                        batch_first: true,
                        ..Default::default()
                    },
                ),
                nn::linear(&p / "linear", 50, 1, Default::default()),
            )
        })
        .collect();
    let mut opt2 = nn::Adam::default().build(&vs2, 1e-3).unwrap();
    time("eight nn::lstm", 10, || {
        let outs: Vec<Tensor> = models.iter().map(|(l, h)| h.forward(&l.seq(&x).0)).collect();
        let loss = Tensor::cat(&outs, -1).mse_loss(&y, tch::Reduction::Mean);
        opt2.backward_step(&loss);
    });
}
