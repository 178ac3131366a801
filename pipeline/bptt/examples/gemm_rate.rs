//! The rate (GFLOP/s) of matrixmultiply's sgemm on this CPU, on a big product and on the
//! shapes of the recurrent steps, at one thread: the ceiling the native engine's products work
//! against (BENCHMARKS.md, "Session 22").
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

fn main() {
    use Layout::{Rows, Transposed};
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
