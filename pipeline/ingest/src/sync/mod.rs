//! `sync`: per session, patient and therapist on one uniform grid of the patient's clock,
//! greenButton episodes only, mirrored joints side by side. [`sync_session`] runs the steps:
//!
//! 1. Clock map `t_B = offset + rate·t_A` from the partner time stamps in both logs
//!    ([`clock`]), which handles the constant offset and the drift.
//! 2. Grid at `rate_hz` over the overlap of both logs, on the patient clock ([`grid`]).
//! 3. Episodes: runs of greenButton held for at least `min_episode_s` (shorter presses are
//!    button bounce), numbered from 1 per session ([`episodes`]).
//! 4. Residual lag that maximises the cross-correlation of the mirrored-joint spring signals
//!    both exoskeletons logged, searched within ±15 ms ([`lag`], [`xcorr`]).
//! 5. Resampling ([`resample`]): linear interpolation for signals, last value for codes; grid
//!    points whose neighbouring samples are more than `max_gap_s` apart in either log are
//!    dropped and reported as gaps ([`grid::Rows`], [`report`]).
//! 6. The table ([`columns`]) and its Parquet file ([`write`]).

mod clock;
mod columns;
mod episodes;
mod grid;
mod lag;
mod report;
mod resample;
mod stream;
mod write;
mod xcorr;

pub use clock::{ClockMap, StampSource};
pub use report::{EpisodeSpan, Gap, SessionReport, SyncReport};
pub use xcorr::LagEstimate;

use crate::atomic;
use crate::error::IngestError;
use crate::ingest::MANIFEST;
use crate::out_dir::{OutDir, Owner};
use columns::Side;
use grid::{Grid, Rows};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use stream::Stream;

pub const REPORT: &str = "sync_report.json";
pub const GENERATOR: &str = "dyad-sync";
const OWNER: Owner = Owner {
    report: REPORT,
    generator: GENERATOR,
    stage: "sync",
};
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

struct Session<'a> {
    dyad: u32,
    session: u32,
    patient: &'a Path,
    therapist: &'a Path,
}

/// One session through the steps: clock map, grid, episodes, residual lag, rows, table, file.
fn sync_session(s: &Session, out: &Path, opts: &SyncOptions) -> Result<SessionReport, IngestError> {
    let p = Stream::read(s.patient)?;
    let t = Stream::read(s.therapist)?;
    let (stamp_map, stamps) = clock::from_streams(&p, &t, s.patient)?;
    let grid = Grid::overlap(p.time(), t.time(), &stamp_map, opts.rate_hz);
    let spans = episodes::spans(p.time(), p.col("green_button"), opts.min_episode_s);
    let episode_of = episodes::label(&grid, &spans);
    let lag = lag::residual(&p, &t, &grid, &episode_of, &stamp_map, opts);
    let applied = lag::trusted(lag, stamps, grid.dt, opts.max_refine_lag_s);
    let map = lag::corrected(stamp_map, applied);

    let pb = grid.brackets(p.time(), |x| x, opts.max_gap_s);
    let tb = grid.brackets(t.time(), |x| map.to_b(x), opts.max_gap_s);
    let rows = Rows::select(&episode_of, &pb, &tb);
    let table = columns::table(
        Side { stream: &p, at: &pb },
        Side { stream: &t, at: &tb },
        &grid,
        &map,
        &episode_of,
        &rows.keep,
    );
    let output = write::file_name(s.dyad, s.session);
    let meta = write::metadata(s.dyad, s.session, &table.units, &map);
    write::parquet(out, &output, table.columns, meta)?;

    Ok(SessionReport {
        dyad: s.dyad,
        session: s.session,
        output,
        offset_s: map.offset_s,
        drift_ppm: map.drift_ppm(),
        stamps,
        offset_from_stamps_s: Some(stamp_map.offset_s),
        residual_lag_s: lag.map(|l| l.lag_s),
        residual_lag_applied: applied.is_some(),
        xcorr_peak: lag.map(|l| l.peak_correlation),
        grid_rows: grid.times.len() as u64,
        rows_kept: rows.keep.len() as u64,
        rows_dropped_outside_episodes: rows.outside_episodes,
        rows_dropped_in_gaps: rows.in_gaps,
        episodes: episodes::report(&spans, &episode_of, &rows),
        gaps: report::gaps(p.time(), t.time(), &map, opts.max_gap_s),
    })
}

/// Syncs every session of an ingest output (`data`, with its manifest.json) into `out`: new,
/// empty or an earlier sync, which is replaced only once every session is written (a failed
/// sync leaves it as it was).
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
    let dir = OutDir::begin(out, &OWNER)?;
    let building = dir.path();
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
            let r = sync_session(job, building, opts);
            progress(
                done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1,
                jobs.len(),
            );
            r
        })
        .collect::<Result<Vec<SessionReport>, IngestError>>()?;
    let report = SyncReport {
        generator: GENERATOR,
        options: opts.clone(),
        sessions,
        skipped,
    };
    let text = serde_json::to_vec_pretty(&report).expect("report serialises");
    atomic::write(&building.join(REPORT), &text)?;
    dir.commit()?;
    Ok(report)
}
