//! The rate (GFLOP/s) of matrixmultiply's sgemm on this CPU, on a big product and on the
//! shapes of the recurrent steps, at one thread: the ceiling the native engine's products work
//! against (BENCHMARKS.md, "Session 22").
//! `cargo run --release -p dyad-bptt --example gemm_rate`

use std::time::Instant;

/// C (m × n) += A (m × k) · B (k × n), row-major; the best of five timings of `reps` products.
fn rate((m, k, n): (usize, usize, usize), reps: usize) -> f64 {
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
                k as isize,
                1,
                b.as_ptr(),
                n as isize,
                1,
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
    for (what, shape, reps) in [
        ("a big product, 2048 x 2048 x 2048", (2048, 2048, 2048), 2),
        ("forward step, whole batch, 256 x 50 x 200", (256, 50, 200), 500),
        ("forward step, one chunk, 64 x 50 x 200", (64, 50, 200), 2000),
        ("backward step, whole batch, 256 x 200 x 50", (256, 200, 50), 500),
        ("backward step, one chunk, 64 x 200 x 50", (64, 200, 50), 2000),
    ] {
        println!("{what}: {:.1} GFLOP/s", rate(shape, reps));
    }
}
