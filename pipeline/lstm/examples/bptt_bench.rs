//! Issue 23: one training step of the eight LSTMs (batch 256 windows of 50 steps: forward,
//! backward through time and Adam), libtorch (`GroupedLstm` through tch, autograd, our Adam)
//! against `dyad-bptt` (our own forward and backward pass on matrixmultiply's GEMM, its Adam),
//! on the same weights and batch at the given thread count; both in one process, each side's
//! median of `steps` steps after a warm-up one, with glibc's allocator set as `dyad job` sets it. Prints windows per second and the ratio.
//! `cargo run --release -p dyad-lstm --example bptt_bench [threads] [steps]`

use dyad_bptt::{loss_and_grad, Batch, Dims, Params, Scratch};
use dyad_lstm::{Adam, GroupedLstm};
use std::time::Instant;
use tch::{nn, Device, Kind, Tensor};

const WINDOWS: usize = 256;
const STEPS: usize = 50;

fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().flatten(0, -1)).unwrap()
}

fn median_ms(steps: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut ms: Vec<f64> = (0..steps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1000.0
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms[ms.len() / 2]
}

fn main() {
    // As `dyad job` runs libtorch (dyad_lstm::keep_freed_memory says why).
    dyad_lstm::keep_freed_memory();
    let mut args = std::env::args().skip(1);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let steps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(9);
    tch::set_num_threads(threads as i32);
    tch::manual_seed(5);
    let x = Tensor::randn([WINDOWS as i64, STEPS as i64, 8], (Kind::Float, Device::Cpu));
    let y = Tensor::randn([WINDOWS as i64, STEPS as i64, 8], (Kind::Float, Device::Cpu));
    let vs = nn::VarStore::new(Device::Cpu);
    let lstm = GroupedLstm::new(&vs.root(), 0);
    let d = Dims::ST;
    let mut p = Params {
        w_ih: values(&lstm.w_ih),
        w_hh: values(&lstm.w_hh),
        b_ih: values(&lstm.b_ih),
        b_hh: values(&lstm.b_hh),
        head_w: values(&lstm.head_w),
        head_b: values(&lstm.head_b),
        head_x: vec![],
    };
    let mut names: Vec<String> = vs.variables().keys().cloned().collect();
    names.sort();
    let vars = vs.variables();
    let mut adam = Adam::new(names.iter().map(|n| vars[n].shallow_clone()).collect(), 1e-3);
    let torch_ms = median_ms(steps, || {
        adam.backward_step(&lstm.forward(&x, None).mse_loss(&y, tch::Reduction::Mean));
    });
    let (xs, ys) = (values(&x), values(&y));
    let batch = Batch {
        x: &xs,
        y: &ys,
        windows: WINDOWS,
        steps: STEPS,
    };
    let mut grads = Params::zeros(d);
    let mut scratch = Scratch::default();
    let mut ours = dyad_bptt::Adam::new(d);
    let native_ms = median_ms(steps, || {
        loss_and_grad(d, &p, &batch, &mut grads, &mut scratch, threads).unwrap();
        ours.step(&mut p, &grads, 1e-3);
    });
    let rate = |ms: f64| WINDOWS as f64 / ms * 1000.0;
    println!("threads {threads}, batch {WINDOWS} x {STEPS} steps, median of {steps} steps");
    println!(
        "libtorch (GroupedLstm, autograd): {torch_ms:.1} ms per step, {:.0} windows/s",
        rate(torch_ms)
    );
    println!(
        "dyad-bptt (native):               {native_ms:.1} ms per step, {:.0} windows/s",
        rate(native_ms)
    );
    println!("ratio native / libtorch: {:.2}x", torch_ms / native_ms);
}
