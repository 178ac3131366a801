//! The formulation of the eight LSTMs that the robot module is traced from. At batch 1 a
//! forward is a chain of tiny ops whose cost is per op (~1–3 µs of dispatch each here), not
//! arithmetic: libtorch's LSTM costs ~70 µs of fixed overhead per call (oneDNN), eight calls per
//! window. This one runs the eight models as one grouped recurrence — per step one batched
//! matmul and five elementwise ops for all eight — with the steps written out (a trace unrolls
//! them), and can stop at the one output row a node uses: the recurrence is causal, so row j
//! needs only steps 0..=j. Same numbers as `GroupedLstm::forward` to ~1e-6 (tests below).
//!
//! Inference only: the step writes into buffers made once per forward (`out=` ops), which
//! autograd refuses, and is what saves two ops per step — the forget product rides in the gate
//! activation, and the gates' four views are taken once instead of a chunk per step.

use crate::grouped::{GroupedLstm, GROUPS, HIDDEN, INPUTS};
use crate::params::LstmError;
use crate::train::{Normalisation, TrainedLstm};
use std::path::Path;
use tch::{Device, Kind, Tensor};

/// Which outputs a traced module returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    /// (B, 50, 8): every row, the bundle's contract.
    Window,
    /// (B, 8): row `j` only, computing steps 0..=j. The prediction k samples ahead of the newest
    /// input is row (newest-input row + k), e.g. 24 + k for target offset −24.
    Row(usize),
}

/// Weights rearranged once, at trace time, so that no op of a forward transposes, stacks or
/// reorders them (the authors' module re-stacks its flat weights on every call).
pub struct UnrolledLstm {
    /// (I, G·4H): every model's input weights side by side: one matmul gives all eight models'
    /// input projections for all steps.
    w_x: Tensor,
    /// (G·4H): b_ih + b_hh, added once with the input projections.
    b_x: Tensor,
    /// (G, H, 4H): w_hhᵀ per model, contiguous for the per-step batched matmul.
    w_h: Tensor,
    /// (4H) each: activated gates = offset + scale · σ(pre-activation). The cell gate's rows of
    /// every weight and bias are doubled, and tanh(x) = 2σ(2x) − 1, so one sigmoid and one
    /// affine op activate all four gates (doubling is exact in floating point). `scale`'s forget
    /// block is a placeholder: each forward's copy holds the cell state there, so the same op
    /// also gives f·c.
    gate_offset: Tensor,
    gate_scale: Tensor,
    /// (G, 1, H) and (G, 1): the linear heads, shaped to broadcast over (G, B, H).
    head_w: Tensor,
    head_b: Tensor,
}

impl UnrolledLstm {
    pub fn new(lstm: &GroupedLstm) -> UnrolledLstm {
        // Detached: a traced module may hold only constants that need no gradient.
        let [w_ih, w_hh, b_ih, b_hh, head_w, head_b] = [
            &lstm.w_ih,
            &lstm.w_hh,
            &lstm.b_ih,
            &lstm.b_hh,
            &lstm.head_w,
            &lstm.head_b,
        ]
        .map(Tensor::detach);
        let device = w_ih.device();
        let gate = |v: [f32; 4]| {
            let rows: Vec<f32> = v.iter().flat_map(|x| [*x; HIDDEN as usize]).collect();
            Tensor::from_slice(&rows).to_device(device)
        };
        let scale = gate([1.0, 1.0, 2.0, 1.0]);
        let rows = scale.view([1, 4 * HIDDEN, 1]);
        UnrolledLstm {
            w_x: (&w_ih * &rows)
                .permute([2, 0, 1])
                .reshape([INPUTS, GROUPS * 4 * HIDDEN])
                .contiguous(),
            b_x: ((&b_ih + &b_hh) * &scale).reshape([GROUPS * 4 * HIDDEN]),
            w_h: (&w_hh * &rows).transpose(1, 2).contiguous(),
            gate_offset: gate([0.0, 0.0, -1.0, 0.0]),
            gate_scale: gate([1.0, 0.0, 2.0, 1.0]),
            head_w: head_w.unsqueeze(1).contiguous(),
            head_b: head_b.unsqueeze(1).contiguous(),
        }
    }

    /// Hidden states (steps, G, B, H) for (B, T, I) inputs, zero initial state. Sizes other
    /// than the step count come from `x` through tensor ops, so a trace made at batch 1 runs at
    /// any batch.
    fn hidden(&self, x: &Tensor, steps: usize) -> Tensor {
        tch::no_grad(|| {
            let x = if steps < x.size()[1] as usize {
                x.narrow(1, 0, steps as i64)
            } else {
                x.shallow_clone()
            };
            // (steps, G, B, 4H): all input projections in one matmul.
            let xp = x
                .matmul(&self.w_x)
                .g_add(&self.b_x)
                .unflatten(2, [GROUPS, 4 * HIDDEN])
                .permute([1, 2, 0, 3]);
            let xs = xp.unbind(0);
            // Buffers written in place every step, their views taken once: `gates` holds
            // [i, f·c, g, o], `scale` is [1, c, 2, 1] per model with c starting at 0, and `hs`
            // collects every step's h (so no stack at the end). No op of a step allocates: an
            // allocation costs ~0.3 µs here, a quarter of a small op.
            let z = xs[0].empty_like();
            let gates = xs[0].empty_like();
            let tanh_c = xs[0].narrow(2, 0, HIDDEN).empty_like();
            let scale = xs[0].zeros_like().g_add(&self.gate_scale);
            let c = scale.narrow(2, HIDDEN, HIDDEN);
            let hs = xp.narrow(3, 0, HIDDEN).empty_like();
            let views = gates.chunk(4, 2);
            let (i, fc, g, o) = (&views[0], &views[1], &views[2], &views[3]);
            let h = hs.unbind(0);
            for (t, xt) in xs.iter().enumerate() {
                // Step 0 starts from h = 0: no matmul.
                let _ = match t {
                    0 => xt.sigmoid_out(&z),
                    _ => xt.baddbmm_out(&z, &h[t - 1], &self.w_h).sigmoid_(),
                };
                let _ = self.gate_offset.addcmul_out(&gates, &z, &scale);
                let _ = fc.addcmul_out(&c, i, g);
                let _ = o.mul_out(&h[t], &c.tanh_out(&tanh_c));
            }
            hs
        })
    }

    /// (B, T, I) → (B, T, G), every step.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let hs = self.hidden(x, x.size()[1] as usize);
        // (T, G, B, H) · (G, 1, H) summed over H → (T, G, B)
        (hs * &self.head_w)
            .sum_dim_intlist([-1i64].as_slice(), false, Kind::Float)
            .g_add(&self.head_b)
            .permute([2, 0, 1])
    }

    /// (B, T, I) → (B, G): output row `row` only, from steps 0..=row.
    pub fn row(&self, x: &Tensor, row: usize) -> Tensor {
        (self.hidden(x, row + 1).select(0, row as i64) * &self.head_w)
            .sum_dim_intlist([-1i64].as_slice(), false, Kind::Float)
            .g_add(&self.head_b)
            .transpose(0, 1)
    }
}

fn vector(v: &[f64]) -> Tensor {
    Tensor::from_slice(&crate::native::f32s(v))
}

/// `lstm` and `n` for the native kernel: f32, PyTorch's layout stacked per model.
pub fn native_weights(
    l: &GroupedLstm,
    n: &Normalisation,
) -> Result<dyad_lstm_weights::LstmWeights, LstmError> {
    let v = |t: &Tensor| Vec::<f32>::try_from(t.detach().to_kind(Kind::Float).contiguous().flatten(0, -1));
    let f = |x: &[f64]| x.iter().map(|v| *v as f32).collect::<Vec<f32>>();
    Ok(dyad_lstm_weights::LstmWeights {
        w_ih: v(&l.w_ih)?,
        w_hh: v(&l.w_hh)?,
        b_ih: v(&l.b_ih)?,
        b_hh: v(&l.b_hh)?,
        head_w: v(&l.head_w)?,
        head_b: v(&l.head_b)?,
        input_mean: f(&n.input_mean),
        input_std: f(&n.input_std),
        output_mean: f(&n.target_mean),
        output_std: f(&n.target_std),
    })
}

/// The inverse of [`native_weights`]: the grouped recurrence and its normalisation from weights
/// in PyTorch's layout, e.g. the authors' models as `dyad_torchscript::authors_weights` reads
/// them (their parameter names live there, once). Checked as the kernel checks them
/// (`LstmWeights::check`).
pub fn from_native_weights(
    w: &dyad_lstm_weights::LstmWeights,
) -> Result<(GroupedLstm, Normalisation), LstmError> {
    w.check().map_err(|e| LstmError::Data(e.to_string()))?;
    let fields = w.fields();
    let tensor = |i: usize| {
        let dims: Vec<i64> = dyad_lstm_weights::FIELDS[i].1.iter().map(|d| *d as i64).collect();
        Tensor::from_slice(fields[i]).view(dims.as_slice())
    };
    let vector = |i: usize| fields[i].iter().map(|v| f64::from(*v)).collect();
    let lstm = GroupedLstm {
        w_ih: tensor(0),
        w_hh: tensor(1),
        b_ih: tensor(2),
        b_hh: tensor(3),
        head_w: tensor(4),
        head_b: tensor(5),
        identity: None,
    };
    let normalisation = Normalisation {
        input_mean: vector(6),
        input_std: vector(7),
        target_mean: vector(8),
        target_std: vector(9),
    };
    Ok((lstm, normalisation))
}

/// Traces `lstm` with normalisation `n` inside to one TorchScript module taking raw (B, 50, 8)
/// inputs, returning raw `output`, and saves it at `path`.
pub fn trace(lstm: &GroupedLstm, n: &Normalisation, output: Output, path: &Path) -> Result<(), LstmError> {
    let window = 50usize;
    if let Output::Row(row) = output {
        if row >= window {
            return Err(LstmError::Param {
                key: "row",
                value: row.to_string(),
                fix: "use 0..=49 (a window has 50 rows; k samples ahead of the newest input is row 24 + k)"
                    .into(),
            });
        }
    }
    let unrolled = UnrolledLstm::new(lstm);
    let (in_mean, in_std) = (vector(&n.input_mean), vector(&n.input_std));
    let (out_mean, out_std) = (vector(&n.target_mean), vector(&n.target_std));
    let example = Tensor::zeros([1, window as i64, INPUTS], (Kind::Float, Device::Cpu));
    let module = tch::no_grad(|| {
        tch::CModule::create_by_tracing("SyntheticTherapist", "forward", &[example], &mut |xs| {
            let x = (&xs[0] - &in_mean) / &in_std;
            let y = match output {
                Output::Window => unrolled.forward(&x),
                Output::Row(row) => unrolled.row(&x, row),
            };
            vec![y * &out_std + &out_mean]
        })
    })?;
    module.save(path)?;
    Ok(())
}

impl TrainedLstm {
    /// The weights and normalisation for the native kernel (`dyad-kernel`), in PyTorch's
    /// layout stacked per model: the same numbers `trace` puts in the module.
    pub fn native_weights(&self) -> Result<dyad_lstm_weights::LstmWeights, LstmError> {
        native_weights(&self.lstm, &self.meta.normalisation)
    }

    /// A TorchScript module (B, 50, 8) → (B, 8) in raw units: row `row` of `trace`'s module,
    /// computing only steps 0..=row — for a node that uses one horizon.
    pub fn trace_row(&self, path: &Path, row: usize) -> Result<(), LstmError> {
        trace(&self.lstm, &self.meta.normalisation, Output::Row(row), path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn;

    /// The bound between two f32 implementations of the LSTMs, in the f64 the tests measure in.
    const LSTM_OUTPUT: f64 = dyad_tolerance::LSTM_OUTPUT as f64;

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[])
    }

    /// Inputs (x - 0.25) / 2, outputs y * 3 - 0.5 (all exact in f32, the weights file's type).
    fn normalisation() -> Normalisation {
        Normalisation {
            input_mean: vec![0.25; 8],
            input_std: vec![2.0; 8],
            target_mean: vec![-0.5; 8],
            target_std: vec![3.0; 8],
        }
    }

    fn random_lstm() -> (nn::VarStore, GroupedLstm) {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let lstm = GroupedLstm::new(&vs.root(), 0);
        (vs, lstm)
    }

    #[test]
    fn every_row_matches_the_library_lstm() {
        let (_vs, lstm) = random_lstm();
        let x = Tensor::randn([3, 50, INPUTS], (Kind::Float, Device::Cpu)) * 2.0;
        tch::no_grad(|| {
            let want = lstm.forward(&x, None);
            let unrolled = UnrolledLstm::new(&lstm);
            let got = unrolled.forward(&x);
            assert_eq!(got.size(), [3, 50, GROUPS]);
            assert!(
                max_diff(&got, &want) < LSTM_OUTPUT,
                "max |diff| {}",
                max_diff(&got, &want)
            );
            for row in [0usize, 1, 24, 49] {
                let r = unrolled.row(&x, row);
                assert_eq!(r.size(), [3, GROUPS]);
                let d = max_diff(&r, &want.select(1, row as i64));
                assert!(d < LSTM_OUTPUT, "row {row}: max |diff| {d}");
            }
        });
    }

    #[test]
    fn native_weights_round_trip_and_a_short_field_is_named() {
        let (_vs, lstm) = random_lstm();
        let n = normalisation();
        let w = native_weights(&lstm, &n).unwrap();
        let (back, back_n) = from_native_weights(&w).unwrap();
        assert_eq!(back_n, n);
        assert_eq!(native_weights(&back, &back_n).unwrap(), w);
        let x = Tensor::randn([2, 50, INPUTS], (Kind::Float, Device::Cpu));
        // Bit-identical weights; libtorch may pick another kernel path for tensors that need
        // no gradient, so the outputs agree within the bound between two implementations.
        let d = max_diff(
            &tch::no_grad(|| back.forward(&x, None)),
            &tch::no_grad(|| lstm.forward(&x, None)),
        );
        assert!(d < LSTM_OUTPUT, "max |diff| {d}");

        let mut short = w;
        short.b_hh.pop();
        let err = from_native_weights(&short)
            .err()
            .expect("a short field is refused")
            .to_string();
        assert!(
            err.contains("`b_hh`") && err.contains("1599") && err.contains("1600"),
            "{err}"
        );
    }

    #[test]
    fn at_batch_1_the_hidden_states_are_contiguous() {
        // Buffers follow the input projections' layout (batch outermost): contiguous at batch
        // 1, the robot's case, strided but correct at larger batches.
        let (_vs, lstm) = random_lstm();
        let x = Tensor::randn([1, 50, INPUTS], (Kind::Float, Device::Cpu));
        assert!(UnrolledLstm::new(&lstm).hidden(&x, 50).is_contiguous());
    }

    #[test]
    fn traced_modules_run_at_any_batch_and_refuse_a_row_past_the_window() {
        let (_vs, lstm) = random_lstm();
        let n = normalisation();
        let dir = tempfile::tempdir().unwrap();
        let (full, row) = (dir.path().join("full.pt"), dir.path().join("row.pt"));
        trace(&lstm, &n, Output::Window, &full).unwrap();
        trace(&lstm, &n, Output::Row(30), &row).unwrap();
        let x = Tensor::randn([4, 50, INPUTS], (Kind::Float, Device::Cpu));
        let want = tch::no_grad(|| lstm.forward(&((&x - 0.25) / 2.0), None) * 3.0 - 0.5);
        let full = tch::CModule::load(&full).unwrap();
        let row = tch::CModule::load(&row).unwrap();
        // Several calls: the executor profiles the first runs and then optimises the graph,
        // which must keep the in-place writes into the step buffers in order.
        for _ in 0..5 {
            let (y, r) = tch::no_grad(|| (full.forward_ts(&[&x]).unwrap(), row.forward_ts(&[&x]).unwrap()));
            assert!(max_diff(&y, &want) < LSTM_OUTPUT);
            assert!(max_diff(&r, &want.select(1, 30)) < LSTM_OUTPUT);
        }
        let err = trace(&lstm, &n, Output::Row(50), &dir.path().join("bad.pt")).unwrap_err();
        assert!(err.to_string().contains("0..=49"), "{err}");
    }
}
