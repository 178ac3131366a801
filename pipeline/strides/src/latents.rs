//! The latent table: one row per stride (its identity, split and stiffness from the stride
//! table) with the hip and knee VAE latents. Parquet, written through a temporary name.

use crate::columns::Columns;
use crate::error::StridesError;
use crate::table::{Leg, Owner, Stride};
use polars::prelude::*;
use std::path::Path;

pub const LATENTS_FILE: &str = "latents.parquet";

#[derive(Clone, Debug, PartialEq)]
pub struct LatentRow {
    pub dyad: u32,
    pub session: u32,
    pub leg: Leg,
    pub owner: Owner,
    pub pair: u64,
    pub validation: bool,
    pub k_p_hip_nm_per_rad: f64,
    pub k_p_knee_nm_per_rad: f64,
    pub k_t_hip_nm_per_rad: f64,
    pub k_t_knee_nm_per_rad: f64,
    pub z_hip: [f64; 2],
    pub z_knee: [f64; 2],
}

/// Writes the latents of `strides` (same order) to `path`.
pub fn write_latents(
    path: &Path,
    strides: &[Stride],
    z: &[[f64; 4]],
    validation: &[bool],
) -> Result<(), StridesError> {
    let werr = |e: &dyn std::fmt::Display| StridesError::Write {
        path: path.into(),
        message: e.to_string(),
    };
    let f64s = |f: &dyn Fn(usize) -> f64| (0..strides.len()).map(f).collect::<Vec<f64>>();
    let cols = vec![
        Column::new(
            "dyad".into(),
            strides.iter().map(|s| s.dyad).collect::<Vec<u32>>(),
        ),
        Column::new(
            "session".into(),
            strides.iter().map(|s| s.session).collect::<Vec<u32>>(),
        ),
        Column::new(
            "leg".into(),
            strides.iter().map(|s| s.leg.name()).collect::<Vec<_>>(),
        ),
        Column::new(
            "owner".into(),
            strides.iter().map(|s| s.owner.name()).collect::<Vec<_>>(),
        ),
        Column::new(
            "pair".into(),
            strides.iter().map(|s| s.pair).collect::<Vec<u64>>(),
        ),
        Column::new(
            "split".into(),
            validation
                .iter()
                .map(|&v| if v { "validation" } else { "train" })
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "k_p_hip_nm_per_rad".into(),
            f64s(&|i| strides[i].k_p_hip_nm_per_rad),
        ),
        Column::new(
            "k_p_knee_nm_per_rad".into(),
            f64s(&|i| strides[i].k_p_knee_nm_per_rad),
        ),
        Column::new(
            "k_t_hip_nm_per_rad".into(),
            f64s(&|i| strides[i].k_t_hip_nm_per_rad),
        ),
        Column::new(
            "k_t_knee_nm_per_rad".into(),
            f64s(&|i| strides[i].k_t_knee_nm_per_rad),
        ),
        Column::new("z_hip_1".into(), f64s(&|i| z[i][0])),
        Column::new("z_hip_2".into(), f64s(&|i| z[i][1])),
        Column::new("z_knee_1".into(), f64s(&|i| z[i][2])),
        Column::new("z_knee_2".into(), f64s(&|i| z[i][3])),
    ];
    let mut df = DataFrame::new_infer_height(cols).map_err(|e| werr(&e))?;
    let fill = |tmp: &Path| {
        let file = std::fs::File::create(tmp).map_err(|e| werr(&e))?;
        ParquetWriter::new(file)
            .finish(&mut df)
            .map(|_| ())
            .map_err(|e| werr(&e))
    };
    dyad_files::write_with(path, fill, |e| werr(&e))
}

pub fn read_latents(path: &Path) -> Result<Vec<LatentRow>, StridesError> {
    let c = Columns::read(path, "latent table", "vae")?;
    let bad = |m: String| c.bad(m);
    let (f, u, s) = (|n: &str| c.f64s(n), |n: &str| c.u32s(n), |n: &str| c.strs(n));
    let pair = c.u64s("pair")?;
    let (dyad, session, leg, owner, split) = (u("dyad")?, u("session")?, s("leg")?, s("owner")?, s("split")?);
    let k: Vec<Vec<f64>> = [
        "k_p_hip_nm_per_rad",
        "k_p_knee_nm_per_rad",
        "k_t_hip_nm_per_rad",
        "k_t_knee_nm_per_rad",
    ]
    .iter()
    .map(|n| f(n))
    .collect::<Result<_, _>>()?;
    let z: Vec<Vec<f64>> = ["z_hip_1", "z_hip_2", "z_knee_1", "z_knee_2"]
        .iter()
        .map(|n| f(n))
        .collect::<Result<_, _>>()?;
    (0..c.df.height())
        .map(|i| {
            Ok(LatentRow {
                dyad: dyad[i],
                session: session[i],
                leg: if leg[i] == "left" { Leg::Left } else { Leg::Right },
                owner: match owner[i].as_str() {
                    "patient" => Owner::Patient,
                    "therapist" => Owner::Therapist,
                    other => return Err(bad(format!("owner: row {i} is `{other}`"))),
                },
                pair: pair[i],
                validation: split[i] == "validation",
                k_p_hip_nm_per_rad: k[0][i],
                k_p_knee_nm_per_rad: k[1][i],
                k_t_hip_nm_per_rad: k[2][i],
                k_t_knee_nm_per_rad: k[3][i],
                z_hip: [z[0][i], z[1][i]],
                z_knee: [z[2][i], z[3][i]],
            })
        })
        .collect()
}
