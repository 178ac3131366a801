//! The native engine alone: one training step of the eight LSTMs (a batch of 256 windows of 50
//! steps: forward, backward through time and Adam) on seeded weights and batch, at the given
//! thread count; the median of `steps` steps after a warm-up one, in windows per second. No
//! libtorch, so two checkouts of `dyad-bptt` can be timed against each other in one script
//! (BENCHMARKS.md, "Session 25").
//! `cargo run --release -p dyad-bptt --example step_rate [threads] [steps]`

use dyad_bptt::{loss_and_grad, Adam, Batch, Dims, Params, Scratch};
use std::time::Instant;

const WINDOWS: usize = 256;
const STEPS: usize = 50;

/// A seeded value in [-scale, scale) (a 64-bit LCG's high bits).
fn filled(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// The floating-point operations of one window in the products alone: a step's forward
/// x·W_ihᵀ + h·W_hhᵀ, and backward dz·W_hh and the weights' gradients dzᵀ[x h], in each LSTM.
fn products_flop(d: Dims, steps: usize) -> f64 {
    let (i, h, g4) = (d.inputs, d.hidden, 4 * d.hidden);
    (2 * g4 * ((i + h) + h + (i + h)) * steps * d.groups) as f64
}

fn main() {
    let mut args = std::env::args().skip(1);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let steps: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(15);
    let d = Dims::ST;
    // PyTorch's initialisation bound, 1/√hidden.
    let bound = 1.0 / (d.hidden as f32).sqrt();
    let mut p = Params::zeros(d);
    for (k, t) in p.tensors_mut().into_iter().enumerate() {
        let n = t.len();
        *t = filled(n, k as u64 + 1, bound);
    }
    let x = filled(WINDOWS * STEPS * d.inputs, 11, 1.0);
    let y = filled(WINDOWS * STEPS * d.groups, 12, 1.0);
    let batch = Batch {
        x: &x,
        y: &y,
        windows: WINDOWS,
        steps: STEPS,
    };
    let mut grads = Params::zeros(d);
    let mut scratch = Scratch::default();
    let mut adam = Adam::new(d);
    let mut step = || {
        loss_and_grad(d, &p, &batch, &mut grads, &mut scratch, threads).expect("a valid batch");
        adam.step(&mut p, &grads, 1e-3);
    };
    step();
    let mut ms: Vec<f64> = (0..steps)
        .map(|_| {
            let t = Instant::now();
            step();
            t.elapsed().as_secs_f64() * 1000.0
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    let rate = WINDOWS as f64 / median * 1000.0;
    println!(
        "threads {threads}: {median:.1} ms a step (median of {steps}), {rate:.0} windows/s, {:.1} GFLOP/s in the products",
        rate * products_flop(d, STEPS) / 1e9
    );
}
