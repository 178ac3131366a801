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
    /// The patient's identity, when the model takes it.
    pub identity: Option<IdentityWeights>,
}

/// A learnt bias per patient: (G, 4H, P) on every gate (as if a one-hot of the patient were P
/// more inputs of PyTorch's LSTM) and (G, P) on every output. For one patient they fold into
/// `b_ih` and `head_b` ([`GroupedLstm::for_patient`]): the paper's architecture again.
pub struct IdentityWeights {
    pub gates: Tensor,
    pub outputs: Tensor,
}

/// (B, P) one-hot rows of the patients of a batch; a row of zeros for a patient the model
/// does not know (the model without identity).
pub fn one_hot(patients: &[Option<usize>], known: usize) -> Tensor {
    let mut v = vec![0f32; patients.len() * known];
    for (b, p) in patients.iter().enumerate() {
        if let Some(k) = p {
            v[b * known + k] = 1.0;
        }
    }
    Tensor::from_slice(&v).view([patients.len() as i64, known as i64])
}

impl GroupedLstm {
    /// New trainable weights, initialised as PyTorch does (uniform ±1/√H); with `patients` > 0
    /// a bias per patient too, the gates' initialised as PyTorch would its inputs' weights and
    /// the outputs' at zero.
    pub fn new(vs: &nn::Path, patients: usize) -> GroupedLstm {
        let k = 1.0 / (HIDDEN as f64).sqrt();
        let u = |name: &str, dims: &[i64]| vs.var(name, dims, nn::Init::Uniform { lo: -k, up: k });
        GroupedLstm {
            w_ih: u("w_ih", &[GROUPS, 4 * HIDDEN, INPUTS]),
            w_hh: u("w_hh", &[GROUPS, 4 * HIDDEN, HIDDEN]),
            b_ih: u("b_ih", &[GROUPS, 4 * HIDDEN]),
            b_hh: u("b_hh", &[GROUPS, 4 * HIDDEN]),
            head_w: u("head_w", &[GROUPS, HIDDEN]),
            head_b: u("head_b", &[GROUPS]),
            // After the others, so they draw the same values with or without it.
            identity: (patients > 0).then(|| IdentityWeights {
                gates: u("id_gates", &[GROUPS, 4 * HIDDEN, patients as i64]),
                outputs: vs.var("id_outputs", &[GROUPS, patients as i64], nn::Init::Const(0.0)),
            }),
        }
    }

    /// The model for patient `k` (None: one it does not know) without identity, its biases
    /// folded into `b_ih` and `head_b`: variables of `vs` under the names [`GroupedLstm::new`]
    /// gives them, so it saves and loads as any model.
    pub fn for_patient(&self, vs: &nn::Path, k: Option<usize>) -> GroupedLstm {
        // New tensors: a detached view shares the trained biases' storage.
        let (b_ih, head_b) = match (&self.identity, k) {
            (Some(id), Some(k)) => (
                self.b_ih.detach() + id.gates.detach().select(2, k as i64),
                self.head_b.detach() + id.outputs.detach().select(1, k as i64),
            ),
            _ => (self.b_ih.detach(), self.head_b.detach()),
        };
        GroupedLstm {
            w_ih: vs.var_copy("w_ih", &self.w_ih.detach()),
            w_hh: vs.var_copy("w_hh", &self.w_hh.detach()),
            b_ih: vs.var_copy("b_ih", &b_ih),
            b_hh: vs.var_copy("b_hh", &self.b_hh.detach()),
            head_w: vs.var_copy("head_w", &self.head_w.detach()),
            head_b: vs.var_copy("head_b", &head_b),
            identity: None,
        }
    }

    /// (B, T, I) → (B, T, G), zero initial state per window: each model runs libtorch's own
    /// LSTM kernel on its slice of the stacked weights (measured faster here, forward and
    /// backward, than a hand-written grouped step loop, `examples/step_bench.rs`). For training
    /// and batched evaluation; at batch 1 its eight kernel calls cost ~70 µs each whatever the
    /// length, so the robot module is traced from `UnrolledLstm` instead (`inference.rs`).
    ///
    /// `patients`: a (B, P) one-hot ([`one_hot`]) for a model with identity, ignored without.
    pub fn forward(&self, x: &Tensor, patients: Option<&Tensor>) -> Tensor {
        let (states, id) = self.states(x, patients);
        let outs: Vec<Tensor> = states
            .iter()
            .enumerate()
            .map(|(g, seq)| {
                let g = g as i64;
                // (B, T, H) · (H) + b → (B, T, 1)
                let out = seq.matmul(&self.head_w.get(g).unsqueeze(1)) + self.head_b.get(g);
                match &id {
                    // (B, P) · (P) → (B, 1, 1), the same at every step.
                    Some((i, p)) => out + p.matmul(&i.outputs.get(g).unsqueeze(1)).unsqueeze(1),
                    None => out,
                }
            })
            .collect();
        Tensor::cat(&outs, -1)
    }

    /// (B, T, I) → (B, T, G, H): every model's hidden state at every step, what its head reads.
    pub fn hidden(&self, x: &Tensor, patients: Option<&Tensor>) -> Tensor {
        Tensor::stack(&self.states(x, patients).0, 2)
    }

    /// Each model's (B, T, H) states, and the identity in use.
    fn states(
        &self,
        x: &Tensor,
        patients: Option<&Tensor>,
    ) -> (Vec<Tensor>, Option<(&IdentityWeights, Tensor)>) {
        let id = match (&self.identity, patients) {
            (Some(id), Some(p)) => Some((id, p.to_device(x.device()))),
            _ => None,
        };
        // The one-hot as P more inputs at every step.
        let x = match &id {
            Some((_, p)) => {
                let (b, t) = (x.size()[0], x.size()[1]);
                Tensor::cat(&[x.shallow_clone(), p.unsqueeze(1).expand([b, t, -1], false)], 2)
            }
            None => x.shallow_clone(),
        };
        let h0 = x.narrow(2, 0, 1).narrow(1, 0, 1).squeeze_dim(2).squeeze_dim(1);
        let zeros = h0
            .unsqueeze(0)
            .unsqueeze(2)
            .expand([1, -1, HIDDEN], false)
            .zeros_like();
        let states = (0..GROUPS)
            .map(|g| {
                let w_ih = match &id {
                    Some((i, _)) => Tensor::cat(&[self.w_ih.get(g), i.gates.get(g)], 1),
                    None => self.w_ih.get(g),
                };
                let params = [w_ih, self.w_hh.get(g), self.b_ih.get(g), self.b_hh.get(g)];
                let hx = [zeros.shallow_clone(), zeros.shallow_clone()];
                x.lstm(&hx, &params, true, 1, 0.0, false, false, true).0
            })
            .collect();
        (states, id)
    }
}
