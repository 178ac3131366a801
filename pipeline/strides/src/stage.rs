//! The segment and outliers stages as the runner starts them: what each writes, and the
//! metrics it reports per leg and dyad.

use crate::{
    abnormal_recall, read_strides, remove_outliers, segment, KnownAbnormal, Leg, StridesError,
    ValidOutlierParams, ValidSegmentParams, STRIDES_FILE,
};
use dyad_stage::{Folders, Metric, Sink};
use std::path::Path;

/// How far (s) a detected stride's start may be from the simulator's abnormal stride start.
const RECALL_TOLERANCE_S: f64 = 0.02;

/// Heel strikes and paired strides of the `synced` input; no stride at all is an error.
pub fn segment_stage(
    params: &ValidSegmentParams,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<(), StridesError> {
    let r = segment(io.input("synced")?, &io.output, params)?;
    for l in &r.legs {
        let m = |k: &str, v: usize| {
            Metric::new(k, v as f64)
                .label("dyad", l.dyad)
                .label("session", l.session)
                .label("leg", l.leg.name())
        };
        sink.metric(m("heel_strikes", l.heel_strikes_s.len()));
        sink.metric(m("strides", l.strides));
        sink.metric(m("rejected_gap", l.rejected_gap));
        sink.metric(m("rejected_duration", l.rejected_duration));
    }
    sink.metric(Metric::new("pairs", r.pairs as f64));
    if r.pairs == 0 {
        return Err(StridesError::NoStride);
    }
    Ok(())
}

/// The kept strides of the `strides` input; with `truth` (simulated data), how many of the
/// simulator's abnormal strides were removed.
pub fn outliers_stage(
    params: &ValidOutlierParams,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<(), StridesError> {
    let strides_dir = io.input("strides")?;
    let r = remove_outliers(strides_dir, &io.output, params)?;
    for g in &r.groups {
        let m = |k: &str, v: usize| {
            Metric::new(k, v as f64)
                .label("dyad", g.dyad)
                .label("leg", g.leg.name())
        };
        sink.metric(m("pairs_kept", g.kept));
        sink.metric(m("pairs_removed", g.removed));
    }
    if let Some(truth) = io.optional("truth") {
        let known = known_abnormal(&truth.join(dyad_sim::TRUTH_FILE))?;
        let segmented = read_strides(&strides_dir.join(STRIDES_FILE))?;
        let (found, removed) = abnormal_recall(&segmented, &r, &known, RECALL_TOLERANCE_S);
        sink.metric(Metric::new("abnormal_strides_found", found as f64));
        sink.metric(Metric::new("abnormal_strides_removed", removed as f64));
        if found > 0 {
            sink.metric(Metric::new("abnormal_recall", removed as f64 / found as f64));
        }
    }
    Ok(())
}

/// The simulator's abnormal strides from `truth.json`.
fn known_abnormal(path: &Path) -> Result<Vec<KnownAbnormal>, StridesError> {
    let text = std::fs::read(path).map_err(|source| StridesError::Read {
        path: path.into(),
        source,
    })?;
    let truth: serde_json::Value = serde_json::from_slice(&text).map_err(|e| StridesError::Input {
        path: path.into(),
        message: format!("not JSON: {e}"),
    })?;
    let mut out = Vec::new();
    for d in truth["dyads"].as_array().into_iter().flatten() {
        for s in d["sessions"].as_array().into_iter().flatten() {
            for a in s["abnormal_strides"].as_array().into_iter().flatten() {
                out.push(KnownAbnormal {
                    dyad: d["dyad"].as_u64().unwrap_or(0) as u32,
                    session: s["session"].as_u64().unwrap_or(0) as u32,
                    leg: if a["leg"] == "left" { Leg::Left } else { Leg::Right },
                    start_s: a["start_s"].as_f64().unwrap_or(f64::NAN),
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abnormal_strides_are_read_per_dyad_session_and_leg() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("truth.json");
        let truth = serde_json::json!({"dyads": [{"dyad": 4, "sessions": [{"session": 2, "abnormal_strides": [
            {"leg": "left", "start_s": 1.5}, {"leg": "right", "start_s": 9.0}]}]}]});
        std::fs::write(&path, truth.to_string()).unwrap();
        let known = known_abnormal(&path).unwrap();
        assert_eq!(known.len(), 2);
        assert_eq!((known[0].dyad, known[0].session, known[0].leg), (4, 2, Leg::Left));
        assert_eq!((known[1].leg, known[1].start_s), (Leg::Right, 9.0));
        let missing = known_abnormal(&dir.path().join("none.json")).unwrap_err();
        assert!(missing.to_string().contains("none.json"), "{missing}");
    }
}
