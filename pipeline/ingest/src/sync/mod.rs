//! `sync`: per session, patient and therapist on one uniform grid of the patient's clock,
//! greenButton episodes only, mirrored joints side by side.
//!
//! 1. Clock map `t_B = offset + rate·t_A` from the partner time stamps in both logs
//!    ([`clock`]), which handles the constant offset and the drift.
//! 2. Refinement: the residual lag that maximises the cross-correlation of the mirrored-joint
//!    spring signals both exoskeletons logged ([`xcorr`]), searched within ±15 ms.
//! 3. Resampling at `rate_hz` ([`resample`]): linear interpolation for signals, last value for
//!    codes; grid points whose neighbouring samples are more than `max_gap_s` apart in either
//!    log are dropped and reported as gaps.
//! 4. Episodes: runs of greenButton held for at least `min_episode_s` (shorter presses are
//!    button bounce), numbered from 1 per session.

mod clock;
mod resample;
mod stream;
mod xcorr;

pub use clock::{ClockMap, StampSource};
pub use xcorr::LagEstimate;

use crate::error::IngestError;
use crate::ingest::MANIFEST;
use polars::prelude::*;
use rayon::prelude::*;
use resample::{brackets, hold, linear};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use stream::Stream;

pub const REPORT: &str = "sync_report.json";
const JOINTS: [&str; 4] = ["left_hip", "left_knee", "right_hip", "right_knee"];
const MIRROR: [usize; 4] = [2, 3, 0, 1];

#[derive(Clone, Debug, Serialize)]
pub struct SyncOptions {
    pub rate_hz: f64,
    pub max_gap_s: f64,
    pub min_episode_s: f64,
    pub max_refine_lag_s: f64,
}

impl Default for SyncOptions {
    fn default() -> Self {
        SyncOptions {
            rate_hz: 333.0,
            max_gap_s: 0.010,
            min_episode_s: 2.0,
            max_refine_lag_s: 0.015,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Gap {
    pub stream: &'static str,
    /// On the patient clock.
    pub start_s: f64,
    pub duration_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EpisodeSpan {
    pub episode: u32,
    pub start_s: f64,
    pub end_s: f64,
    pub rows: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SessionReport {
    pub dyad: u32,
    pub session: u32,
    pub output: String,
    /// Final clock map (after refinement).
    pub offset_s: f64,
    pub drift_ppm: f64,
    pub stamps: StampSource,
    pub offset_from_stamps_s: Option<f64>,
    /// Residual lag after the stamp alignment, by cross-correlation of the spring signals, s.
    pub residual_lag_s: Option<f64>,
    /// Whether that lag was applied (only when the stamps could not cancel the network delay
    /// or disagree by more than one sample).
    pub residual_lag_applied: bool,
    pub xcorr_peak: Option<f64>,
    pub grid_rows: u64,
    pub rows_kept: u64,
    pub rows_dropped_outside_episodes: u64,
    pub rows_dropped_in_gaps: u64,
    pub episodes: Vec<EpisodeSpan>,
    pub gaps: Vec<Gap>,
}

#[derive(Clone, Debug, Serialize)]
pub struct SyncReport {
    pub generator: &'static str,
    pub options: SyncOptions,
    pub sessions: Vec<SessionReport>,
    /// Sessions that could not be synced and why.
    pub skipped: Vec<String>,
}

fn gaps_of(t: &[f64], max_gap_s: f64, to_patient: impl Fn(f64) -> f64, stream: &'static str) -> Vec<Gap> {
    t.windows(2)
        .filter(|w| w[1] - w[0] > max_gap_s)
        .map(|w| Gap {
            stream,
            start_s: to_patient(w[0]),
            duration_s: w[1] - w[0],
        })
        .collect()
}

/// Time spans where `on` holds for at least `min_s` (shorter presses are button bounce),
/// from the raw samples so that dropped rows do not split an episode.
fn episode_spans(t: &[f64], on: &[f64], min_s: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    for (i, (&ti, &v)) in t.iter().zip(on).enumerate() {
        let held = v > 0.5;
        match (held, start) {
            (true, None) => start = Some(ti),
            (false, Some(s)) => {
                if ti - s >= min_s {
                    out.push((s, t[i - 1]));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        if t[t.len() - 1] - s >= min_s {
            out.push((s, t[t.len() - 1]));
        }
    }
    out
}

struct Session<'a> {
    dyad: u32,
    session: u32,
    patient: &'a Path,
    therapist: &'a Path,
}

fn sync_session(s: &Session, out: &Path, opts: &SyncOptions) -> Result<SessionReport, IngestError> {
    let p = Stream::read(s.patient)?;
    let t = Stream::read(s.therapist)?;
    let (stamp_map, stamps) = clock::from_stamps(
        (p.time(), p.col("partner_time_s")),
        (t.time(), t.col("partner_time_s")),
    );
    let mut map = stamp_map.ok_or_else(|| IngestError::Input {
        path: s.patient.into(),
        message: "neither log has partner time stamps (TimeInteractionSubscription); cannot align the clocks"
            .into(),
    })?;
    let to_a = |m: &ClockMap, tb: f64| (tb - m.offset_s) / m.rate;

    // The grid covers the overlap of both logs, on the patient clock.
    let dt = 1.0 / opts.rate_hz;
    let start = p.time()[0].max(to_a(&map, t.time()[0]));
    let end = p.time()[p.time().len() - 1].min(to_a(&map, t.time()[t.time().len() - 1]));
    let n = (((end - start) / dt).floor() as i64 + 1).max(0) as usize;
    let grid: Vec<f64> = (0..n).map(|i| start + i as f64 * dt).collect();
    let pb = brackets(p.time(), grid.iter().copied(), opts.max_gap_s);
    let spans = episode_spans(p.time(), p.col("green_button"), opts.min_episode_s);
    let mut episode_of = vec![0u32; n];
    for (k, &(a, b)) in spans.iter().enumerate() {
        let first = ((a - start) / dt).ceil().max(0.0) as usize;
        let last = (((b - start) / dt).floor() as i64 + 1).clamp(0, n as i64) as usize;
        episode_of[first.min(n)..last]
            .iter_mut()
            .for_each(|e| *e = k as u32 + 1);
    }

    // Refinement on the spring signals, inside greenButton, every other grid point.
    let spring = |st: &Stream, j: usize, side: &str| -> Vec<f64> {
        let name = JOINTS[j];
        let k = st.col(&format!("stiffness_{name}_nm_per_rad"));
        let d = st.col(&format!("desired_interaction_{name}_nm"));
        let sign = if side == "patient" { 1.0 } else { -1.0 };
        k.iter()
            .zip(d)
            .map(|(&k, &d)| if k.abs() > 1e-9 { sign * d / k } else { f64::NAN })
            .collect()
    };
    let sub: Vec<usize> = (0..n).step_by(2).filter(|&i| episode_of[i] > 0).collect();
    let sub_t: Vec<f64> = sub.iter().map(|&i| grid[i]).collect();
    let sub_pb = brackets(p.time(), sub_t.iter().copied(), opts.max_gap_s);
    let p_sig: Vec<Vec<f64>> = (0..4)
        .map(|j| linear(&spring(&p, j, "patient"), &sub_pb))
        .collect();
    let t_springs: Vec<Vec<f64>> = (0..4).map(|j| spring(&t, MIRROR[j], "therapist")).collect();
    let base = map;
    let t_at = |lag: f64| -> Vec<Vec<f64>> {
        let b = brackets(
            t.time(),
            sub_t.iter().map(|&x| base.to_b(x) + lag),
            opts.max_gap_s,
        );
        t_springs.iter().map(|sig| linear(sig, &b)).collect()
    };
    let lag = if p_sig.iter().all(|v| v.iter().all(|x| x.is_nan())) {
        None
    } else {
        xcorr::best_lag(&p_sig, &t_at, opts.max_refine_lag_s, 0.0005)
    };
    // The spring signals carry the network delay of each side (up to ~2 ms of bias), the
    // two-way stamps cancel it: the lag is applied only where the stamps cannot be trusted
    // (one direction only, or off by more than one sample).
    let one_sample = 1.0 / opts.rate_hz;
    let applied = lag.filter(|l| {
        l.peak_correlation > 0.5
            && l.lag_s.abs() < opts.max_refine_lag_s
            && (stamps != StampSource::BothDirections || l.lag_s.abs() > one_sample)
    });
    if let Some(l) = applied {
        map.offset_s += l.lag_s;
    }

    let tb = brackets(t.time(), grid.iter().map(|&x| map.to_b(x)), opts.max_gap_s);
    let in_gap: Vec<bool> = pb
        .iter()
        .zip(&tb)
        .map(|(a, b)| a.is_none() || b.is_none())
        .collect();
    let keep: Vec<usize> = (0..n).filter(|&i| episode_of[i] > 0 && !in_gap[i]).collect();
    let outside = (0..n).filter(|&i| episode_of[i] == 0).count() as u64;
    let gaps_dropped = (0..n).filter(|&i| episode_of[i] > 0 && in_gap[i]).count() as u64;

    let pick = |v: Vec<f64>| -> Vec<f64> { keep.iter().map(|&i| v[i]).collect() };
    let mut cols: Vec<Column> = vec![
        Column::new("time_s".into(), pick(grid.clone())),
        Column::new(
            "therapist_time_s".into(),
            keep.iter().map(|&i| map.to_b(grid[i])).collect::<Vec<f64>>(),
        ),
        Column::new(
            "episode".into(),
            keep.iter().map(|&i| episode_of[i]).collect::<Vec<u32>>(),
        ),
    ];
    let mut units: BTreeMap<String, &str> = BTreeMap::new();
    let mut code_units: Vec<String> = Vec::new();
    let mut add = |cols: &mut Vec<Column>, name: String, unit: &'static str, v: Vec<f64>| {
        units.insert(name.clone(), unit);
        cols.push(Column::new(name.into(), pick(v)));
    };
    for j in 0..4 {
        let (pj, tj) = (JOINTS[j], JOINTS[MIRROR[j]]);
        add(
            &mut cols,
            format!("patient_{pj}_rad"),
            "rad",
            linear(p.col(&format!("position_{pj}_rad")), &pb),
        );
        add(
            &mut cols,
            format!("therapist_{tj}_rad"),
            "rad",
            linear(t.col(&format!("position_{tj}_rad")), &tb),
        );
    }
    for j in 0..4 {
        let (pj, tj) = (JOINTS[j], JOINTS[MIRROR[j]]);
        add(
            &mut cols,
            format!("patient_{pj}_rad_s"),
            "rad/s",
            linear(p.col(&format!("velocity_{pj}_rad_s")), &pb),
        );
        add(
            &mut cols,
            format!("therapist_{tj}_rad_s"),
            "rad/s",
            linear(t.col(&format!("velocity_{tj}_rad_s")), &tb),
        );
    }
    for j in 0..4 {
        let (pj, tj) = (JOINTS[j], JOINTS[MIRROR[j]]);
        let ks = format!("stiffness_{pj}_nm_per_rad");
        add(
            &mut cols,
            format!("patient_{ks}"),
            "Nm/rad",
            hold(p.col(&ks), &pb),
        );
        let kt = format!("stiffness_{tj}_nm_per_rad");
        add(
            &mut cols,
            format!("therapist_{kt}"),
            "Nm/rad",
            hold(t.col(&kt), &tb),
        );
    }
    for (who, st, b) in [("patient", &p, &pb), ("therapist", &t, &tb)] {
        for side in ["left", "right"] {
            let v = hold(st.col(&format!("foot_state_{side}")), b);
            let name = format!("{who}_foot_state_{side}");
            code_units.push(name.clone());
            cols.push(Column::new(
                name.into(),
                keep.iter().map(|&i| v[i] as u8).collect::<Vec<u8>>(),
            ));
        }
        add(
            &mut cols,
            format!("{who}_stance_interpolation_factor"),
            "1",
            linear(st.col("stance_interpolation_factor"), b),
        );
        add(
            &mut cols,
            format!("{who}_backpack_angle_rad"),
            "rad",
            linear(st.col("backpack_angle_rad"), b),
        );
    }
    for name in code_units {
        units.insert(name, "0 swing, 1 heel, 2 flat, 3 toe");
    }
    units.insert("time_s".into(), "s (patient clock)");
    units.insert("therapist_time_s".into(), "s (therapist clock)");
    units.insert("episode".into(), "greenButton episode, from 1");

    let output = format!("dyad{}_session{}.parquet", s.dyad, s.session);
    let mut df = DataFrame::new_infer_height(cols).map_err(|e| IngestError::Write {
        path: out.join(&output),
        message: e.to_string(),
    })?;
    let meta = vec![
        ("dyad".to_string(), s.dyad.to_string()),
        ("session".to_string(), s.session.to_string()),
        (
            "units".to_string(),
            serde_json::to_string(&units).expect("units serialise"),
        ),
        ("offset_s".to_string(), format!("{:.9}", map.offset_s)),
        ("drift_ppm".to_string(), format!("{:.3}", map.drift_ppm())),
        (
            "mirroring".to_string(),
            "patient left hip with therapist right hip, etc. (therapist left leg <-> patient right leg)"
                .to_string(),
        ),
    ];
    let tmp = out.join(format!(".partial-{output}"));
    let werr = |e: &dyn std::fmt::Display| IngestError::Write {
        path: out.join(&output),
        message: e.to_string(),
    };
    let file = std::fs::File::create(&tmp).map_err(|e| werr(&e))?;
    let written = ParquetWriter::new(file)
        .with_compression(ParquetCompression::Zstd(None))
        .with_key_value_metadata(Some(KeyValueMetadata::from_static(meta)))
        .finish(&mut df);
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(werr(&e));
    }
    std::fs::rename(&tmp, out.join(&output)).map_err(|e| werr(&e))?;

    let mut gaps = gaps_of(p.time(), opts.max_gap_s, |x| x, "patient");
    gaps.extend(gaps_of(t.time(), opts.max_gap_s, |x| to_a(&map, x), "therapist"));
    gaps.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    let episodes = spans
        .iter()
        .enumerate()
        .map(|(k, &(a, b))| EpisodeSpan {
            episode: k as u32 + 1,
            start_s: a,
            end_s: b,
            rows: keep.iter().filter(|&&i| episode_of[i] == k as u32 + 1).count() as u64,
        })
        .collect();
    Ok(SessionReport {
        dyad: s.dyad,
        session: s.session,
        output,
        offset_s: map.offset_s,
        drift_ppm: map.drift_ppm(),
        stamps,
        offset_from_stamps_s: stamp_map.map(|m| m.offset_s),
        residual_lag_s: lag.map(|l| l.lag_s),
        residual_lag_applied: applied.is_some(),
        xcorr_peak: lag.map(|l| l.peak_correlation),
        grid_rows: n as u64,
        rows_kept: keep.len() as u64,
        rows_dropped_outside_episodes: outside,
        rows_dropped_in_gaps: gaps_dropped,
        episodes,
        gaps,
    })
}

/// Syncs every session of an ingest output (`data`, with its manifest.json) into `out`.
pub fn sync(
    data: &Path,
    out: &Path,
    opts: &SyncOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SyncReport, IngestError> {
    let text = std::fs::read_to_string(data.join(MANIFEST)).map_err(|e| IngestError::Input {
        path: data.join(MANIFEST),
        message: format!("{e}; is this an output folder of `dyad ingest RAW_DIR --out DIR`?"),
    })?;
    let manifest: serde_json::Value = serde_json::from_str(&text).map_err(|e| IngestError::Input {
        path: data.join(MANIFEST),
        message: format!("not a dyad ingest manifest: {e}"),
    })?;
    let mut pairs: BTreeMap<(u32, u32), [Option<PathBuf>; 2]> = BTreeMap::new();
    for s in manifest["streams"].as_array().into_iter().flatten() {
        let key = (
            s["dyad"].as_u64().unwrap_or(0) as u32,
            s["session"].as_u64().unwrap_or(0) as u32,
        );
        let slot = if s["role"] == "patient" { 0 } else { 1 };
        pairs.entry(key).or_default()[slot] = s["output"].as_str().map(|o| data.join(o));
    }
    std::fs::create_dir_all(out).map_err(|e| IngestError::Write {
        path: out.into(),
        message: e.to_string(),
    })?;
    let mut skipped = Vec::new();
    let mut jobs = Vec::new();
    for ((dyad, session), [p, t]) in &pairs {
        match (p, t) {
            (Some(p), Some(t)) => jobs.push(Session {
                dyad: *dyad,
                session: *session,
                patient: p,
                therapist: t,
            }),
            _ => skipped.push(format!(
                "dyad {dyad} session {session}: only one of patient/therapist was ingested"
            )),
        }
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let sessions = jobs
        .par_iter()
        .map(|job| {
            let r = sync_session(job, out, opts);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1,
                jobs.len(),
            );
            r
        })
        .collect::<Result<Vec<SessionReport>, IngestError>>()?;
    let report = SyncReport {
        generator: "dyad-sync",
        options: opts.clone(),
        sessions,
        skipped,
    };
    let text = serde_json::to_vec_pretty(&report).expect("report serialises");
    std::fs::write(out.join(REPORT), text).map_err(|e| IngestError::Write {
        path: out.join(REPORT),
        message: e.to_string(),
    })?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_presses_are_not_episodes() {
        let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.01).collect();
        let mut on = vec![0.0; 1000];
        on[50..60].iter_mut().for_each(|v| *v = 1.0);
        on[100..700].iter_mut().for_each(|v| *v = 1.0);
        assert_eq!(episode_spans(&t, &on, 2.0), vec![(1.0, 6.99)]);
    }
}
