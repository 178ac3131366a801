//! Adam as libtorch's `torch::optim::Adam` updates (betas 0.9 and 0.999, eps 1e-8, no weight
//! decay, no AMSGrad; `dyad_lstm`'s `Adam` is the same update through tch), on every
//! parameter in place.

use crate::{Dims, Params};

pub const BETA1: f64 = 0.9;
pub const BETA2: f64 = 0.999;
pub const EPS: f64 = 1e-8;

pub struct Adam {
    pub exp_avg: Params,
    pub exp_avg_sq: Params,
    /// Updates made so far.
    pub steps: i64,
}

impl Adam {
    pub fn new(d: Dims) -> Adam {
        Adam {
            exp_avg: Params::zeros(d),
            exp_avg_sq: Params::zeros(d),
            steps: 0,
        }
    }

    /// One update of `params` by `grads` at `learning_rate`.
    pub fn step(&mut self, params: &mut Params, grads: &Params, learning_rate: f64) {
        self.steps += 1;
        let bias1 = 1.0 - BETA1.powi(self.steps as i32);
        let bias2 = 1.0 - BETA2.powi(self.steps as i32);
        let step_size = (learning_rate / bias1) as f32;
        let bias2_sqrt = bias2.sqrt() as f32;
        let (b1, b2, eps) = (BETA1 as f32, BETA2 as f32, EPS as f32);
        let tensors = params.tensors_mut().into_iter().zip(grads.tensors());
        let moments = self
            .exp_avg
            .tensors_mut()
            .into_iter()
            .zip(self.exp_avg_sq.tensors_mut());
        for ((p, g), (m, v)) in tensors.zip(moments) {
            for (((p, g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m += (1.0 - b1) * (g - *m);
                *v = b2 * *v + (1.0 - b2) * g * g;
                let denom = v.sqrt() / bias2_sqrt + eps;
                *p -= step_size * *m / denom;
            }
        }
    }
}
