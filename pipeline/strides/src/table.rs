//! The stride table: one row per stride, patient and therapist strides paired by `pair`, each
//! with hip and knee resampled to [`SAMPLES`] points from heel strike to heel strike. Parquet
//! with list columns, written through a temporary name.

use crate::columns::Columns;
use crate::error::StridesError;
use polars::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Points per stride and joint.
pub const SAMPLES: usize = 100;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Owner {
    Patient,
    Therapist,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Leg {
    Left,
    Right,
}

impl Owner {
    pub fn name(self) -> &'static str {
        match self {
            Owner::Patient => "patient",
            Owner::Therapist => "therapist",
        }
    }
    fn parse(s: &str) -> Option<Owner> {
        [Owner::Patient, Owner::Therapist]
            .into_iter()
            .find(|o| o.name() == s)
    }
}

impl Leg {
    pub fn name(self) -> &'static str {
        match self {
            Leg::Left => "left",
            Leg::Right => "right",
        }
    }
    pub fn mirrored(self) -> Leg {
        match self {
            Leg::Left => Leg::Right,
            Leg::Right => Leg::Left,
        }
    }
    fn parse(s: &str) -> Option<Leg> {
        [Leg::Left, Leg::Right].into_iter().find(|l| l.name() == s)
    }
}

/// One stride of one leg. `leg` is the owner's own leg: the therapist stride paired with a
/// patient's left stride is the therapist's right leg (mirrored coupling).
#[derive(Clone, Debug, PartialEq)]
pub struct Stride {
    pub dyad: u32,
    pub session: u32,
    pub episode: u32,
    pub leg: Leg,
    pub owner: Owner,
    /// Index of the patient stride within its dyad, session, episode and leg.
    pub stride: u32,
    /// Shared by a patient stride and its therapist stride.
    pub pair: u64,
    pub start_s: f64,
    pub duration_s: f64,
    /// Mean stiffness over the stride of the patient's and the therapist's exoskeleton, for
    /// the hip and knee of this pair.
    pub k_p_hip_nm_per_rad: f64,
    pub k_p_knee_nm_per_rad: f64,
    pub k_t_hip_nm_per_rad: f64,
    pub k_t_knee_nm_per_rad: f64,
    pub hip_rad: Vec<f64>,
    pub knee_rad: Vec<f64>,
}

fn list_column(name: &str, rows: impl Iterator<Item = Vec<f64>>) -> Column {
    let series: Vec<Series> = rows.map(|v| Series::new("".into(), v)).collect();
    Series::new(name.into(), series).into_column()
}

/// Writes `strides` to `path` (temporary name, then rename).
pub fn write_strides(path: &Path, strides: &[Stride]) -> Result<(), StridesError> {
    let werr = |e: &dyn std::fmt::Display| StridesError::Write {
        path: path.into(),
        message: e.to_string(),
    };
    let u32s = |f: fn(&Stride) -> u32| strides.iter().map(f).collect::<Vec<u32>>();
    let f64s = |f: fn(&Stride) -> f64| strides.iter().map(f).collect::<Vec<f64>>();
    let cols = vec![
        Column::new("dyad".into(), u32s(|s| s.dyad)),
        Column::new("session".into(), u32s(|s| s.session)),
        Column::new("episode".into(), u32s(|s| s.episode)),
        Column::new(
            "leg".into(),
            strides.iter().map(|s| s.leg.name()).collect::<Vec<_>>(),
        ),
        Column::new(
            "owner".into(),
            strides.iter().map(|s| s.owner.name()).collect::<Vec<_>>(),
        ),
        Column::new("stride".into(), u32s(|s| s.stride)),
        Column::new(
            "pair".into(),
            strides.iter().map(|s| s.pair).collect::<Vec<u64>>(),
        ),
        Column::new("start_s".into(), f64s(|s| s.start_s)),
        Column::new("duration_s".into(), f64s(|s| s.duration_s)),
        Column::new("k_p_hip_nm_per_rad".into(), f64s(|s| s.k_p_hip_nm_per_rad)),
        Column::new("k_p_knee_nm_per_rad".into(), f64s(|s| s.k_p_knee_nm_per_rad)),
        Column::new("k_t_hip_nm_per_rad".into(), f64s(|s| s.k_t_hip_nm_per_rad)),
        Column::new("k_t_knee_nm_per_rad".into(), f64s(|s| s.k_t_knee_nm_per_rad)),
        list_column("hip_rad", strides.iter().map(|s| s.hip_rad.clone())),
        list_column("knee_rad", strides.iter().map(|s| s.knee_rad.clone())),
    ];
    let mut df = DataFrame::new_infer_height(cols).map_err(|e| werr(&e))?;
    let fill = |tmp: &Path| {
        let file = std::fs::File::create(tmp).map_err(|e| werr(&e))?;
        ParquetWriter::new(file)
            .with_compression(ParquetCompression::Zstd(None))
            .finish(&mut df)
            .map(|_| ())
            .map_err(|e| werr(&e))
    };
    dyad_files::write_with(path, fill, |e| werr(&e))
}

/// Reads a stride table written by [`write_strides`].
pub fn read_strides(path: &Path) -> Result<Vec<Stride>, StridesError> {
    let c = Columns::read(path, "Parquet stride table", "segment")?;
    let bad = |m: String| c.bad(m);
    let col = |n: &str| c.column(n);
    let (u32s, f64s, strs) = (|n: &str| c.u32s(n), |n: &str| c.f64s(n), |n: &str| c.strs(n));
    let lists = |n: &str| -> Result<Vec<Vec<f64>>, StridesError> {
        let l = col(n)?.list().map_err(|e| bad(format!("{n}: {e}")))?;
        l.amortized_iter()
            .enumerate()
            .map(|(row, s)| {
                let s = s.ok_or_else(|| bad(format!("{n}: row {row} is null")))?;
                let v: Vec<f64> = s
                    .as_ref()
                    .f64()
                    .map_err(|e| bad(format!("{n}: {e}")))?
                    .iter()
                    .map(|v| v.unwrap_or(f64::NAN))
                    .collect();
                if v.len() != SAMPLES {
                    return Err(bad(format!(
                        "{n}: row {row} has {} samples, expected {SAMPLES}",
                        v.len()
                    )));
                }
                Ok(v)
            })
            .collect()
    };
    let pair = c.u64s("pair")?;
    let (dyad, session, episode, stride) =
        (u32s("dyad")?, u32s("session")?, u32s("episode")?, u32s("stride")?);
    let (leg, owner) = (strs("leg")?, strs("owner")?);
    let (start, dur) = (f64s("start_s")?, f64s("duration_s")?);
    let k = [
        f64s("k_p_hip_nm_per_rad")?,
        f64s("k_p_knee_nm_per_rad")?,
        f64s("k_t_hip_nm_per_rad")?,
        f64s("k_t_knee_nm_per_rad")?,
    ];
    let (hip, knee) = (lists("hip_rad")?, lists("knee_rad")?);
    (0..c.df.height())
        .map(|i| {
            Ok(Stride {
                dyad: dyad[i],
                session: session[i],
                episode: episode[i],
                leg: Leg::parse(&leg[i]).ok_or_else(|| bad(format!("leg: row {i} is `{}`", leg[i])))?,
                owner: Owner::parse(&owner[i])
                    .ok_or_else(|| bad(format!("owner: row {i} is `{}`", owner[i])))?,
                stride: stride[i],
                pair: pair[i],
                start_s: start[i],
                duration_s: dur[i],
                k_p_hip_nm_per_rad: k[0][i],
                k_p_knee_nm_per_rad: k[1][i],
                k_t_hip_nm_per_rad: k[2][i],
                k_t_knee_nm_per_rad: k[3][i],
                hip_rad: hip[i].clone(),
                knee_rad: knee[i].clone(),
            })
        })
        .collect()
}
