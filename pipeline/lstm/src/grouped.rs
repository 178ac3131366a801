//! Eight single-output LSTMs (8 → 50, one layer, a linear head at every step) — the paper's and
//! the authors' architecture — with their weights stacked on a leading group axis, laid out
//! exactly as PyTorch's per-model `weight_ih_l0` etc. (the tests load the authors' models into
//! it through `from_native_weights` and reproduce their outputs).

use tch::{nn, Tensor};

pub const INPUTS: i64 = 8;
pub const GROUPS: i64 = 8;
pub const HIDDEN: i64 = 50;

pub struct GroupedLstm {
    /// (G, 4H, I), (G, 4H, H), (G, 4H), (G, 4H): PyTorch's weight_ih_l0 etc. per model, gates in
    /// PyTorch's order (input, forget, cell, output).
    pub w_ih: Tensor,
    pub w_hh: Tensor,
    pub b_ih: Tensor,
    pub b_hh: Tensor,
    /// (G, H) and (G): each model's Linear(50 → 1).
    pub head_w: Tensor,
    pub head_b: Tensor,
}

impl GroupedLstm {
    /// New trainable weights, initialised as PyTorch does (uniform ±1/√H).
    pub fn new(vs: &nn::Path) -> GroupedLstm {
        let k = 1.0 / (HIDDEN as f64).sqrt();
        let u = |name: &str, dims: &[i64]| vs.var(name, dims, nn::Init::Uniform { lo: -k, up: k });
        GroupedLstm {
            w_ih: u("w_ih", &[GROUPS, 4 * HIDDEN, INPUTS]),
            w_hh: u("w_hh", &[GROUPS, 4 * HIDDEN, HIDDEN]),
            b_ih: u("b_ih", &[GROUPS, 4 * HIDDEN]),
            b_hh: u("b_hh", &[GROUPS, 4 * HIDDEN]),
            head_w: u("head_w", &[GROUPS, HIDDEN]),
            head_b: u("head_b", &[GROUPS]),
        }
    }

    /// (B, T, I) → (B, T, G), zero initial state per window: each model runs libtorch's own
    /// LSTM kernel on its slice of the stacked weights (measured faster here, forward and
    /// backward, than a hand-written grouped step loop, `examples/step_bench.rs`). For training
    /// and batched evaluation; at batch 1 its eight kernel calls cost ~70 µs each whatever the
    /// length, so the robot module is traced from `UnrolledLstm` instead (`inference.rs`).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h0 = x.narrow(2, 0, 1).narrow(1, 0, 1).squeeze_dim(2).squeeze_dim(1);
        let zeros = h0
            .unsqueeze(0)
            .unsqueeze(2)
            .expand([1, -1, HIDDEN], false)
            .zeros_like();
        let outs: Vec<Tensor> = (0..GROUPS)
            .map(|g| {
                let params = [
                    self.w_ih.get(g),
                    self.w_hh.get(g),
                    self.b_ih.get(g),
                    self.b_hh.get(g),
                ];
                let hx = [zeros.shallow_clone(), zeros.shallow_clone()];
                let (seq, _, _) = x.lstm(&hx, &params, true, 1, 0.0, false, false, true);
                // (B, T, H) · (H) + b → (B, T, 1)
                seq.matmul(&self.head_w.get(g).unsqueeze(1)) + self.head_b.get(g)
            })
            .collect();
        Tensor::cat(&outs, -1)
    }
}
