//! Training one VAE: strides normalised with the training split's statistics, Adam over
//! shuffled batches (seeded), early stopping on the validation reconstruction loss, and the
//! best epoch's weights kept.

use crate::error::VaeError;
use crate::model::{Vae, STRIDE_SAMPLES};
use crate::params::{VaeParams, ValidVaeParams};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::Path;
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

/// Statistics of the training strides (rad), stored with the model: the mean stride (per
/// sample, so the network learns deviations from it and starts at the mean, as PCA does) and
/// one standard deviation of the deviations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    pub mean_rad: Vec<f64>,
    pub std_rad: f64,
}

#[derive(Clone, Debug)]
pub struct EpochReport {
    pub epoch: usize,
    /// Reconstruction MSE + weighted KL on normalised strides, mean over the training batches.
    pub train_loss: f64,
    /// Reconstruction MSE of μ on the validation strides (normalised).
    pub validation_loss: f64,
}

/// What is saved beside the weights.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct VaeMeta {
    pub params: VaeParams,
    pub normalisation: Normalisation,
    pub epochs_run: usize,
    pub best_epoch: usize,
    pub best_validation_loss: f64,
}

pub struct TrainedVae {
    vs: nn::VarStore,
    vae: Vae,
    pub meta: VaeMeta,
}

fn tensor(rows: &[Vec<f64>], norm: &Normalisation) -> Result<Tensor, VaeError> {
    let mut flat = Vec::with_capacity(rows.len() * STRIDE_SAMPLES as usize);
    for (i, r) in rows.iter().enumerate() {
        if r.len() != STRIDE_SAMPLES as usize {
            return Err(VaeError::Data(format!(
                "stride {i} has {} samples, expected {STRIDE_SAMPLES}",
                r.len()
            )));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(VaeError::Data(format!("stride {i} sample {j} is not finite")));
        }
        flat.extend(
            r.iter()
                .zip(&norm.mean_rad)
                .map(|(v, m)| ((v - m) / norm.std_rad) as f32),
        );
    }
    Ok(Tensor::from_slice(&flat).view([rows.len() as i64, STRIDE_SAMPLES]))
}

/// Least-squares fit of `x` with `harmonics` Fourier harmonics (the basis rows are orthogonal).
fn fourier_projection(x: &[f64], harmonics: usize) -> Vec<f64> {
    let n = x.len();
    let mut out = vec![x.iter().sum::<f64>() / n as f64; n];
    for k in 1..=harmonics {
        let w = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let (a, b) = x.iter().enumerate().fold((0.0, 0.0), |(a, b), (t, v)| {
            (a + v * (w * t as f64).cos(), b + v * (w * t as f64).sin())
        });
        for (t, o) in out.iter_mut().enumerate() {
            *o += 2.0 / n as f64 * (a * (w * t as f64).cos() + b * (w * t as f64).sin());
        }
    }
    out
}

fn shuffled(n: usize, rng: &mut ChaCha8Rng) -> Vec<i64> {
    let mut idx: Vec<i64> = (0..n as i64).collect();
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        idx.swap(i, j);
    }
    idx
}

/// The best epoch so far: its number, validation loss and a copy of the weights.
type Best = (usize, f64, Vec<(String, Tensor)>);

/// Trains a VAE on `train` strides (rad, 100 samples each), stopping early on `validation`.
pub fn train(
    train: &[Vec<f64>],
    validation: &[Vec<f64>],
    params: &ValidVaeParams,
    on_epoch: &mut dyn FnMut(&EpochReport),
) -> Result<TrainedVae, VaeError> {
    let p = params.get();
    if train.len() < 2 || validation.is_empty() {
        return Err(VaeError::Data(format!(
            "{} training and {} validation strides: need at least 2 and 1",
            train.len(),
            validation.len()
        )));
    }
    let n = STRIDE_SAMPLES as usize;
    if let Some(i) = train.iter().position(|r| r.len() != n) {
        return Err(VaeError::Data(format!(
            "training stride {i} has {} samples, expected {n}",
            train[i].len()
        )));
    }
    let raw_mean: Vec<f64> = (0..n)
        .map(|k| train.iter().map(|r| r[k]).sum::<f64>() / train.len() as f64)
        .collect();
    // The mean stride, projected onto the decoder's Fourier basis, so that mean + decoded
    // deviation is still smooth and periodic.
    let mean = fourier_projection(&raw_mean, p.harmonics);
    let var = train
        .iter()
        .flat_map(|r| r.iter().zip(&mean).map(|(v, m)| (v - m).powi(2)))
        .sum::<f64>()
        / (train.len() * n) as f64;
    let norm = Normalisation {
        mean_rad: mean,
        std_rad: var.sqrt().max(1e-9),
    };
    let (xt, xv) = (tensor(train, &norm)?, tensor(validation, &norm)?);
    // Batches of 100-sample strides are too small to gain from intra-op threads, and extra
    // threads fight the runner's parallel jobs (10x slower when they do).
    tch::set_num_threads(1);
    tch::manual_seed(p.seed as i64);
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let vae = Vae::new(&vs.root(), p);
    let mut opt = nn::Adam::default().build(&vs, p.learning_rate)?;
    let mut best: Option<Best> = None;
    let mut epochs_run = 0;
    for epoch in 1..=p.max_epochs {
        epochs_run = epoch;
        let order = shuffled(train.len(), &mut rng);
        let (mut sum, mut batches) = (0.0, 0usize);
        for chunk in order.chunks(p.batch_size) {
            let x = xt.index_select(0, &Tensor::from_slice(chunk));
            let (recon, kl) = vae.losses(&x);
            let loss = recon + kl * p.kl_weight;
            opt.backward_step(&loss);
            sum += loss.double_value(&[]);
            batches += 1;
        }
        let validation_loss = tch::no_grad(|| {
            let (mu, _) = vae.encode(&xv);
            vae.decode(&mu)
                .mse_loss(&xv, tch::Reduction::Mean)
                .double_value(&[])
        });
        on_epoch(&EpochReport {
            epoch,
            train_loss: sum / batches.max(1) as f64,
            validation_loss,
        });
        if !validation_loss.is_finite() {
            return Err(VaeError::Data(format!(
                "validation loss is {validation_loss} at epoch {epoch}: lower learning_rate"
            )));
        }
        match &best {
            Some((_, b, _)) if validation_loss >= *b => {
                if epoch - best.as_ref().map_or(0, |b| b.0) >= p.patience {
                    break;
                }
            }
            _ => {
                let weights = vs
                    .variables()
                    .into_iter()
                    .map(|(k, v)| (k, v.detach().copy()))
                    .collect();
                best = Some((epoch, validation_loss, weights));
            }
        }
    }
    let (best_epoch, best_validation_loss, weights) = best.expect("at least one epoch ran");
    let vars = vs.variables();
    tch::no_grad(|| {
        for (k, w) in &weights {
            vars[k].shallow_clone().copy_(w);
        }
    });
    Ok(TrainedVae {
        vs,
        vae,
        meta: VaeMeta {
            params: p.clone(),
            normalisation: norm,
            epochs_run,
            best_epoch,
            best_validation_loss,
        },
    })
}

fn rows_of(t: &Tensor) -> Vec<Vec<f64>> {
    let m = t.size()[1] as usize;
    let flat: Vec<f64> = Vec::try_from(t.to_kind(Kind::Double).flatten(0, -1)).expect("f64 tensor");
    flat.chunks(m).map(|c| c.to_vec()).collect()
}

impl TrainedVae {
    /// μ of each stride (rad in, latent out).
    pub fn encode(&self, strides: &[Vec<f64>]) -> Result<Vec<[f64; 2]>, VaeError> {
        let x = tensor(strides, &self.meta.normalisation)?;
        let mu = tch::no_grad(|| self.vae.encode(&x).0);
        Ok(rows_of(&mu).into_iter().map(|r| [r[0], r[1]]).collect())
    }

    /// Strides (rad) decoded from latents.
    pub fn decode(&self, z: &[[f64; 2]]) -> Vec<Vec<f64>> {
        let flat: Vec<f32> = z.iter().flat_map(|v| [v[0] as f32, v[1] as f32]).collect();
        let zt = Tensor::from_slice(&flat).view([z.len() as i64, 2]);
        let y = tch::no_grad(|| self.vae.decode(&zt));
        let n = &self.meta.normalisation;
        rows_of(&y)
            .into_iter()
            .map(|r| {
                r.into_iter()
                    .zip(&n.mean_rad)
                    .map(|(v, m)| v * n.std_rad + m)
                    .collect()
            })
            .collect()
    }

    /// Strides rebuilt through μ (rad).
    pub fn reconstruct(&self, strides: &[Vec<f64>]) -> Result<Vec<Vec<f64>>, VaeError> {
        Ok(self.decode(&self.encode(strides)?))
    }

    /// `dir/{name}.safetensors` (weights) and `dir/{name}.json` (parameters, normalisation).
    pub fn save(&self, dir: &Path, name: &str) -> Result<(), VaeError> {
        let weights = dir.join(format!("{name}.safetensors"));
        self.vs.save(&weights)?;
        let meta = dir.join(format!("{name}.json"));
        std::fs::write(
            &meta,
            serde_json::to_vec_pretty(&self.meta).expect("meta serialises"),
        )
        .map_err(|e| VaeError::Io {
            path: meta,
            message: e.to_string(),
        })
    }

    pub fn load(dir: &Path, name: &str) -> Result<TrainedVae, VaeError> {
        let meta_path = dir.join(format!("{name}.json"));
        let io = |e: &dyn std::fmt::Display| VaeError::Io {
            path: meta_path.clone(),
            message: e.to_string(),
        };
        let meta: VaeMeta =
            serde_json::from_slice(&std::fs::read(&meta_path).map_err(|e| io(&e))?).map_err(|e| io(&e))?;
        let mut vs = nn::VarStore::new(Device::Cpu);
        let vae = Vae::new(&vs.root(), &meta.params);
        vs.load(dir.join(format!("{name}.safetensors")))?;
        Ok(TrainedVae { vs, vae, meta })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourier_projection_keeps_low_harmonics_and_drops_high_ones() {
        let n = 100;
        let low: Vec<f64> = (0..n)
            .map(|t| 1.0 + (2.0 * std::f64::consts::PI * 2.0 * t as f64 / n as f64).sin())
            .collect();
        let noisy: Vec<f64> = low
            .iter()
            .enumerate()
            .map(|(t, v)| v + 0.3 * (2.0 * std::f64::consts::PI * 30.0 * t as f64 / n as f64).cos())
            .collect();
        let p = fourier_projection(&noisy, 8);
        let err = p.iter().zip(&low).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-9, "{err}");
    }
}
