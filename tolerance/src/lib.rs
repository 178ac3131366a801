//! How closely two independent floating-point implementations of the same computation must
//! agree. One constant per pair of implementations, each with where its size comes from.
//! Every comparison between two implementations (the tests, and the golden check that guards
//! what the robot runs) imports its bound from here; none writes a literal of its own, and
//! `tests/tolerances.rs` at the workspace root fails if one does.
//!
//! The bounds are absolute and in the compared quantity's own units. They are sized for any
//! x86-64 CPU: libtorch (oneDNN) and our kernel choose their code paths at run time, so the
//! same two implementations round differently on an AVX2-only AMD EPYC and an AVX-512 Intel
//! Xeon.

/// Any two f32 implementations of the Synthetic Therapist's eight LSTMs (50 steps of 8 → 50
/// cells, a linear head per step), in the model's raw output units (rad, rad/s): the native
/// kernel on either instruction set, libtorch through tch (at any batch size, with or without
/// gradients), PyTorch's `torch.jit` in Python, the golden vectors PyTorch stored with a
/// model, and an f64 transcription of the LSTM equations. This is also the golden check's
/// bound: a bundle whose model does not reproduce its golden outputs to it is refused.
///
/// Where it comes from: f32 rounds each of a step's 58-term dot products to about
/// √58 · 2⁻²⁴ ≈ 5e-7 of its magnitude, and the cell state carries that error forward through
/// up to 50 steps (the forget gate is below 1, so older errors fade, but near 1 they add up:
/// 50 × 1e-7 ≈ 5e-6 in the worst, all-aligned case; √50 × 1e-7 ≈ 7e-7 when they fall at
/// random). The kernel's polynomial exp (~2 ulp) and its reciprocal estimate with one Newton
/// step (~1 ulp) add about 2e-7 per activation. Seen on an AMD EPYC (Zen 3, AVX2 + FMA, no
/// AVX-512), the authors' two models: native kernel vs tch up to 1.79e-6 (portable path
/// 1.19e-6), kernel vs golden up to 1.07e-6, tch vs golden 3.0e-7; the node's peer test failed
/// there at 1.01e-6 against a literal 1e-6. On an Intel Xeon with AVX-512: kernel vs golden
/// 9.5e-7 (BENCHMARKS.md, session 5). 1e-5 is twice the worst-case accumulation and over five
/// times the largest difference seen, and still a hundred times below the smallest wrong
/// output the golden check must catch (a golden value off by 1e-3).
pub const LSTM_OUTPUT: f32 = 1e-5;

/// The native kernel's two instruction sets against each other (portable Rust and AVX2 + FMA),
/// on the same weights and window. Not independent implementations: both run the very same
/// operations in the same order, and differ only where AVX2 fuses a multiply-add (one
/// rounding instead of two) and estimates 1/x with `rcp` and a Newton step instead of a
/// division, each about one ulp per operation, carried through 50 steps. Seen: 7.2e-7 on
/// random weights that saturate the gates (AMD EPYC, Zen 3); the bound keeps a factor of 2.8.
pub const KERNEL_ISAS: f32 = 2e-6;

/// A Gaussian mixture's mean log-likelihood on the same data with the same parameters, ours
/// against scikit-learn's `GaussianMixture.score`, in nats per point. Both work in f64 with a
/// log-sum-exp; they differ only in summation order and in how the Cholesky factor is
/// formed, ~1e-15 relative per term. Seen: 4.4e-15 on 3,000 points and 10 components (AMD
/// EPYC, Zen 3); numpy's BLAS picks its kernels per CPU, hence the margin.
pub const GMM_SCORE: f64 = 1e-9;

/// The Gaussian mixture regression's conditional mean (ours against the `gmr` package), in the
/// regressed variables' units (|value| up to ~10), on a grid that reaches far outside the data.
/// Both are f64 with 2 × 2 solves per component, differing in summation order and in how the
/// responsibilities are normalised, ~1e-15 relative per operation. Seen: 3.5e-14 over 200
/// points, the far ones included (AMD EPYC, Zen 3). The test was written with 1e-6; 1e-9 still
/// leaves four orders of magnitude for other CPUs' BLAS paths and catches any difference in
/// the method (a conditional covariance or weighting done otherwise is off by 1e-3 or more).
pub const GMR_PREDICT: f64 = 1e-9;

/// A fitted mixture's mean log-likelihood relative to scikit-learn's fit of the same data and
/// number of components. Not rounding: EM finds a local optimum that depends on its k-means
/// initialisation, which is seeded differently on the two sides (ours seed 7, scikit-learn
/// `random_state=0`), so the two may stop in different optima. Seen: 5.9e-9 with 4 components
/// (both find the same optimum) and 6.1e-4 with 10 (AMD EPYC, Zen 3). 2 % asks ours to be as
/// likely as scikit-learn's fit while allowing another optimum (the bound the test was written
/// with; 30 times the difference seen).
pub const GMM_FIT_RELATIVE: f64 = 0.02;

// Checked when the crate compiles: the golden bound stays a hundred times below the smallest
// corruption the golden tests plant (1e-3 in one value), and two paths of one kernel must agree
// more closely than two libraries.
const _: () = assert!(LSTM_OUTPUT * 100.0 <= 1e-3);
const _: () = assert!(KERNEL_ISAS < LSTM_OUTPUT);

/// The eight LSTMs' gradients from `dyad-bptt` (our forward and backward pass through time)
/// against libtorch's autograd on the same weights and batch, per parameter tensor, relative:
/// ‖ours − libtorch's‖ / ‖libtorch's‖. Both are f32; a gradient is a sum over the batch's
/// windows and steps of products carried back through the recurrence, each rounded to about
/// 2⁻²⁴ relative, so the two orders of summation (GEMM blocking, time order) differ by roughly
/// √(B·T) · 6e-8 ≈ 1e-6 for a batch of 64 windows of 50 steps. 1e-4 is issue 23's bound:
/// a hundred times that, and far below what a wrong term does (a gate's derivative off, a
/// step shifted: 1e-2 and more). Seen on an AMD EPYC (Zen 3, AVX2 + FMA), gates saturated by
/// weights ×4, ours with `dyad-activations`' polynomial exp: 2.9e-7 (`w_ih`) to 1.25e-6 (biases).
pub const BPTT_GRADIENT_RELATIVE: f64 = 1e-4;

/// Two implementations' training of the eight LSTMs from the same weights on the same batches
/// (`dyad-bptt` against libtorch through tch): each step's loss, and the weights at the end,
/// relative. Issue 23's bound for a training curve (2 %): the per-step differences start at
/// the gradients' ~1e-6 and Adam's normalised steps carry them on. Seen over 40 steps at a
/// cosine learning rate from 3e-3 (AMD EPYC, Zen 3): losses 2.5e-5, weights 1.5e-6–2.6e-6.
pub const TRAINING_CURVE_RELATIVE: f64 = 0.02;

#[cfg(test)]
mod tests {
    use super::*;

    /// What `python_peer` printed on an AMD EPYC (AVX2 + FMA, no AVX-512) when its bound was
    /// a literal 1e-6: sample 64, feature 7, native kernel vs tch.
    const AMD_KERNEL: f64 = -0.567_143_559_456_771_6;
    const AMD_TCH: f64 = -0.567_144_572_734_832_8;

    #[test]
    fn the_lstm_bound_holds_the_difference_seen_on_an_avx2_only_amd_cpu() {
        let d = (AMD_KERNEL - AMD_TCH).abs();
        assert!(d > 1e-6, "the pair that failed the old 1e-6 bound: {d}");
        assert!(d < f64::from(LSTM_OUTPUT), "{d} must pass the golden-check bound");
    }

    #[test]
    fn the_lstm_bound_holds_the_largest_difference_seen_on_an_avx512_intel_cpu() {
        // The native kernel vs golden on an Intel Xeon (AVX-512), BENCHMARKS.md session 5.
        let intel = 9.5e-7;
        assert!(intel < f64::from(LSTM_OUTPUT) / 5.0);
    }
}
