//! The forcefield stage: E[F|z] on a grid per joint and owner, the VAE's decoded stride glyphs,
//! the latent scatter and the force-field plots.

use crate::{FieldGrid, FieldPanel, ForcefieldError, Glyph, Group, LatentPoint};
use dyad_gmm::{mixture_file, read_mixture, Mixture, JOINTS, OWNERS};
use dyad_params::{forcefield::ForcefieldParams, Valid};
use dyad_stage::{Folders, Metric, Sink};
use dyad_strides::{LatentRow, Leg, Owner};
use std::path::Path;

pub const FIELDS_FILE: &str = "forcefield.json";

/// One panel's data before plotting: title, grid, the owner's latents, glyph positions and
/// the strides decoded there.
struct PanelData {
    title: String,
    grid: FieldGrid,
    points: Vec<[f64; 2]>,
    glyph_z: Vec<[f64; 2]>,
    decoded: Vec<Vec<f64>>,
}

fn group(l: &LatentRow) -> Group {
    match (l.owner, l.leg) {
        (Owner::Patient, Leg::Left) => Group::PatientLeft,
        (Owner::Patient, Leg::Right) => Group::PatientRight,
        (Owner::Therapist, Leg::Right) => Group::TherapistRight,
        (Owner::Therapist, Leg::Left) => Group::TherapistLeft,
    }
}

/// E[F|z] of `mixture` on an n × n grid over `bounds`; the first regression failure fails it.
fn field(
    mixture: &Mixture,
    bounds: [f64; 4],
    n: usize,
    joint: &'static str,
    owner: Owner,
) -> Result<FieldGrid, ForcefieldError> {
    let mut failure = None;
    let grid = FieldGrid::evaluate(bounds, n, &mut |z| match mixture.regress(&z, &[0, 1], &[2, 3]) {
        Ok(f) => [f[0], f[1]],
        Err(e) => {
            failure.get_or_insert(e.to_string());
            [f64::NAN, f64::NAN]
        }
    });
    match failure {
        Some(message) => Err(ForcefieldError::Regress {
            joint,
            owner: owner.name(),
            message,
        }),
        None => Ok(grid),
    }
}

/// Inputs `vae` (the latent table and the models) and `gmm` (the four mixtures).
pub fn forcefield_stage(
    params: &Valid<ForcefieldParams>,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<(), ForcefieldError> {
    let (n, g) = (params.get().grid_points, params.get().glyph_points);
    let (vae_dir, gmm_dir) = (io.input("vae")?, io.input("gmm")?);
    let latents = dyad_strides::read_latents(&vae_dir.join(dyad_strides::LATENTS_FILE))?;
    std::fs::create_dir_all(&io.output).map_err(|e| io_error(&io.output, e))?;
    let mut grids = serde_json::Map::new();
    let mut panels = Vec::new();
    for (j, joint) in JOINTS.iter().enumerate() {
        let z_of = |l: &LatentRow| if j == 0 { l.z_hip } else { l.z_knee };
        let all: Vec<[f64; 2]> = latents.iter().map(z_of).collect();
        let bounds = crate::bounds(&all);
        let points: Vec<LatentPoint> = latents
            .iter()
            .map(|l| LatentPoint {
                dyad: l.dyad,
                group: group(l),
                z: z_of(l),
            })
            .collect();
        let title = format!("{joint} latents per dyad (2-sigma ellipses)");
        crate::plot_latents(&io.output, &format!("latents_{joint}"), &title, &points)?;
        let vae = dyad_vae::TrainedVae::load(vae_dir, &format!("vae_{joint}"))?;
        let glyph_grid = FieldGrid::evaluate(bounds, g, &mut |_| [0.0, 0.0]);
        let glyph_z: Vec<[f64; 2]> = (0..g)
            .flat_map(|iy| (0..g).map(move |ix| (ix, iy)))
            .map(|(ix, iy)| glyph_grid.at(ix, iy).0)
            .collect();
        let decoded = vae.decode(&glyph_z);
        for owner in OWNERS {
            let mixture = read_mixture(&gmm_dir.join(mixture_file(joint, owner)))?;
            let grid = field(&mixture, bounds, n, joint, owner)?;
            let magnitude =
                grid.force.iter().map(|f| f[0].hypot(f[1])).sum::<f64>() / grid.force.len() as f64;
            sink.metric(
                Metric::new("field_mean_magnitude", magnitude)
                    .label("joint", joint)
                    .label("owner", owner.name())
                    .label("unit", "Nm/rad x latent"),
            );
            let key = format!("{joint}_{}", owner.name());
            grids.insert(
                key,
                serde_json::to_value(&grid).map_err(|e| io_error(&io.output, e))?,
            );
            panels.push(PanelData {
                title: format!("{} {joint}", owner.name()),
                grid,
                points: latents.iter().filter(|l| l.owner == owner).map(z_of).collect(),
                glyph_z: glyph_z.clone(),
                decoded: decoded.clone(),
            });
        }
    }
    let path = io.output.join(FIELDS_FILE);
    let bytes = serde_json::to_vec_pretty(&grids).map_err(|e| io_error(&path, e))?;
    dyad_files::write(&path, &bytes).map_err(|e| io_error(&path, e))?;
    let files = plot(&io.output, &panels)?;
    sink.metric(Metric::new("plots", (files + 4) as f64));
    Ok(())
}

/// The paper's four panels (patient hip, therapist hip, patient knee, therapist knee) as PNG
/// and SVG; returns how many files were written.
fn plot(dir: &Path, data: &[PanelData]) -> Result<usize, ForcefieldError> {
    let glyphs: Vec<Vec<Glyph>> = data
        .iter()
        .map(|p| {
            p.glyph_z
                .iter()
                .zip(&p.decoded)
                .map(|(z, s)| Glyph {
                    z: *z,
                    stride_rad: s.clone(),
                })
                .collect()
        })
        .collect();
    let panels: Vec<FieldPanel> = data
        .iter()
        .zip(&glyphs)
        .map(|(p, glyphs)| FieldPanel {
            title: p.title.clone(),
            grid: &p.grid,
            points: &p.points,
            glyphs,
        })
        .collect();
    Ok(crate::plot_fields(dir, "force_fields", &panels)?.len())
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ForcefieldError {
    ForcefieldError::Io {
        path: path.into(),
        message: e.to_string(),
    }
}
