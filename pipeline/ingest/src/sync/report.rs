//! What `sync_report.json` says about each session, and the gaps it lists.

use super::clock::{ClockMap, StampSource};
use super::SyncOptions;
use serde::Serialize;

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

/// Every gap in either log, on the patient clock in time order, for the report: a reader can
/// see where rows are missing and which exoskeleton stopped logging.
pub fn gaps(patient: &[f64], therapist: &[f64], map: &ClockMap, max_gap_s: f64) -> Vec<Gap> {
    let mut gaps = gaps_of(patient, max_gap_s, |x| x, "patient");
    gaps.extend(gaps_of(therapist, max_gap_s, |x| map.to_a(x), "therapist"));
    gaps.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
    gaps
}

/// Gaps of one log. Durations stay on its own clock (the drift changes them by ppm only);
/// `to_patient` puts the starts on the patient clock so both logs' gaps sort together.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_of_both_logs_in_patient_time_order() {
        let map = ClockMap {
            offset_s: 100.0,
            rate: 1.0,
        };
        let patient = [0.0, 0.01, 0.5, 0.51, 0.52];
        let therapist = [100.0, 100.2, 100.21, 100.9];
        let listed: Vec<(&str, f64, f64)> = gaps(&patient, &therapist, &map, 0.1)
            .iter()
            .map(|g| {
                (
                    g.stream,
                    (g.start_s * 1e6).round() / 1e6,
                    (g.duration_s * 1e6).round() / 1e6,
                )
            })
            .collect();
        assert_eq!(
            listed,
            vec![
                ("therapist", 0.0, 0.2),
                ("patient", 0.01, 0.49),
                ("therapist", 0.21, 0.69)
            ]
        );
    }
}
