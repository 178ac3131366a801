//! The stride VAE of the paper: two Conv1d + max-pool layers and a dense layer to μ and log σ²
//! in R²; a dense decoder to Fourier coefficients, and the stride rebuilt from the Fourier
//! basis, so every decoded stride is smooth and periodic (its end meets its start).

use crate::params::VaeParams;
use tch::{nn, nn::Module, Kind, Tensor};

pub const STRIDE_SAMPLES: i64 = 100;
pub const LATENT_DIMS: i64 = 2;

pub struct Vae {
    conv1: nn::Conv1D,
    conv2: nn::Conv1D,
    enc: nn::Linear,
    mu: nn::Linear,
    log_var: nn::Linear,
    dec1: nn::Linear,
    dec2: nn::Linear,
    coefficients: nn::Linear,
    /// (2·harmonics + 1, 100): 1, cos(2πkτ/100), sin(2πkτ/100).
    basis: Tensor,
}

/// The Fourier basis over one stride of [`STRIDE_SAMPLES`] points.
pub fn fourier_basis(harmonics: usize) -> Tensor {
    let n = STRIDE_SAMPLES as usize;
    let mut rows = vec![1.0f32; n];
    for k in 1..=harmonics {
        for f in [f64::cos, f64::sin] {
            rows.extend((0..n).map(|t| f(2.0 * std::f64::consts::PI * (k * t) as f64 / n as f64) as f32));
        }
    }
    Tensor::from_slice(&rows).view([(2 * harmonics + 1) as i64, STRIDE_SAMPLES])
}

impl Vae {
    pub fn new(vs: &nn::Path, p: &VaeParams) -> Vae {
        let conv = |c_in, c_out, name: &str| {
            nn::conv1d(
                vs / name,
                c_in,
                c_out,
                5,
                nn::ConvConfig {
                    padding: 2,
                    ..Default::default()
                },
            )
        };
        let h = p.hidden as i64;
        // Two poolings by 2: 100 -> 50 -> 25 samples of 32 channels.
        let flat = 32 * (STRIDE_SAMPLES / 4);
        Vae {
            conv1: conv(1, 16, "conv1"),
            conv2: conv(16, 32, "conv2"),
            enc: nn::linear(vs / "enc", flat, h, Default::default()),
            mu: nn::linear(vs / "mu", h, LATENT_DIMS, Default::default()),
            log_var: nn::linear(vs / "log_var", h, LATENT_DIMS, Default::default()),
            dec1: nn::linear(vs / "dec1", LATENT_DIMS, h, Default::default()),
            dec2: nn::linear(vs / "dec2", h, h, Default::default()),
            coefficients: nn::linear(
                vs / "coefficients",
                h,
                (2 * p.harmonics + 1) as i64,
                Default::default(),
            ),
            basis: fourier_basis(p.harmonics).to_device(vs.device()),
        }
    }

    /// (B, 100) normalised strides → (μ, log σ²), each (B, 2).
    pub fn encode(&self, x: &Tensor) -> (Tensor, Tensor) {
        let h = x
            .unsqueeze(1)
            .apply(&self.conv1)
            .relu()
            .max_pool1d([2], [2], [0], [1], false)
            .apply(&self.conv2)
            .relu()
            .max_pool1d([2], [2], [0], [1], false)
            .flatten(1, -1)
            .apply(&self.enc)
            .relu();
        (self.mu.forward(&h), self.log_var.forward(&h))
    }

    /// (B, 2) latents → (B, 100) normalised strides.
    pub fn decode(&self, z: &Tensor) -> Tensor {
        z.apply(&self.dec1)
            .relu()
            .apply(&self.dec2)
            .relu()
            .apply(&self.coefficients)
            .matmul(&self.basis)
    }

    /// Reconstruction MSE and KL divergence (mean over the batch) with a sampled latent.
    pub fn losses(&self, x: &Tensor) -> (Tensor, Tensor) {
        let (mu, log_var) = self.encode(x);
        let z = &mu + Tensor::randn_like(&mu) * (&log_var * 0.5).exp();
        let recon = self.decode(&z).mse_loss(x, tch::Reduction::Mean);
        let kl = ((&log_var + 1.0 - mu.pow_tensor_scalar(2) - log_var.exp()).sum_dim_intlist(
            1,
            false,
            Kind::Float,
        ) * -0.5)
            .mean(Kind::Float);
        (recon, kl)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoded_strides_are_periodic_and_shaped() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let vae = Vae::new(&vs.root(), &VaeParams::default());
        let x = Tensor::randn([5, STRIDE_SAMPLES], (Kind::Float, tch::Device::Cpu));
        let (mu, lv) = vae.encode(&x);
        assert_eq!(mu.size(), vec![5, 2]);
        assert_eq!(lv.size(), vec![5, 2]);
        let y = vae.decode(&mu);
        assert_eq!(y.size(), vec![5, STRIDE_SAMPLES]);
        // Periodic: sample 100 (the next heel strike) would equal sample 0; the step from the
        // last sample back to the first is as small as any other step.
        let v: Vec<f32> = Vec::try_from(y.get(0)).unwrap();
        let steps: Vec<f32> = v.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
        let wrap = (v[0] - v[99]).abs();
        assert!(wrap <= 1.5 * steps.iter().cloned().fold(0.0, f32::max) + 1e-6);
    }

    #[test]
    fn the_basis_is_orthogonal() {
        let b = fourier_basis(3);
        let g = b.matmul(&b.tr());
        let v: Vec<f32> = Vec::try_from(g.flatten(0, -1)).unwrap();
        for i in 0..7 {
            for j in 0..7 {
                let want = if i != j {
                    0.0
                } else if i == 0 {
                    100.0
                } else {
                    50.0
                };
                assert!((v[i * 7 + j] - want).abs() < 1e-3, "{i} {j} {}", v[i * 7 + j]);
            }
        }
    }
}
