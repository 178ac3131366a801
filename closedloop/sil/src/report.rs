//! What the software-in-the-loop trial measured, beside the in-process trials.

use crate::Timing;
use dyad_sim::physics::Grid;
use dyad_sim::trial::TrialMetrics;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A latency's distribution, ms.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub n: usize,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
}

impl Spread {
    /// Of `seconds` (finite values only).
    pub fn of(seconds: impl IntoIterator<Item = f64>) -> Spread {
        let mut v: Vec<f64> = seconds
            .into_iter()
            .filter(|s| s.is_finite())
            .map(|s| s * 1e3)
            .collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 - 1.0) * q).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        Spread {
            n: v.len(),
            median_ms: at(0.5),
            p95_ms: at(0.95),
            max_ms: v.last().copied().unwrap_or(0.0),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SilReport {
    pub patient: String,
    pub session: u32,
    pub seed: u64,
    pub seconds: f64,
    /// The exoskeleton actuators' bandwidth (0: ideal), and the in-process latency model's
    /// compute latency.
    pub actuator_bandwidth_hz: f64,
    pub compute_latency_ms: f64,
    /// The node's flags, as passed to `dyad-node` and to the in-process engine.
    pub node_args: Vec<String>,
    pub samples_sent: usize,
    pub samples_answered: usize,
    /// Samples after the window first filled whose own answer never came back: the node had
    /// a newer one waiting and answered that (or the trial ended first).
    pub unanswered: usize,
    /// Sample taken → its answer read by the simulator, on the trial's clock (what the
    /// patient's spring waited for: the grid's next two points, which sampling needs, DDS both
    /// ways and the node, and the next grid step).
    pub loop_latency: Spread,
    /// Sample published → its answer taken off DDS, on the wall clock (DDS both ways and the
    /// node's computation).
    pub transport: Spread,
    /// Sample taken → reaching the engine in the in-process trial of the stage's latency model
    /// (the session's network plus the compute latency, at the earliest the grid's next two
    /// points), on the trial's clock.
    pub modelled_latency: Spread,
    pub late_steps: u64,
    pub max_behind_ms: f64,
    pub publish_errors: u64,
    /// The node's last status (its counters).
    pub node_status: BTreeMap<String, String>,
    /// The in-process engine's counters in the replay.
    pub replay_events: BTreeMap<String, u64>,
    /// Against the human therapist's trial of the same session: the DDS trial; its replay in
    /// process (the node's engine fed each sample when its answer was read, answering what the
    /// node answered); the engine fed every sample the median transport latency after it was
    /// published; and the in-process trial of the closedloop stage's latency model.
    pub sil: TrialMetrics,
    pub replay: TrialMetrics,
    pub at_median_latency: TrialMetrics,
    pub in_process: TrialMetrics,
    /// RMS over the trial and the four joints of the difference between the patient's
    /// trajectories in the DDS trial and in each in-process one, deg.
    pub sil_vs_replay_deg: f64,
    pub sil_vs_median_latency_deg: f64,
    pub sil_vs_in_process_deg: f64,
    /// Until when the DDS trial and its replay rendered the very same anchors, s of the trial.
    pub same_anchor_until_s: f64,
    /// The first error writing the MCAP, if any (the trial went on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record_error: Option<String>,
}

/// RMS over the common grid steps and the four joints of `a − b`, patient positions, deg.
pub fn patient_rms_deg(a: &Grid, b: &Grid) -> f64 {
    let (mut sq, mut n) = (0.0, 0usize);
    for (x, y) in a.points.iter().zip(&b.points) {
        for p in 0..4 {
            sq += (x.patient[p].v - y.patient[p].v).to_degrees().powi(2);
            n += 1;
        }
    }
    (sq / n.max(1) as f64).sqrt()
}

impl SilReport {
    /// The latencies of `timing`.
    pub(crate) fn latencies(timing: &Timing) -> (Spread, Spread, usize) {
        let mut loop_s = Vec::new();
        let mut transport_s = Vec::new();
        let first = timing.first_answered();
        let mut unanswered = 0;
        for (i, (us, taken_s, sent_s)) in timing.sent.iter().enumerate() {
            // A duplicate (the exoskeleton sent the sample twice) has no answer of its own.
            if i > 0 && timing.sent[i - 1].0 == *us {
                continue;
            }
            match timing.answered.get(us) {
                Some((tau, at)) => {
                    loop_s.push(tau - taken_s);
                    transport_s.push(at - sent_s);
                }
                None => unanswered += first.is_some_and(|f| i > f) as usize,
            }
        }
        (Spread::of(loop_s), Spread::of(transport_s), unanswered)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spread_reads_its_quantiles() {
        let s = Spread::of((1..=100).map(|i| i as f64 * 1e-3).chain([f64::INFINITY]));
        let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
        assert_eq!(s.n, 100);
        assert!(
            near(s.median_ms, 51.0) && near(s.p95_ms, 95.0) && near(s.max_ms, 100.0),
            "{s:?}"
        );
    }
}
