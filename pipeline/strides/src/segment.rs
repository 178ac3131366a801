//! The segment stage: synced dyad tables → the stride table. Heel strikes of each patient leg
//! come from the foot plate (or, for recordings without foot sensors, from kinematics); each
//! patient stride is paired with the therapist's mirrored leg over the same interval.

use crate::columns::Columns;
use crate::contact::{contact_from_states, heel_strikes};
use crate::error::StridesError;
use crate::kinematic::heel_strikes_from_kinematics;
use crate::table::{write_strides, Leg, Owner, Stride, SAMPLES};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

pub const STRIDES_FILE: &str = "strides.parquet";
pub const SEGMENT_REPORT_FILE: &str = "segment_report.json";

pub use dyad_params::segment::{SegmentParams, StrikeSource};

/// Segment parameters that passed [`SegmentParams::validate`] (the ranges `dyad queue` checks too).
pub type ValidSegmentParams = dyad_params::Valid<SegmentParams>;

/// Heel strikes of one patient leg in one session, and what became of them.
#[derive(Clone, Debug, Serialize)]
pub struct LegReport {
    pub dyad: u32,
    pub session: u32,
    pub leg: Leg,
    pub source: StrikeSource,
    /// Patient heel strikes (patient clock, episodes only).
    pub heel_strikes_s: Vec<f64>,
    pub strides: usize,
    /// Intervals between strikes that are not strides: across a gap of the synced grid, or
    /// outside min..max stride duration.
    pub rejected_gap: usize,
    pub rejected_duration: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct SegmentReport {
    pub params: SegmentParams,
    pub legs: Vec<LegReport>,
    pub pairs: usize,
}

/// The synced tables of a folder, by dyad and session.
fn synced_files(dir: &Path) -> Result<Vec<(u32, u32, PathBuf)>, StridesError> {
    let entries = std::fs::read_dir(dir).map_err(|source| StridesError::Read {
        path: dir.into(),
        source,
    })?;
    let mut out = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("dyad").and_then(|r| r.strip_suffix(".parquet")) else {
            continue;
        };
        if let Some((d, s)) = rest.split_once("_session") {
            if let (Ok(d), Ok(s)) = (d.parse(), s.parse()) {
                out.push((d, s, e.path()));
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(StridesError::Input {
            path: dir.into(),
            message: "no synced table (dyad{N}_session{S}.parquet): run the sync stage first".into(),
        });
    }
    Ok(out)
}

struct Session {
    time: Vec<f64>,
    episode: Vec<u32>,
    cols: std::collections::BTreeMap<String, Vec<f64>>,
    foot: [Vec<u8>; 2],
}

fn read_session(path: &Path) -> Result<Session, StridesError> {
    let c = Columns::read(path, "synced table", "sync")?;
    let f64s = |n: &str| c.f64s(n);
    let mut cols = std::collections::BTreeMap::new();
    for leg in ["left", "right"] {
        let mirror = if leg == "left" { "right" } else { "left" };
        for joint in ["hip", "knee"] {
            for name in [
                format!("patient_{leg}_{joint}_rad"),
                format!("therapist_{mirror}_{joint}_rad"),
                format!("patient_stiffness_{leg}_{joint}_nm_per_rad"),
                format!("therapist_stiffness_{mirror}_{joint}_nm_per_rad"),
            ] {
                let v = f64s(&name)?;
                cols.insert(name, v);
            }
        }
    }
    let foot = |n: &str| c.u8s(n);
    Ok(Session {
        time: f64s("time_s")?,
        episode: c.u32s("episode")?,
        cols,
        foot: [
            foot("patient_foot_state_left")?,
            foot("patient_foot_state_right")?,
        ],
    })
}

/// Value of `x` (sampled at `t`, increasing) at time `at`, linear between samples, searching
/// from `*cursor` forward.
fn interp(t: &[f64], x: &[f64], at: f64, cursor: &mut usize) -> f64 {
    while *cursor + 1 < t.len() && t[*cursor + 1] <= at {
        *cursor += 1;
    }
    let i = *cursor;
    if i + 1 >= t.len() {
        return x[i];
    }
    let w = ((at - t[i]) / (t[i + 1] - t[i])).clamp(0.0, 1.0);
    x[i] + w * (x[i + 1] - x[i])
}

fn resample(t: &[f64], x: &[f64], start: f64, duration: f64) -> Vec<f64> {
    let mut cursor = 0;
    (0..SAMPLES)
        .map(|k| interp(t, x, start + duration * k as f64 / SAMPLES as f64, &mut cursor))
        .collect()
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// Strides of one session; `pair` is filled in later.
fn segment_session(
    dyad: u32,
    session: u32,
    path: &Path,
    p: &SegmentParams,
) -> Result<(Vec<Stride>, Vec<LegReport>), StridesError> {
    let s = read_session(path)?;
    let mut dts: Vec<f64> = s
        .time
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if dts.is_empty() {
        return Ok((vec![], vec![]));
    }
    dts.sort_by(f64::total_cmp);
    let dt = dts[dts.len() / 2];
    let rate_hz = 1.0 / dt;
    let samples = |secs: f64| (secs * rate_hz).round() as usize;
    // Episodes are contiguous row ranges.
    let mut episodes: Vec<(u32, usize, usize)> = Vec::new();
    for (i, &e) in s.episode.iter().enumerate() {
        match episodes.last_mut() {
            Some((f, _, end)) if *f == e => *end = i + 1,
            _ => episodes.push((e, i, i + 1)),
        }
    }
    let mut strides = Vec::new();
    let mut reports = Vec::new();
    for (li, leg) in [Leg::Left, Leg::Right].into_iter().enumerate() {
        let (pl, tl) = (leg.name(), leg.mirrored().name());
        let c = |n: String| &s.cols[&n];
        let foot = &s.foot[li];
        let has_sensor = foot.iter().any(|&v| v != foot[0]);
        let source = match p.heel_strikes {
            StrikeSource::Auto if has_sensor => StrikeSource::FootSensor,
            StrikeSource::Auto => StrikeSource::Kinematics,
            other => other,
        };
        let mut report = LegReport {
            dyad,
            session,
            leg,
            source,
            heel_strikes_s: vec![],
            strides: 0,
            rejected_gap: 0,
            rejected_duration: 0,
        };
        let hip_p = c(format!("patient_{pl}_hip_rad"));
        let knee_p = c(format!("patient_{pl}_knee_rad"));
        for &(episode, a, b) in &episodes {
            let t = &s.time[a..b];
            let strikes: Vec<usize> = match source {
                StrikeSource::Kinematics => {
                    heel_strikes_from_kinematics(&hip_p[a..b], &knee_p[a..b], rate_hz, p.min_stride_s)
                }
                _ => heel_strikes(
                    &contact_from_states(&foot[a..b]),
                    samples(p.min_contact_s),
                    samples(p.min_swing_s),
                ),
            };
            report.heel_strikes_s.extend(strikes.iter().map(|&i| t[i]));
            let mut index = 0u32;
            for w in strikes.windows(2) {
                let (i, j) = (w[0], w[1]);
                let duration = t[j] - t[i];
                if t[i..=j].windows(2).any(|w| w[1] - w[0] > 1.5 * dt) {
                    report.rejected_gap += 1;
                    continue;
                }
                if !(p.min_stride_s..=p.max_stride_s).contains(&duration) {
                    report.rejected_duration += 1;
                    continue;
                }
                let k = |who: &str, side: &str, joint: &str| {
                    mean(&c(format!("{who}_stiffness_{side}_{joint}_nm_per_rad"))[a + i..a + j])
                };
                let (kph, kpk, kth, ktk) = (
                    k("patient", pl, "hip"),
                    k("patient", pl, "knee"),
                    k("therapist", tl, "hip"),
                    k("therapist", tl, "knee"),
                );
                for (owner, side) in [(Owner::Patient, pl), (Owner::Therapist, tl)] {
                    let who = owner.name();
                    let hip = &c(format!("{who}_{side}_hip_rad"))[a..b];
                    let knee = &c(format!("{who}_{side}_knee_rad"))[a..b];
                    strides.push(Stride {
                        dyad,
                        session,
                        episode,
                        leg: if owner == Owner::Patient {
                            leg
                        } else {
                            leg.mirrored()
                        },
                        owner,
                        stride: index,
                        pair: 0,
                        start_s: t[i],
                        duration_s: duration,
                        k_p_hip_nm_per_rad: kph,
                        k_p_knee_nm_per_rad: kpk,
                        k_t_hip_nm_per_rad: kth,
                        k_t_knee_nm_per_rad: ktk,
                        hip_rad: resample(t, hip, t[i], duration),
                        knee_rad: resample(t, knee, t[i], duration),
                    });
                }
                index += 1;
                report.strides += 1;
            }
        }
        reports.push(report);
    }
    Ok((strides, reports))
}

/// Segments every synced table of `synced` into `out/strides.parquet` and
/// `out/segment_report.json`.
pub fn segment(
    synced: &Path,
    out: &Path,
    params: &ValidSegmentParams,
) -> Result<SegmentReport, StridesError> {
    let files = synced_files(synced)?;
    std::fs::create_dir_all(out).map_err(|e| StridesError::Write {
        path: out.into(),
        message: e.to_string(),
    })?;
    let per_session: Vec<(Vec<Stride>, Vec<LegReport>)> = files
        .par_iter()
        .map(|(d, s, path)| segment_session(*d, *s, path, params.get()))
        .collect::<Result<_, _>>()?;
    let mut strides = Vec::new();
    let mut legs = Vec::new();
    for (s, l) in per_session {
        strides.extend(s);
        legs.extend(l);
    }
    // Pairs numbered from 0 in (dyad, session, episode, patient leg, stride) order.
    let patients = strides.iter().filter(|s| s.owner == Owner::Patient).count();
    let mut keys: Vec<(u32, u32, u32, Leg, u32)> = strides
        .iter()
        .filter(|s| s.owner == Owner::Patient)
        .map(|s| (s.dyad, s.session, s.episode, s.leg, s.stride))
        .collect();
    keys.sort();
    for s in &mut strides {
        let key = (s.dyad, s.session, s.episode, patient_leg(s), s.stride);
        s.pair = keys
            .binary_search(&key)
            .expect("every stride has a patient stride") as u64;
    }
    strides.sort_by_key(|s| (s.pair, s.owner));
    write_strides(&out.join(STRIDES_FILE), &strides)?;
    let report = SegmentReport {
        params: params.get().clone(),
        legs,
        pairs: patients,
    };
    crate::report::write_report(&out.join(SEGMENT_REPORT_FILE), &report)?;
    Ok(report)
}

/// The patient leg a stride belongs to (the therapist's own leg is mirrored).
pub fn patient_leg(s: &Stride) -> Leg {
    match s.owner {
        Owner::Patient => s.leg,
        Owner::Therapist => s.leg.mirrored(),
    }
}
