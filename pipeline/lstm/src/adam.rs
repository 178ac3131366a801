//! Adam whose state is ours: libtorch's optimizer behind `tch::nn::Adam` keeps its moments
//! and step count where tch cannot read or write them, so a checkpoint could not hold them and
//! a resumed fold restarted Adam from zero. This is the same update as libtorch's
//! `torch::optim::Adam` with `nn::Adam::default()`'s settings (betas 0.9 and 0.999, eps 1e-8,
//! no weight decay, no AMSGrad), op for op where tch exposes the op.

use tch::Tensor;

pub const BETA1: f64 = 0.9;
pub const BETA2: f64 = 0.999;
pub const EPS: f64 = 1e-8;

/// One parameter's moments.
pub struct Moments {
    pub exp_avg: Tensor,
    pub exp_avg_sq: Tensor,
}

pub struct Adam {
    /// The trained tensors, in the order the caller gave (their names live with the caller).
    params: Vec<Tensor>,
    pub moments: Vec<Moments>,
    /// (1 - beta1) shaped like each parameter, for [`first_moment`].
    alpha: Vec<Tensor>,
    /// Updates made so far (libtorch keeps one per parameter; every parameter gets a gradient
    /// at every step here, so they are all equal).
    pub steps: i64,
    learning_rate: f64,
}

impl Adam {
    pub fn new(params: Vec<Tensor>, learning_rate: f64) -> Adam {
        let moments = params
            .iter()
            .map(|p| Moments {
                exp_avg: p.zeros_like(),
                exp_avg_sq: p.zeros_like(),
            })
            .collect();
        let alpha = params.iter().map(|p| p.full_like(1.0 - BETA1)).collect();
        Adam {
            params,
            moments,
            alpha,
            steps: 0,
            learning_rate,
        }
    }

    pub fn set_lr(&mut self, learning_rate: f64) {
        self.learning_rate = learning_rate;
    }

    /// Gradients cleared, `loss` back-propagated, one update.
    pub fn backward_step(&mut self, loss: &Tensor) {
        for p in &mut self.params {
            p.zero_grad();
        }
        loss.backward();
        self.step();
    }

    fn step(&mut self) {
        self.steps += 1;
        // libtorch: `1 - std::pow(beta, step)` in double.
        let bias_correction1 = 1.0 - BETA1.powf(self.steps as f64);
        let bias_correction2 = 1.0 - BETA2.powf(self.steps as f64);
        let step_size = self.learning_rate / bias_correction1;
        tch::no_grad(|| {
            let each = self.params.iter_mut().zip(&mut self.moments).zip(&self.alpha);
            for ((p, m), alpha) in each {
                let grad = p.grad();
                if !grad.defined() {
                    continue;
                }
                first_moment(&mut m.exp_avg, &grad, alpha);
                // libtorch: exp_avg_sq.mul_(beta2).addcmul_(grad, grad, 1 - beta2); addcmul
                // multiplies value · t1 first, so (grad · value) as t1 with value 1 is the
                // same arithmetic.
                let _ = m.exp_avg_sq.g_mul_scalar_(BETA2);
                let _ = m.exp_avg_sq.addcmul_(&(&grad * (1.0 - BETA2)), &grad);
                // libtorch: (exp_avg_sq.sqrt() / sqrt(bias_correction2)).add_(eps).
                let mut denom = m.exp_avg_sq.sqrt() / bias_correction2.sqrt();
                let _ = denom.g_add_scalar_(EPS);
                // libtorch: p.addcdiv_(exp_avg, denom, -step_size); as above, value · t1
                // comes first.
                let _ = p.addcdiv_(&(&m.exp_avg * -step_size), &denom);
            }
        });
    }
}

/// libtorch: `exp_avg.mul_(beta1).add_(grad, 1 - beta1)`. tch has no `add_` with `alpha`;
/// `addcmul_(grad, alpha)` with `alpha` a tensor of (1 - beta1) is the same arithmetic: both
/// kernels form `exp_avg + grad · (1 - beta1)` in f32 with one multiply-add, fused (one
/// rounding) where the CPU has FMA, as libtorch's `add` kernel is. Measured: 600 steps of
/// the grouped LSTM give libtorch's weights bit for bit (`tests/adam.rs`); forming the
/// product first (two roundings) moves ~60% of the weights by an ulp.
fn first_moment(exp_avg: &mut Tensor, grad: &Tensor, alpha: &Tensor) {
    let _ = exp_avg.g_mul_scalar_(BETA1);
    let _ = exp_avg.addcmul_(grad, alpha);
}
