//! The `/synthetic_therapist/status` message: mode, whether the controller may couple,
//! the latest fault, counters and latencies, as a `diagnostic_msgs/msg/DiagnosticStatus`.

use crate::engine::{Engine, Predictor};
use crate::guard::Mode;
use crate::latency::Latencies;
use crate::msg::{DiagnosticStatus, KeyValue};

pub const OK: u8 = 0;
pub const WARN: u8 = 1;
pub const ERROR: u8 = 2;
pub const STALE: u8 = 3;

pub fn status<P: Predictor>(
    engine: &Engine<P>,
    latencies: &Latencies,
    hardware_id: &str,
) -> DiagnosticStatus {
    let mode = engine.mode();
    let level = match mode {
        Mode::Active => OK,
        Mode::Holding | Mode::Filling => WARN,
        Mode::Fault => ERROR,
        Mode::Stale => STALE,
    };
    let fault = engine.fault().map_or("none", |f| f.as_str());
    let c = engine.counters();
    let l = latencies.recent();
    let values = vec![
        ("state", mode.as_str().to_string()),
        ("active", mode.is_active().to_string()),
        ("fault", fault.to_string()),
        ("future_distance", engine.future_distance().to_string()),
        ("kernel", engine.kernel()),
        ("samples", c.samples.to_string()),
        ("malformed", c.malformed.to_string()),
        ("nonfinite_input", c.nonfinite_input.to_string()),
        ("nonfinite_output", c.nonfinite_output.to_string()),
        ("model_errors", c.model_errors.to_string()),
        ("predictions", c.predictions.to_string()),
        ("held", c.held.to_string()),
        ("clamped_limit", c.clamped_limit.to_string()),
        ("clamped_step", c.clamped_step.to_string()),
        ("stale_events", c.stale_events.to_string()),
        ("latency_last_us", format!("{:.1}", latencies.last_us)),
        ("latency_p50_us", format!("{:.1}", l.p50_us)),
        ("latency_p99_us", format!("{:.1}", l.p99_us)),
        ("latency_max_us", format!("{:.1}", l.max_us)),
        ("missed_deadlines", latencies.missed_deadlines.to_string()),
    ];
    DiagnosticStatus {
        level,
        name: "synthetic_therapist".into(),
        message: format!(
            "{}{}",
            mode.as_str(),
            if fault == "none" {
                String::new()
            } else {
                format!(" ({fault})")
            }
        ),
        hardware_id: hardware_id.into(),
        values: values
            .into_iter()
            .map(|(k, v)| KeyValue {
                key: k.into(),
                value: v,
            })
            .collect(),
    }
}
