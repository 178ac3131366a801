//! The portable step, and the reference the AVX2 path is tested against. Same contracts as
//! the functions of the same names in `x86.rs`.

use crate::exp::{sigmoid, tanh};
use crate::pack::{flat, flat_mut, Lanes, GROUP, HIDDEN_PAD, PASSES};
use dyad_lstm_weights::{HIDDEN, INPUTS};

/// Row block input projections for `steps` steps: `out[t · stride] = bias + W_x · x_t`.
pub fn project(w_x: &[Lanes], bias: &Lanes, x: &[f32], steps: usize, out: &mut [Lanes], stride: usize) {
    for t in 0..steps {
        let mut a = bias.0;
        for (k, w) in w_x.iter().enumerate().take(INPUTS) {
            let xk = x[t * INPUTS + k];
            for (a, w) in a.iter_mut().zip(&w.0) {
                *a += xk * w;
            }
        }
        out[t * stride].0 = a;
    }
}

/// One model's gate pre-activations: `gates = xp + W_h · h`.
pub fn preact(w_h: &[Lanes], h: &[Lanes], xp: &[Lanes], gates: &mut [Lanes]) {
    let h = flat(h);
    for p in 0..PASSES {
        for j in 0..GROUP {
            let mut a = xp[p * GROUP + j].0;
            for (k, hk) in h.iter().enumerate().take(HIDDEN) {
                let w = &w_h[(p * HIDDEN + k) * GROUP + j].0;
                for (a, w) in a.iter_mut().zip(w) {
                    *a += hk * w;
                }
            }
            gates[p * GROUP + j].0 = a;
        }
    }
}

/// One model's cell update from its gate pre-activations: `c = σ(f)·c + σ(i)·tanh(g)` in place,
/// `h = σ(o)·tanh(c)`.
pub fn cell(gates: &[Lanes], c: &mut [Lanes], h: &mut [Lanes]) {
    let g = flat(gates);
    let (c, h) = (flat_mut(c), flat_mut(h));
    for u in 0..HIDDEN_PAD {
        let at = |gate: usize| g[gate * HIDDEN + u];
        let (i, f, gg, o) = (sigmoid(at(0)), sigmoid(at(1)), tanh(at(2)), sigmoid(at(3)));
        c[u] = f * c[u] + i * gg;
        h[u] = o * tanh(c[u]);
    }
}
