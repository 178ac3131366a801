//! The PTFF stages after segmentation: vae, gmm and forcefield.

use super::{emit, input, progress};
use anyhow::Context;
use dyad_runner::{JobSpec, Metric};
use dyad_strides::{LatentRow, Owner};
use std::collections::BTreeMap;

/// Trains the hip and knee VAEs on the kept strides; writes the models and the latent table.
pub fn vae(spec: &JobSpec) -> anyhow::Result<()> {
    let params: dyad_vae::VaeParams =
        serde_json::from_value(spec.params.clone()).context("vae parameters")?;
    let params = params.validate()?;
    let strides_dir = input(spec, "strides")?;
    let strides = dyad_strides::read_strides(&strides_dir.join(dyad_strides::KEPT_FILE))?;
    let inputs: Vec<dyad_vae::StrideInput> = strides
        .iter()
        .map(|s| dyad_vae::StrideInput {
            dyad: s.dyad,
            leg: s.leg.name().into(),
            owner: s.owner.name().into(),
            pair: s.pair,
            hip_rad: s.hip_rad.clone(),
            knee_rad: s.knee_rad.clone(),
        })
        .collect();
    let max_epochs = params.get().max_epochs;
    let mut done = 0usize;
    let out = dyad_vae::run_vae_stage(&inputs, &params, &mut |joint, e| {
        for (key, v) in [
            ("vae_train_loss", e.train_loss),
            ("vae_validation_loss", e.validation_loss),
        ] {
            let mut m = Metric::new(key, v).label("joint", joint);
            m.step = Some(e.epoch as i64);
            emit(m);
        }
        done += 1;
        progress(done, 2 * max_epochs, &format!("epochs ({joint}, early stopping)"));
    })?;
    std::fs::create_dir_all(&spec.output).with_context(|| format!("creating {}", spec.output.display()))?;
    for (model, joint) in out.models.iter().zip(dyad_vae::JOINTS) {
        model.save(&spec.output, &format!("vae_{joint}"))?;
    }
    dyad_strides::write_latents(
        &spec.output.join(dyad_strides::LATENTS_FILE),
        &strides,
        &out.latents,
        &out.validation,
    )?;
    for m in out.metrics {
        let mut metric = Metric::new(&m.key, m.value);
        metric.labels = m.labels;
        emit(metric);
    }
    Ok(())
}

const JOINTS: [&str; 2] = ["hip", "knee"];
const OWNERS: [Owner; 2] = [Owner::Patient, Owner::Therapist];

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

fn mixture_file(joint: &str, owner: Owner) -> String {
    format!("gmm_{joint}_{}.json", owner.name())
}

/// Fits the four force-field mixtures on the training pairs and scores them on validation.
pub fn gmm(spec: &JobSpec) -> anyhow::Result<()> {
    // The `[gmm]` table's own checks (candidates included), then the fit's.
    let table: dyad_params::gmm::GmmStage =
        serde_json::from_value(spec.params.clone()).context("gmm parameters")?;
    let candidates = table.validate()?.into_inner().candidates;
    let mut fit_params = spec.params.clone();
    if let Some(o) = fit_params.as_object_mut() {
        o.remove("candidates");
    }
    let params: dyad_gmm::GmmParams = serde_json::from_value(fit_params).context("gmm parameters")?;
    let params = params.validate()?;
    let vae_dir = input(spec, "vae")?;
    let latents = dyad_strides::read_latents(&vae_dir.join(dyad_strides::LATENTS_FILE))?;
    let pairs = pairs(&latents);
    std::fs::create_dir_all(&spec.output).with_context(|| format!("creating {}", spec.output.display()))?;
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
            let mixture = if candidates.is_empty() {
                dyad_gmm::fit(&train, &params)?
            } else {
                let (m, scores) = dyad_gmm::select_components(&train, &valid, &candidates, &params)?;
                for (k, ll) in scores {
                    let mut metric = label(Metric::new("gmm_candidate_validation_mean_log_likelihood", ll));
                    metric.step = Some(k as i64);
                    emit(metric);
                }
                m
            };
            emit(label(Metric::new("gmm_components", mixture.components() as f64)));
            emit(label(Metric::new(
                "gmm_train_mean_log_likelihood",
                mixture.mean_log_likelihood(&train),
            )));
            emit(label(Metric::new(
                "gmm_validation_mean_log_likelihood",
                mixture.mean_log_likelihood(&valid),
            )));
            // How much of the validation forces the field explains: R² of E[F|z] against F.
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
            emit(label(Metric::new(
                "gmr_validation_r2",
                1.0 - ss_res / ss_tot.max(1e-300),
            )));
            let path = spec.output.join(mixture_file(joint, owner));
            std::fs::write(&path, serde_json::to_vec_pretty(&mixture)?)
                .with_context(|| format!("writing {}", path.display()))?;
            done += 1;
            progress(done, 4, "mixtures");
        }
    }
    Ok(())
}

/// E[F|z] on a grid per joint and owner, decoded stride glyphs, the latent scatter and the
/// force-field plots.
pub fn forcefield(spec: &JobSpec) -> anyhow::Result<()> {
    let table: dyad_params::forcefield::ForcefieldParams =
        serde_json::from_value(spec.params.clone()).context("forcefield parameters")?;
    let table = table.validate()?;
    let (n, g) = (table.grid_points, table.glyph_points);
    let (vae_dir, gmm_dir) = (input(spec, "vae")?, input(spec, "gmm")?);
    let latents = dyad_strides::read_latents(&vae_dir.join(dyad_strides::LATENTS_FILE))?;
    std::fs::create_dir_all(&spec.output).with_context(|| format!("creating {}", spec.output.display()))?;
    let mut grids = serde_json::Map::new();
    let mut panels_data = Vec::new();
    for (j, joint) in JOINTS.iter().enumerate() {
        let z_of = |l: &LatentRow| if j == 0 { l.z_hip } else { l.z_knee };
        let all: Vec<[f64; 2]> = latents.iter().map(z_of).collect();
        let bounds = dyad_forcefield::bounds(&all);
        let points: Vec<dyad_forcefield::LatentPoint> = latents
            .iter()
            .map(|l| dyad_forcefield::LatentPoint {
                dyad: l.dyad,
                group: match (l.owner, l.leg) {
                    (Owner::Patient, dyad_strides::Leg::Left) => dyad_forcefield::Group::PatientLeft,
                    (Owner::Patient, dyad_strides::Leg::Right) => dyad_forcefield::Group::PatientRight,
                    (Owner::Therapist, dyad_strides::Leg::Right) => dyad_forcefield::Group::TherapistRight,
                    (Owner::Therapist, dyad_strides::Leg::Left) => dyad_forcefield::Group::TherapistLeft,
                },
                z: z_of(l),
            })
            .collect();
        dyad_forcefield::plot_latents(
            &spec.output,
            &format!("latents_{joint}"),
            &format!("{joint} latents per dyad (2-sigma ellipses)"),
            &points,
        )?;
        let vae = dyad_vae::TrainedVae::load(vae_dir, &format!("vae_{joint}"))?;
        let glyph_grid = dyad_forcefield::FieldGrid::evaluate(bounds, g, &mut |_| [0.0, 0.0]);
        let glyph_z: Vec<[f64; 2]> = (0..g)
            .flat_map(|iy| (0..g).map(move |ix| (ix, iy)))
            .map(|(ix, iy)| glyph_grid.at(ix, iy).0)
            .collect();
        let decoded = vae.decode(&glyph_z);
        for owner in OWNERS {
            let path = gmm_dir.join(mixture_file(joint, owner));
            let mixture: dyad_gmm::Mixture = serde_json::from_slice(
                &std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?,
            )
            .with_context(|| format!("parsing {}", path.display()))?;
            let mut failure = None;
            let grid = dyad_forcefield::FieldGrid::evaluate(bounds, n, &mut |z| match mixture.regress(
                &z,
                &[0, 1],
                &[2, 3],
            ) {
                Ok(f) => [f[0], f[1]],
                Err(e) => {
                    failure.get_or_insert(e.to_string());
                    [f64::NAN, f64::NAN]
                }
            });
            if let Some(e) = failure {
                anyhow::bail!("regressing the {joint} {} field: {e}", owner.name());
            }
            let magnitude =
                grid.force.iter().map(|f| f[0].hypot(f[1])).sum::<f64>() / grid.force.len() as f64;
            emit(
                Metric::new("field_mean_magnitude", magnitude)
                    .label("joint", joint)
                    .label("owner", owner.name())
                    .label("unit", "Nm/rad x latent"),
            );
            grids.insert(format!("{joint}_{}", owner.name()), serde_json::to_value(&grid)?);
            let own: Vec<[f64; 2]> = latents.iter().filter(|l| l.owner == owner).map(z_of).collect();
            panels_data.push((
                format!("{} {joint}", owner.name()),
                grid,
                own,
                glyph_z.clone(),
                decoded.clone(),
            ));
        }
    }
    let path = spec.output.join("forcefield.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&grids)?)
        .with_context(|| format!("writing {}", path.display()))?;
    let glyphs: Vec<Vec<dyad_forcefield::Glyph>> = panels_data
        .iter()
        .map(|(_, _, _, zs, strides)| {
            zs.iter()
                .zip(strides)
                .map(|(z, s)| dyad_forcefield::Glyph {
                    z: *z,
                    stride_rad: s.clone(),
                })
                .collect()
        })
        .collect();
    // The paper's order: patient hip, therapist hip, patient knee, therapist knee.
    let panels: Vec<dyad_forcefield::FieldPanel> = panels_data
        .iter()
        .zip(&glyphs)
        .map(
            |((title, grid, points, _, _), glyphs)| dyad_forcefield::FieldPanel {
                title: title.clone(),
                grid,
                points,
                glyphs,
            },
        )
        .collect();
    let files = dyad_forcefield::plot_fields(&spec.output, "force_fields", &panels)?;
    emit(Metric::new("plots", (files.len() + 4) as f64));
    Ok(())
}
