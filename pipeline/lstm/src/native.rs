//! The native engine behind [`crate::train`] (`engine = "native"`): the fold's variables
//! moved into `dyad_bptt::Params` (the identity's per-patient gate biases as more columns of
//! `w_ih`, as libtorch sees them: more inputs; its output biases as the heads' direct inputs),
//! the training steps and validation passes computed by `dyad-bptt`, and the weights and
//! Adam's moments moved back into the variables' tensors for checkpoints and the trained model.
//! Initialisation, the batch order, the normalisation and the checkpoint format are the
//! libtorch engine's: only who computes the steps differs.

use crate::adam::Moments;
use crate::params::LstmError;
use crate::train::Normalisation;
use dyad_bptt::{Adam, Batch, Dims, Params, Scratch};
use dyad_stage::Threads;
use dyad_windows::WindowSet;
use tch::Tensor;

pub(crate) struct Native {
    d: Dims,
    params: Params,
    grads: Params,
    adam: Adam,
    scratch: Scratch,
    /// The threads a step takes: the latest grant, else libtorch's count as the job started.
    granted: Option<Threads>,
    threads_at_start: usize,
    /// The dyads of the identity's one-hot, in order (empty without identity).
    known: Vec<u32>,
    /// Input mean and std, target mean and std, as the libtorch engine's f32 `Scales`.
    scales: [Vec<f32>; 4],
}

fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().to_device(tch::Device::Cpu).flatten(0, -1))
        .expect("the model's variables are f32")
}

/// The f32 copy of f64 statistics, as every engine computes with them.
pub(crate) fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|x| *x as f32).collect()
}

/// The model's tensors by their variable names (`GroupedLstm::new`'s) → `Params`.
fn to_params(d: Dims, get: &dyn Fn(&str) -> Vec<f32>) -> Params {
    let p = d.direct;
    let w_ih = if p == 0 {
        get("w_ih")
    } else {
        // Each gate row: its 8 input weights, then its P per-patient biases.
        let (w, id) = (get("w_ih"), get("id_gates"));
        let inputs = d.inputs - p;
        w.chunks(inputs)
            .zip(id.chunks(p))
            .flat_map(|(a, b)| a.iter().chain(b).copied())
            .collect()
    };
    Params {
        w_ih,
        w_hh: get("w_hh"),
        b_ih: get("b_ih"),
        b_hh: get("b_hh"),
        head_w: get("head_w"),
        head_b: get("head_b"),
        head_x: if p == 0 { vec![] } else { get("id_outputs") },
    }
}

/// `Params` → the values of the variable named `name`.
fn from_params(d: Dims, params: &Params, name: &str) -> Vec<f32> {
    let p = d.direct;
    let inputs = d.inputs - p;
    let columns = |from: usize, width: usize| -> Vec<f32> {
        params
            .w_ih
            .chunks(d.inputs)
            .flat_map(|row| row[from..from + width].iter().copied())
            .collect()
    };
    match name {
        "w_ih" => columns(0, inputs),
        "id_gates" => columns(inputs, p),
        "w_hh" => params.w_hh.clone(),
        "b_ih" => params.b_ih.clone(),
        "b_hh" => params.b_hh.clone(),
        "head_w" => params.head_w.clone(),
        "head_b" => params.head_b.clone(),
        "id_outputs" => params.head_x.clone(),
        other => unreachable!("GroupedLstm has no variable {other}"),
    }
}

fn by_name<'a>(vars: &'a [(String, Tensor)], tensors: &'a [Tensor]) -> impl Fn(&str) -> Vec<f32> + 'a {
    move |name| {
        let k = vars
            .iter()
            .position(|(n, _)| n == name)
            .unwrap_or_else(|| unreachable!("GroupedLstm has a variable {name}"));
        values(&tensors[k])
    }
}

/// The latest grant, else the count the job started with.
fn threads_now(granted: Option<&Threads>, at_start: usize) -> usize {
    granted.and_then(Threads::now).unwrap_or(at_start)
}

/// `windows` windows of `set`'s length as [`Native::batch`] made them.
fn batch_of<'a>(x: &'a [f32], y: &'a [f32], windows: usize, set: &WindowSet) -> Batch<'a> {
    Batch {
        x,
        y,
        windows,
        steps: set.params.window,
    }
}

fn tensor_like(v: &[f32], like: &Tensor) -> Tensor {
    Tensor::from_slice(v)
        .view(like.size().as_slice())
        .to_device(like.device())
}

impl Native {
    /// From the variables (fresh or resumed) and Adam's state; `known` as the identity's.
    pub(crate) fn new(
        vars: &[(String, Tensor)],
        (moments, steps): (&[Moments], i64),
        known: &[u32],
        norm: &Normalisation,
        granted: Option<Threads>,
    ) -> Native {
        let d = if known.is_empty() {
            Dims::ST
        } else {
            Dims::with_identity(known.len())
        };
        let weights: Vec<Tensor> = vars.iter().map(|(_, v)| v.shallow_clone()).collect();
        let exp_avg: Vec<Tensor> = moments.iter().map(|m| m.exp_avg.shallow_clone()).collect();
        let exp_avg_sq: Vec<Tensor> = moments.iter().map(|m| m.exp_avg_sq.shallow_clone()).collect();
        let mut adam = Adam::new(d);
        adam.exp_avg = to_params(d, &by_name(vars, &exp_avg));
        adam.exp_avg_sq = to_params(d, &by_name(vars, &exp_avg_sq));
        adam.steps = steps;
        let params = to_params(d, &by_name(vars, &weights));
        Native {
            d,
            params,
            grads: Params::zeros(d),
            adam,
            scratch: Scratch::default(),
            granted,
            threads_at_start: tch::get_num_threads().max(1) as usize,
            known: known.to_vec(),
            scales: [
                f32s(&norm.input_mean),
                f32s(&norm.input_std),
                f32s(&norm.target_mean),
                f32s(&norm.target_std),
            ],
        }
    }

    fn threads(&self) -> usize {
        threads_now(self.granted.as_ref(), self.threads_at_start)
    }

    /// Normalised (B, T, I) inputs, the identity's one-hot after the joints, and (B, T, G)
    /// targets of windows `idx`: the libtorch engine's `(x − mean) / std` in f32.
    fn batch(&self, set: &WindowSet, idx: &[usize]) -> (Vec<f32>, Vec<f32>) {
        let w = set.params.window;
        let (inputs, patients) = (self.d.inputs, self.d.direct);
        let [im, is, om, os] = &self.scales;
        let mut x = Vec::with_capacity(idx.len() * w * inputs);
        let mut y = Vec::with_capacity(idx.len() * w * 8);
        for &i in idx {
            let who = self.known.iter().position(|d| *d == set.window_dyad[i]);
            let (a, t) = (set.window_end_row[i] + 1 - w, set.target_start(i));
            for k in 0..w {
                for c in 0..8 {
                    x.push((set.at(a + k, c) - im[c]) / is[c]);
                }
                x.extend((0..patients).map(|p| if who == Some(p) { 1.0 } else { 0.0 }));
                for c in 0..8 {
                    y.push((set.at(t + k, 8 + c) - om[c]) / os[c]);
                }
            }
        }
        (x, y)
    }

    /// One Adam step on windows `idx` at `learning_rate`; the batch's mean squared error.
    pub(crate) fn step(
        &mut self,
        set: &WindowSet,
        idx: &[usize],
        learning_rate: f64,
    ) -> Result<f64, LstmError> {
        let (x, y) = self.batch(set, idx);
        let batch = batch_of(&x, &y, idx.len(), set);
        let threads = self.threads();
        let loss = dyad_bptt::loss_and_grad(
            self.d,
            &self.params,
            &batch,
            &mut self.grads,
            &mut self.scratch,
            threads,
        )?;
        self.adam.step(&mut self.params, &self.grads, learning_rate);
        Ok(loss)
    }

    /// The mean squared error on windows `idx`, in chunks of `chunk` windows.
    pub(crate) fn loss(&mut self, set: &WindowSet, idx: &[usize], chunk: usize) -> Result<f64, LstmError> {
        let (mut sum, mut n) = (0.0, 0usize);
        for part in idx.chunks(chunk.max(1)) {
            let (x, y) = self.batch(set, part);
            let batch = batch_of(&x, &y, part.len(), set);
            let threads = self.threads();
            let mse = dyad_bptt::loss(self.d, &self.params, &batch, &mut self.scratch, threads)?;
            let values = part.len() * set.params.window * self.d.groups;
            sum += mse * values as f64;
            n += values;
        }
        Ok(sum / n.max(1) as f64)
    }

    /// The weights written into the variables.
    pub(crate) fn store(&self, vars: &[(String, Tensor)]) {
        tch::no_grad(|| {
            for (name, v) in vars {
                let value = tensor_like(&from_params(self.d, &self.params, name), v);
                v.shallow_clone().copy_(&value);
            }
        });
    }

    /// Adam's moments as tensors in the variables' order and shapes, and its step count.
    pub(crate) fn moments(&self, vars: &[(String, Tensor)]) -> (Vec<Moments>, i64) {
        let moments = vars
            .iter()
            .map(|(name, v)| Moments {
                exp_avg: tensor_like(&from_params(self.d, &self.adam.exp_avg, name), v),
                exp_avg_sq: tensor_like(&from_params(self.d, &self.adam.exp_avg_sq, name), v),
            })
            .collect();
        (moments, self.adam.steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_identity_moves_into_params_and_back_unchanged() {
        let d = Dims::with_identity(3);
        let names = [
            "b_hh",
            "b_ih",
            "head_b",
            "head_w",
            "id_gates",
            "id_outputs",
            "w_hh",
            "w_ih",
        ];
        let sizes = [
            8 * 200,
            8 * 200,
            8,
            8 * 50,
            8 * 200 * 3,
            8 * 3,
            8 * 200 * 50,
            8 * 200 * 8,
        ];
        let mut next = 0.0f32;
        let tensors: Vec<Vec<f32>> = sizes
            .iter()
            .map(|n| {
                (0..*n)
                    .map(|_| {
                        next += 1.0;
                        next
                    })
                    .collect()
            })
            .collect();
        let get = |name: &str| tensors[names.iter().position(|n| *n == name).unwrap()].clone();
        let p = to_params(d, &get);
        // Gate row 0 of group 0: its eight input weights, then the three patients' biases.
        let (w, id) = (get("w_ih"), get("id_gates"));
        assert_eq!(p.w_ih[..11], [&w[..8], &id[..3]].concat()[..]);
        assert_eq!(p.w_ih[11..19], w[8..16]);
        for name in names {
            assert_eq!(from_params(d, &p, name), get(name), "{name}");
        }
    }

    #[test]
    fn a_step_takes_the_latest_grant_else_the_threads_it_started_with() {
        let granted = Threads::default();
        assert_eq!(threads_now(None, 2), 2);
        assert_eq!(threads_now(Some(&granted), 2), 2, "nothing granted yet");
        granted.grant(1);
        assert_eq!(threads_now(Some(&granted), 2), 1);
        granted.grant(4);
        assert_eq!(threads_now(Some(&granted), 2), 4);
    }
}
