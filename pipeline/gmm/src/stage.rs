//! The gmm stage: the Patient–Therapist Force Field's four mixtures (hip and knee, patient and
//! therapist), each over [z_own, F_own] of the training pairs, scored on the validation pairs.

use crate::{fit, select_components, GmmError, GmmParams, Mixture};
use dyad_params::{gmm::GmmStage, Valid};
use dyad_stage::{Folders, Metric, Sink};
use dyad_strides::{LatentRow, Owner};
use std::collections::BTreeMap;

pub const JOINTS: [&str; 2] = ["hip", "knee"];
pub const OWNERS: [Owner; 2] = [Owner::Patient, Owner::Therapist];

/// The file of one mixture in the stage's output (`gmm_hip_patient.json`).
pub fn mixture_file(joint: &str, owner: Owner) -> String {
    format!("gmm_{joint}_{}.json", owner.name())
}

/// Patient and therapist latent rows of each pair.
fn pairs(latents: &[LatentRow]) -> Vec<(&LatentRow, &LatentRow)> {
    let mut by_pair: BTreeMap<u64, [Option<&LatentRow>; 2]> = BTreeMap::new();
    for l in latents {
        by_pair.entry(l.pair).or_default()[(l.owner == Owner::Therapist) as usize] = Some(l);
    }
    by_pair
        .into_values()
        .filter_map(|[p, t]| Some((p?, t?)))
        .collect()
}

/// [z_own, F_own] of a pair for one joint: F_p = K_p (z_t − z_p), F_t = K_t (z_p − z_t).
fn force_row(p: &LatentRow, t: &LatentRow, joint: usize, owner: Owner) -> Vec<f64> {
    let (zp, zt, kp, kt) = if joint == 0 {
        (p.z_hip, t.z_hip, p.k_p_hip_nm_per_rad, p.k_t_hip_nm_per_rad)
    } else {
        (p.z_knee, t.z_knee, p.k_p_knee_nm_per_rad, p.k_t_knee_nm_per_rad)
    };
    match owner {
        Owner::Patient => vec![zp[0], zp[1], kp * (zt[0] - zp[0]), kp * (zt[1] - zp[1])],
        Owner::Therapist => vec![zt[0], zt[1], kt * (zp[0] - zt[0]), kt * (zp[1] - zt[1])],
    }
}

/// How much of the validation forces the field explains: R² of E[F|z] against F.
fn field_r2(mixture: &Mixture, valid: &[Vec<f64>]) -> Result<f64, GmmError> {
    let z: Vec<Vec<f64>> = valid.iter().map(|r| r[..2].to_vec()).collect();
    let predicted = mixture.regress_many(&z, &[0, 1], &[2, 3])?;
    let mean: Vec<f64> = (0..2)
        .map(|d| valid.iter().map(|r| r[2 + d]).sum::<f64>() / valid.len().max(1) as f64)
        .collect();
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    for (r, f) in valid.iter().zip(&predicted) {
        for d in 0..2 {
            ss_res += (r[2 + d] - f[d]).powi(2);
            ss_tot += (r[2 + d] - mean[d]).powi(2);
        }
    }
    Ok(1.0 - ss_res / ss_tot.max(1e-300))
}

/// Fits the four mixtures on the `vae` input's latent table (with `candidates`, the number of
/// components is chosen on the validation pairs) and writes each as JSON.
pub fn gmm_stage(table: &Valid<GmmStage>, io: &Folders, sink: &mut dyn Sink) -> Result<(), GmmError> {
    let t = table.get();
    let params = GmmParams::from(t).validate()?;
    let vae_dir = io.input("vae")?;
    let latents = dyad_strides::read_latents(&vae_dir.join(dyad_strides::LATENTS_FILE))?;
    let pairs = pairs(&latents);
    std::fs::create_dir_all(&io.output).map_err(|e| GmmError::io(&io.output, e))?;
    let mut done = 0;
    for (j, joint) in JOINTS.iter().enumerate() {
        for owner in OWNERS {
            let split = |validation: bool| -> Vec<Vec<f64>> {
                pairs
                    .iter()
                    .filter(|(p, _)| p.validation == validation)
                    .map(|(p, t)| force_row(p, t, j, owner))
                    .collect()
            };
            let (train, valid) = (split(false), split(true));
            let label = |m: Metric| m.label("joint", joint).label("owner", owner.name());
            let mixture = if t.candidates.is_empty() {
                fit(&train, &params)?
            } else {
                let (m, scores) = select_components(&train, &valid, &t.candidates, &params)?;
                for (k, ll) in scores {
                    let key = "gmm_candidate_validation_mean_log_likelihood";
                    sink.metric(label(Metric::new(key, ll)).at_step(k as i64));
                }
                m
            };
            sink.metric(label(Metric::new("gmm_components", mixture.components() as f64)));
            let train_ll = mixture.mean_log_likelihood(&train);
            sink.metric(label(Metric::new("gmm_train_mean_log_likelihood", train_ll)));
            let valid_ll = mixture.mean_log_likelihood(&valid);
            sink.metric(label(Metric::new("gmm_validation_mean_log_likelihood", valid_ll)));
            sink.metric(label(Metric::new(
                "gmr_validation_r2",
                field_r2(&mixture, &valid)?,
            )));
            let path = io.output.join(mixture_file(joint, owner));
            let bytes = serde_json::to_vec_pretty(&mixture).map_err(|e| GmmError::io(&path, e))?;
            dyad_files::write(&path, &bytes).map_err(|e| GmmError::io(&path, e))?;
            done += 1;
            sink.progress(done, 4, "mixtures");
        }
    }
    Ok(())
}

/// A mixture the gmm stage wrote, read back (by the forcefield stage).
pub fn read_mixture(path: &std::path::Path) -> Result<Mixture, GmmError> {
    let bytes = std::fs::read(path).map_err(|e| GmmError::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| GmmError::io(path, format!("not a mixture: {e}")))
}
