//! The ingest and sync stages as the runner starts them: what each writes, and the metrics it
//! reports per stream or session.

use crate::sync::{sync, SyncOptions, SyncReport};
use crate::{ingest, IngestError, IngestOptions, Manifest};
use dyad_params::{sync::SyncParams, Valid};
use dyad_stage::{Folders, Metric, Shared, Sink};

/// The `raw` input's logs as Parquet streams (files are read on several threads).
pub fn ingest_stage(
    opts: &IngestOptions,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<Manifest, IngestError> {
    let m = {
        let shared = Shared::new(&mut *sink);
        ingest(io.input("raw")?, &io.output, opts, &|p| {
            shared.progress(p.done, p.total, "files")
        })?
    };
    for s in &m.streams {
        let rows = Metric::new("rows_kept", s.stats.rows_kept as f64);
        sink.metric(
            rows.label("dyad", s.dyad)
                .label("session", s.session)
                .label("role", s.role),
        );
    }
    sink.metric(Metric::new("failed_files", m.failures.len() as f64));
    Ok(m)
}

/// The `data` input's patient and therapist streams aligned on one grid; a run where no
/// session syncs is an error naming why each was skipped.
pub fn sync_stage(
    params: &Valid<SyncParams>,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<SyncReport, IngestError> {
    let table = params.get();
    let opts = SyncOptions {
        rate_hz: table.rate_hz,
        max_gap_s: table.max_gap_ms / 1000.0,
        min_episode_s: table.min_episode_s,
        ..Default::default()
    };
    let data = io.input("data")?;
    let r = {
        let shared = Shared::new(&mut *sink);
        sync(data, &io.output, &opts, &|done, total| {
            shared.progress(done, total, "sessions")
        })?
    };
    if r.sessions.is_empty() {
        return Err(IngestError::NoSession {
            data: data.into(),
            reasons: r.skipped.join("; "),
        });
    }
    for s in &r.sessions {
        let m = |k: &str, v: f64| {
            Metric::new(k, v)
                .label("dyad", s.dyad)
                .label("session", s.session)
        };
        sink.metric(m("clock_offset_s", s.offset_s));
        sink.metric(m("clock_drift_ppm", s.drift_ppm));
        sink.metric(m("rows_kept", s.rows_kept as f64));
        sink.metric(m("episodes", s.episodes.len() as f64));
    }
    Ok(r)
}
