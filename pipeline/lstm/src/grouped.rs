//! Eight single-output LSTMs (8 → 50, one layer, a linear head at every step) — the paper's and
//! the authors' architecture — computed as one grouped recurrence: the G models' gates come
//! from batched matrix products over a leading group axis, so a step costs a few large kernels
//! instead of 8 × as many small ones. Mathematically the same as G independent `nn.LSTM`s
//! (the weights are laid out exactly as PyTorch's, which the tests check on the authors' models).

use tch::{nn, Kind, Tensor};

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

    /// (B, T, I) → (B, T, G), zero initial state per window.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let (b, t) = (x.size()[0], x.size()[1]);
        // Input projections of every step at once: (G, B·T, 4H).
        let flat = x
            .reshape([1, b * t, INPUTS])
            .expand([GROUPS, b * t, INPUTS], false);
        let bias = (&self.b_ih + &self.b_hh).unsqueeze(1);
        let xp = (flat.bmm(&self.w_ih.transpose(1, 2)) + bias).reshape([GROUPS, b, t, 4 * HIDDEN]);
        let w_hh = self.w_hh.transpose(1, 2);
        let mut h = Tensor::zeros([GROUPS, b, HIDDEN], (x.kind(), x.device()));
        let mut c = Tensor::zeros([GROUPS, b, HIDDEN], (x.kind(), x.device()));
        let mut hs = Vec::with_capacity(t as usize);
        for step in 0..t {
            let gates = xp.select(2, step) + h.bmm(&w_hh);
            let g = gates.chunk(4, -1);
            c = g[1].sigmoid() * &c + g[0].sigmoid() * g[2].tanh();
            h = g[3].sigmoid() * c.tanh();
            hs.push(h.shallow_clone());
        }
        // (G, B, T, H) · (G, 1, 1, H) summed over H → (G, B, T) → (B, T, G).
        let all = Tensor::stack(&hs, 2);
        let y = (all * self.head_w.view([GROUPS, 1, 1, HIDDEN])).sum_dim_intlist(-1, false, Kind::Float)
            + self.head_b.view([GROUPS, 1, 1]);
        y.permute([1, 2, 0])
    }

    /// The authors' layout: submodules `j1p..j4p, j1v..j4v`, each `lstm.{weight,bias}_{ih,hh}_l0`
    /// and `linear.{weight,bias}`.
    pub fn from_authors(params: &[(String, Tensor)]) -> Result<GroupedLstm, String> {
        let names = ["j1p", "j2p", "j3p", "j4p", "j1v", "j2v", "j3v", "j4v"];
        let get = |m: &str, p: &str| -> Result<Tensor, String> {
            params
                .iter()
                .find(|(n, _)| n == &format!("{m}.{p}"))
                .map(|(_, t)| t.detach().to_kind(Kind::Float))
                .ok_or_else(|| format!("the module has no parameter {m}.{p}"))
        };
        let stack = |p: &str| -> Result<Tensor, String> {
            let ts: Vec<Tensor> = names.iter().map(|m| get(m, p)).collect::<Result<_, _>>()?;
            Ok(Tensor::stack(&ts, 0))
        };
        Ok(GroupedLstm {
            w_ih: stack("lstm.weight_ih_l0")?,
            w_hh: stack("lstm.weight_hh_l0")?,
            b_ih: stack("lstm.bias_ih_l0")?,
            b_hh: stack("lstm.bias_hh_l0")?,
            head_w: stack("linear.weight")?.view([GROUPS, HIDDEN]),
            head_b: stack("linear.bias")?.view([GROUPS]),
        })
    }
}
