//! Latency of one window through the native kernel on this thread: the whole window and one
//! row, on every instruction set the CPU has. Weights are seeded random numbers of the real
//! sizes (the cost does not depend on their values).
//!
//! `cargo run --release -p dyad-kernel --example kernel_latency [CALLS]`

use dyad_kernel::{Isa, LstmWeights, NativeLstm, GROUPS, HIDDEN, INPUTS, STEPS};
use std::time::Instant;

fn filled(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            (((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) as f32 / (1 << 24) as f32 - 0.5)
                * 0.2
        })
        .collect()
}

fn percentiles(mut us: Vec<f64>) -> (f64, f64, f64) {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() - 1) as f64 * q) as usize];
    (at(0.5), at(0.99), us[us.len() - 1])
}

fn main() {
    let calls: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20_000);
    let g4h = GROUPS * 4 * HIDDEN;
    let weights = LstmWeights {
        w_ih: filled(g4h * INPUTS, 1),
        w_hh: filled(g4h * HIDDEN, 2),
        b_ih: filled(g4h, 3),
        b_hh: filled(g4h, 4),
        head_w: filled(GROUPS * HIDDEN, 5),
        head_b: filled(GROUPS, 6),
        input_mean: vec![0.0; INPUTS],
        input_std: vec![1.0; INPUTS],
        output_mean: vec![0.0; GROUPS],
        output_std: vec![1.0; GROUPS],
    };
    let window = filled(STEPS * INPUTS, 7);
    let mut isas = vec![Isa::Portable];
    if Isa::detect() != Isa::Portable {
        isas.push(Isa::detect());
    }
    println!("{calls} calls each, one thread; microseconds");
    println!(
        "{:<10} {:<14} {:>8} {:>8} {:>8}",
        "isa", "output", "p50", "p99", "max"
    );
    for isa in isas {
        let mut k = NativeLstm::with_isa(&weights, isa).unwrap();
        let mut out = [0.0f32; GROUPS];
        for (label, row) in [
            ("window (50)", None),
            ("row 25", Some(25usize)),
            ("row 49", Some(49)),
        ] {
            let mut us = Vec::with_capacity(calls);
            for _ in 0..calls {
                let t = Instant::now();
                match row {
                    None => drop(std::hint::black_box(k.forward(&window).unwrap())),
                    Some(r) => k.row_into(&window, r, &mut out).unwrap(),
                }
                us.push(t.elapsed().as_secs_f64() * 1e6);
            }
            std::hint::black_box(&out);
            let (p50, p99, max) = percentiles(us);
            println!(
                "{:<10} {:<14} {:>8.1} {:>8.1} {:>8.1}",
                isa.name(),
                label,
                p50,
                p99,
                max
            );
        }
    }
}
