//! The vae stage: a 70/30 split by stride pair (seeded; a patient stride and its therapist
//! stride stay together), one VAE per joint on the training split, latents of every stride,
//! and reconstruction rMSE (degrees) of the VAE and of PCA-2 on the validation split, broken
//! down as in the paper: overall, per joint, per owner, per dyad and leg.

use crate::error::VaeError;
use crate::params::ValidVaeParams;
use crate::pca::Pca;
use crate::train::{train, EpochReport, TrainedVae};
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};
use std::collections::{BTreeMap, BTreeSet};

pub const JOINTS: [&str; 2] = ["hip", "knee"];

pub struct StrideInput {
    pub dyad: u32,
    pub leg: String,
    pub owner: String,
    pub pair: u64,
    pub hip_rad: Vec<f64>,
    pub knee_rad: Vec<f64>,
}

impl StrideInput {
    fn joint(&self, j: usize) -> &Vec<f64> {
        if j == 0 {
            &self.hip_rad
        } else {
            &self.knee_rad
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct StageMetric {
    pub key: String,
    pub value: f64,
    pub labels: BTreeMap<String, String>,
}

pub struct VaeStageOutput {
    /// Per stride: hip z (2), knee z (2).
    pub latents: Vec<[f64; 4]>,
    /// Per stride: in the validation split.
    pub validation: Vec<bool>,
    pub metrics: Vec<StageMetric>,
    /// Hip and knee models.
    pub models: Vec<TrainedVae>,
}

/// Validation pairs: a seeded shuffle of the distinct pair ids, the first `fraction` of them.
pub fn validation_pairs(pairs: impl Iterator<Item = u64>, fraction: f64, seed: u64) -> BTreeSet<u64> {
    let mut ids: Vec<u64> = pairs.collect::<BTreeSet<_>>().into_iter().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_5711);
    for i in (1..ids.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        ids.swap(i, j);
    }
    let n = (ids.len() as f64 * fraction).round() as usize;
    ids.into_iter().take(n).collect()
}

/// (joint index, stride, rMSE in degrees) of one reconstruction.
type StrideError<'a> = (usize, &'a StrideInput, f64);

fn stride_rmse_deg(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64)
        .sqrt()
        .to_degrees()
}

/// Mean and standard deviation over strides of the per-stride rMSE, per breakdown group.
fn breakdown(model: &str, split: &str, rows: &[(usize, &StrideInput, f64)], out: &mut Vec<StageMetric>) {
    let mut groups: BTreeMap<Vec<(String, String)>, Vec<f64>> = BTreeMap::new();
    for &(j, s, e) in rows {
        let joint = JOINTS[j].to_string();
        let dyad = s.dyad.to_string();
        let l = |pairs: &[(&str, &str)]| {
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect::<Vec<_>>()
        };
        for key in [
            l(&[]),
            l(&[("joint", &joint)]),
            l(&[("owner", &s.owner)]),
            l(&[("joint", &joint), ("owner", &s.owner)]),
            l(&[("dyad", &dyad), ("leg", &s.leg), ("owner", &s.owner)]),
        ] {
            groups.entry(key).or_default().push(e);
        }
    }
    for (labels, v) in groups {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let std = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        let mut labels: BTreeMap<String, String> = labels.into_iter().collect();
        labels.insert("split".into(), split.into());
        labels.insert("unit".into(), "deg".into());
        out.push(StageMetric {
            key: format!("{model}_rmse"),
            value: mean,
            labels: labels.clone(),
        });
        out.push(StageMetric {
            key: format!("{model}_rmse_std"),
            value: std,
            labels,
        });
    }
}

/// Trains the hip and knee VAEs on `strides` and measures them against PCA-2.
pub fn run_vae_stage(
    strides: &[StrideInput],
    params: &ValidVaeParams,
    on_epoch: &mut dyn FnMut(&str, &EpochReport),
) -> Result<VaeStageOutput, VaeError> {
    let p = params.get();
    let held_out = validation_pairs(strides.iter().map(|s| s.pair), p.validation_fraction, p.seed);
    let validation: Vec<bool> = strides.iter().map(|s| held_out.contains(&s.pair)).collect();
    let mut latents = vec![[0.0; 4]; strides.len()];
    let mut models = Vec::new();
    let mut errors: BTreeMap<(&str, &str), Vec<StrideError>> = BTreeMap::new();
    for (j, joint) in JOINTS.iter().enumerate() {
        let pick = |val: bool| -> Vec<Vec<f64>> {
            strides
                .iter()
                .zip(&validation)
                .filter(|(_, v)| **v == val)
                .map(|(s, _)| s.joint(j).clone())
                .collect()
        };
        let (tr, va) = (pick(false), pick(true));
        let vae = train(&tr, &va, params, &mut |e| on_epoch(joint, e))?;
        let all: Vec<Vec<f64>> = strides.iter().map(|s| s.joint(j).clone()).collect();
        let z = vae.encode(&all)?;
        let rec = vae.decode(&z);
        let pca = Pca::fit(&tr, 2).reconstruct(&all);
        for (i, s) in strides.iter().enumerate() {
            latents[i][2 * j] = z[i][0];
            latents[i][2 * j + 1] = z[i][1];
            let split = if validation[i] { "validation" } else { "train" };
            errors
                .entry(("vae", split))
                .or_default()
                .push((j, s, stride_rmse_deg(&rec[i], s.joint(j))));
            errors
                .entry(("pca2", split))
                .or_default()
                .push((j, s, stride_rmse_deg(&pca[i], s.joint(j))));
        }
        models.push(vae);
    }
    let mut metrics = Vec::new();
    for ((model, split), rows) in &errors {
        breakdown(model, split, rows, &mut metrics);
    }
    for (j, m) in models.iter().enumerate() {
        let label = BTreeMap::from([("joint".to_string(), JOINTS[j].to_string())]);
        for (key, value) in [
            ("vae_epochs", m.meta.epochs_run as f64),
            ("vae_best_epoch", m.meta.best_epoch as f64),
            ("vae_best_validation_loss", m.meta.best_validation_loss),
        ] {
            metrics.push(StageMetric {
                key: key.into(),
                value,
                labels: label.clone(),
            });
        }
    }
    Ok(VaeStageOutput {
        latents,
        validation,
        metrics,
        models,
    })
}
