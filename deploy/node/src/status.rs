//! The `/synthetic_therapist/status` message: mode, whether the controller may couple,
//! the latest fault, what the last output was (fresh, ramping, clamped, held), the input
//! stream's rate and what was done about it, counters and latencies, as a
//! `diagnostic_msgs/msg/DiagnosticStatus`; the same status, named `<node>: synthetic_therapist`
//! as diagnostic_updater names its tasks, inside a `diagnostic_msgs/msg/DiagnosticArray` for
//! `/diagnostics`. Levels as diagnostic_updater uses them: OK while active, WARN while filling
//! or holding, ERROR in a fault, STALE when the input went silent. [`StatusBuilder`] rewrites
//! both messages in place, so publishing a status allocates nothing on the node's side.

use crate::engine::{Engine, Predictor};
use crate::guard::Mode;
use crate::latency::Latencies;
use crate::msg::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Shared, Time};
use std::fmt::Write;
use std::sync::Arc;

pub const OK: u8 = 0;
pub const WARN: u8 = 1;
pub const ERROR: u8 = 2;
pub const STALE: u8 = 3;

/// The status keys, in the order they are published.
pub const KEYS: [&str; 31] = [
    "state",
    "active",
    "fault",
    "output",
    "future_distance",
    "kernel",
    "model_sha256",
    "input_rate",
    "input_rate_hz",
    "samples",
    "malformed",
    "nonfinite_input",
    "nonfinite_output",
    "model_errors",
    "stamp_errors",
    "rate_refused",
    "predictions",
    "held",
    "clamped_limit",
    "clamped_step",
    "stale_events",
    "fault_events",
    "resampled",
    "skipped",
    "dropped",
    "latency_last_us",
    "latency_p50_us",
    "latency_p99_us",
    "latency_max_us",
    "missed_deadlines",
    "publish_errors",
];

/// What the engine does not know: the node's queue and its publisher.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Extra {
    /// Samples the bounded input queue dropped (latest wins) before the engine saw them.
    pub dropped: u64,
    pub publish_errors: u64,
}

/// Who reports: the node, the hardware it drives (the model file) and the model's SHA-256.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Identity {
    pub node_name: String,
    pub hardware_id: String,
    pub model_sha256: String,
}

impl Identity {
    /// The node `node_name` running `bundle`: its model file as the hardware, and its hash.
    pub fn of(node_name: &str, bundle: &crate::bundle::Bundle) -> Identity {
        Identity {
            node_name: node_name.into(),
            hardware_id: bundle.model_path.display().to_string(),
            model_sha256: bundle.sha256.clone(),
        }
    }
}

/// A test's or a tool's identity: `name` as node and hardware, no model hash.
impl From<&str> for Identity {
    fn from(name: &str) -> Identity {
        Identity {
            node_name: name.into(),
            hardware_id: name.into(),
            model_sha256: String::new(),
        }
    }
}

/// The task name inside `/diagnostics`, after the node's as diagnostic_updater writes it.
pub const TASK: &str = "synthetic_therapist";

/// One status message and its `/diagnostics` array, rewritten in place for each publish.
pub struct StatusBuilder {
    msg: Arc<DiagnosticStatus>,
    array: Arc<DiagnosticArray>,
    kernel: String,
    model_sha256: String,
    scratch: Vec<f64>,
}

impl StatusBuilder {
    /// For an engine computing with `kernel` ([`Engine::kernel`]); `window` latencies are
    /// summarised per status.
    pub fn new(kernel: String, identity: &Identity, window: usize) -> StatusBuilder {
        let room = kernel.len().max(identity.model_sha256.len()).max(32);
        let msg = DiagnosticStatus {
            level: WARN,
            name: TASK.into(),
            message: String::with_capacity(64),
            hardware_id: identity.hardware_id.clone(),
            values: KEYS
                .iter()
                .map(|k| KeyValue {
                    key: (*k).into(),
                    value: String::with_capacity(room),
                })
                .collect(),
        };
        let mut in_array = msg.clone();
        in_array.name = format!("{}: {TASK}", identity.node_name);
        StatusBuilder {
            msg: Arc::new(msg),
            array: Arc::new(DiagnosticArray {
                header: Header::default(),
                status: vec![in_array],
            }),
            kernel,
            model_sha256: identity.model_sha256.clone(),
            scratch: Vec::with_capacity(window),
        }
    }

    /// The last [`StatusBuilder::update`] as the `/diagnostics` array stamped `stamp` (the same
    /// message each time, rewritten).
    pub fn diagnostics(&mut self, stamp: Time) -> Shared<DiagnosticArray> {
        let array = Arc::make_mut(&mut self.array);
        array.header.stamp = stamp;
        let (to, from) = (&mut array.status[0], &*self.msg);
        // Field by field: String::clone_from reuses the buffer, a derived clone would not.
        to.level = from.level;
        to.message.clone_from(&from.message);
        for (t, f) in to.values.iter_mut().zip(&from.values) {
            t.value.clone_from(&f.value);
        }
        Shared(Arc::clone(&self.array))
    }

    /// The status now, as a handle to publish (the same message each time, rewritten).
    pub fn update<P: Predictor>(
        &mut self,
        engine: &Engine<P>,
        latencies: &Latencies,
        extra: Extra,
    ) -> Shared<DiagnosticStatus> {
        let l = latencies.recent_with(&mut self.scratch);
        // Unique unless a publish kept a handle (then this clones once).
        let msg = Arc::make_mut(&mut self.msg);
        let mode = engine.mode();
        msg.level = match mode {
            Mode::Active => OK,
            Mode::Holding | Mode::Filling => WARN,
            Mode::Fault => ERROR,
            Mode::Stale => STALE,
        };
        let fault = engine.fault().map_or("none", |f| f.as_str());
        msg.message.clear();
        msg.message.push_str(mode.as_str());
        if fault != "none" {
            let _ = write!(msg.message, " ({fault})");
        }
        let c = engine.counters();
        let v = &mut msg.values;
        let mut i = 0;
        let mut put = |args: std::fmt::Arguments| {
            let value = &mut v[i].value;
            value.clear();
            let _ = value.write_fmt(args);
            i += 1;
        };
        put(format_args!("{}", mode.as_str()));
        put(format_args!("{}", mode.is_active()));
        put(format_args!("{fault}"));
        put(format_args!("{}", engine.last_output()));
        put(format_args!("{}", engine.future_distance()));
        put(format_args!("{}", self.kernel));
        put(format_args!("{}", self.model_sha256));
        put(format_args!("{}", engine.input_rate().as_str()));
        put(format_args!("{:.1}", engine.input_rate_hz()));
        for n in [
            c.samples,
            c.malformed,
            c.nonfinite_input,
            c.nonfinite_output,
            c.model_errors,
            c.stamp_errors,
            c.rate_refused,
            c.predictions,
            c.held,
            c.clamped_limit,
            c.clamped_step,
            c.stale_events,
            c.fault_events,
            c.resampled,
            c.skipped,
            extra.dropped,
        ] {
            put(format_args!("{n}"));
        }
        for us in [latencies.last_us, l.p50_us, l.p99_us, l.max_us] {
            put(format_args!("{us:.1}"));
        }
        put(format_args!("{}", latencies.missed_deadlines));
        put(format_args!("{}", extra.publish_errors));
        debug_assert_eq!(i, KEYS.len());
        Shared(Arc::clone(&self.msg))
    }
}
