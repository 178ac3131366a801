//! The rate (GFLOP/s) of matrixmultiply's sgemm on this CPU, on a big product and on the
//! shapes of the recurrent steps, at one thread, after the rate of the FMA units alone (fused
//! multiply-adds with no loads, the widest vectors the CPU has): the ceilings the native
//! engine's products work against (BENCHMARKS.md, "Session 22" and "Session 26").
//! `cargo run --release -p dyad-bptt --example gemm_rate`

use std::time::Instant;

/// How A or B is stored: row-major, or as the transpose of a row-major matrix.
#[derive(Clone, Copy)]
enum Layout {
    Rows,
    Transposed,
}

/// (row stride, column stride) of an r × c operand stored as `layout`.
fn strides(layout: Layout, (r, c): (usize, usize)) -> (isize, isize) {
    match layout {
        Layout::Rows => (c as isize, 1),
        Layout::Transposed => (1, r as isize),
    }
}

/// C (m × n) += A (m × k) · B (k × n), C row-major, A and B as given; the best of five timings
/// of `reps` products.
fn rate((m, k, n): (usize, usize, usize), (la, lb): (Layout, Layout), reps: usize) -> f64 {
    let (ars, acs) = strides(la, (m, k));
    let (brs, bcs) = strides(lb, (k, n));
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0.0f32; m * n];
    let mut product = || {
        // SAFETY: every pointer and stride describes the row-major buffer above it.
        unsafe {
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                ars,
                acs,
                b.as_ptr(),
                brs,
                bcs,
                1.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            )
        }
    };
    for _ in 0..3 {
        product();
    }
    let mut best = f64::MAX;
    for _ in 0..5 {
        let started = Instant::now();
        for _ in 0..reps {
            product();
        }
        best = best.min(started.elapsed().as_secs_f64() / reps as f64);
    }
    2.0 * (m * k * n) as f64 / best / 1e9
}

/// Independent chains of fused multiply-adds, enough to cover the units' latency: the CPU's
/// peak f32 rate at one thread, on AVX-512F where it has it, else AVX2 + FMA.
#[cfg(target_arch = "x86_64")]
fn fma_peak() -> Option<(f64, &'static str)> {
    use std::arch::x86_64::*;
    const CHAINS: usize = 12;
    const ROUNDS: usize = 20_000_000;

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2() -> f32 {
        let mut acc = [_mm256_set1_ps(1.0); CHAINS];
        let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        for _ in 0..ROUNDS {
            for v in acc.iter_mut() {
                *v = _mm256_fmadd_ps(*v, a, b);
            }
        }
        // Every lane summed, as the AVX-512 side does: with lane 0 alone read, the compiler
        // could run the chains one lane wide.
        let sum = acc.iter().fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
        let mut lanes = [0.0f32; 8];
        _mm256_storeu_ps(lanes.as_mut_ptr(), sum);
        lanes.iter().sum()
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn avx512() -> f32 {
        let mut acc = [_mm512_set1_ps(1.0); CHAINS];
        let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        for _ in 0..ROUNDS {
            for v in acc.iter_mut() {
                *v = _mm512_fmadd_ps(*v, a, b);
            }
        }
        _mm512_reduce_add_ps(acc.iter().fold(_mm512_setzero_ps(), |s, v| _mm512_add_ps(s, *v)))
    }

    let (lanes, what, run): (usize, _, unsafe fn() -> f32) = if is_x86_feature_detected!("avx512f") {
        (16, "AVX-512F", avx512)
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        (8, "AVX2 + FMA", avx2)
    } else {
        return None;
    };
    let mut best = f64::MAX;
    for _ in 0..3 {
        let started = Instant::now();
        // SAFETY: the CPU has the features the function is compiled for (checked above).
        std::hint::black_box(unsafe { run() });
        best = best.min(started.elapsed().as_secs_f64());
    }
    Some(((2 * lanes * CHAINS * ROUNDS) as f64 / best / 1e9, what))
}

#[cfg(not(target_arch = "x86_64"))]
fn fma_peak() -> Option<(f64, &'static str)> {
    None
}

fn main() {
    use Layout::{Rows, Transposed};
    match fma_peak() {
        Some((gflops, what)) => println!("the FMA units alone ({what}, no loads): {gflops:.1} GFLOP/s"),
        None => println!("the FMA units alone: no AVX2 + FMA or AVX-512F here"),
    }
    let rows = (Rows, Rows);
    // A chunk's products once a pass: 64 windows × 50 steps = 3 200 rows.
    for (what, shape, layout, reps) in [
        ("a big product, 2048 x 2048 x 2048", (2048, 2048, 2048), rows, 2),
        (
            "forward step, whole batch, 256 x 50 x 200",
            (256, 50, 200),
            rows,
            500,
        ),
        (
            "forward step, one chunk, 64 x 50 x 200",
            (64, 50, 200),
            rows,
            2000,
        ),
        (
            "backward step, whole batch, 256 x 200 x 50",
            (256, 200, 50),
            rows,
            500,
        ),
        (
            "backward step, one chunk, 64 x 200 x 50",
            (64, 200, 50),
            rows,
            2000,
        ),
        (
            "a chunk's inputs, x W_ih^T, 3200 x 8 x 200",
            (3200, 8, 200),
            (Rows, Transposed),
            200,
        ),
        (
            "a chunk's dW_ih, dz^T x, 200 x 3200 x 8",
            (200, 3200, 8),
            (Transposed, Rows),
            200,
        ),
        (
            "a chunk's dW_hh, dz^T h, 200 x 3200 x 50",
            (200, 3200, 50),
            (Transposed, Rows),
            100,
        ),
        (
            "a chunk's dW_ih^T, x^T dz, 8 x 3200 x 200",
            (8, 3200, 200),
            (Transposed, Rows),
            200,
        ),
        (
            "a chunk's dW_hh^T, h^T dz, 50 x 3200 x 200",
            (50, 3200, 200),
            (Transposed, Rows),
            100,
        ),
        (
            "both at once, [x h]^T dz, 58 x 3200 x 200",
            (58, 3200, 200),
            (Transposed, Rows),
            100,
        ),
        (
            "both at once, dz^T [x h], 200 x 3200 x 58",
            (200, 3200, 58),
            (Transposed, Rows),
            100,
        ),
    ] {
        let gflops = rate(shape, layout, reps);
        let (m, k, n) = shape;
        let us = 2.0 * (m * k * n) as f64 / gflops / 1e3;
        println!("{what}: {gflops:.1} GFLOP/s, {us:.1} us");
    }
}
