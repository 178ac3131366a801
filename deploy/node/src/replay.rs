//! Streams a recorded session through the node's [`Engine`] at the recording's pace (or
//! faster), as the robot would see it: each message is decoded from CDR, predicted, guarded and
//! encoded for publishing. The engine runs on the recording's clock, so what it publishes does
//! not depend on the machine; latency is measured on the wall clock.
//!
//! Scores: the prediction for horizon k made at patient sample i is compared with the recorded
//! therapist at the time of patient sample i + k (interpolated on the recording clock), both
//! for the published output (`live`) and the model's raw row (`model`). [`offline_rmse`]
//! recomputes the model score from whole windows in batches, as an offline evaluation does.

use crate::bundle::{Bundle, Layout};
use crate::engine::Predictor;
use crate::error::NodeError;
use crate::guard::{Counters, State8};
use crate::latency::{summarize, Summary};
use crate::msg::{self, JointState};
use crate::params::Valid;
use crate::recorder::Recorder;
pub use crate::recording::{read, Recording, Series};
use crate::status::{Extra, Identity, StatusBuilder};
use crate::trajectory::TrajectoryBuilder;
use dyad_torchscript::{FEATURES, WINDOW};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct Options {
    /// 1.0 = real time; 0 = as fast as possible.
    pub speed: f64,
    pub out: Option<PathBuf>,
    pub truth_topic: String,
}

/// Root-mean-square error per output feature (rad, rad/s) and how many predictions were scored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rmse {
    pub per_feature: [f64; 8],
    pub scored: usize,
}

#[derive(Clone, Debug)]
pub struct Report {
    pub messages: usize,
    pub counters: Counters,
    /// Message handed to the node → prediction encoded, µs, one per published output.
    pub latencies_us: Vec<f64>,
    pub latency: Summary,
    /// Message handed to the node → trajectory encoded (after the prediction), µs, when the
    /// trajectory is on.
    pub trajectory_latencies_us: Vec<f64>,
    /// Outputs later than one sample period after their input was due.
    pub missed_deadlines: usize,
    pub period: Duration,
    pub recording_s: f64,
    pub wall_s: f64,
    pub live: Option<Rmse>,
    pub model: Option<Rmse>,
    pub out: Option<PathBuf>,
    /// What computed the predictions ([`Engine::kernel`]).
    pub kernel: String,
    /// The input's rate as measured on its stamps, and whether it was used as it came,
    /// resampled or refused ([`crate::input::InputRate`]).
    pub input_rate_hz: f64,
    pub input_rate: &'static str,
}

#[derive(Default)]
struct Score {
    sum_sq: [f64; 8],
    n: usize,
}

impl Score {
    fn add(&mut self, pred: &State8, truth: &[f64; 8]) {
        for f in 0..8 {
            self.sum_sq[f] += (pred[f] - truth[f]).powi(2);
        }
        self.n += 1;
    }

    fn rmse(&self) -> Option<Rmse> {
        (self.n > 0).then(|| Rmse {
            per_feature: self.sum_sq.map(|s| (s / self.n as f64).sqrt()),
            scored: self.n,
        })
    }
}

/// The truth for the prediction made at input `i` with horizon `k`.
fn target(rec: &Recording, period_s: f64, i: usize, k: usize) -> Option<[f64; 8]> {
    truth_at(rec, period_s, i + k)
}

pub fn run(mut bundle: Bundle, valid: &Valid, rec: &Recording, opts: &Options) -> Result<Report, NodeError> {
    tch::set_num_threads(valid.params.torch_threads as i32);
    valid.realtime.apply_process()?;
    valid.realtime.apply_thread_as("replay")?;
    // Steady state from the first sample, as on the robot (see Bundle::warm_up).
    bundle.warm_up(valid.params.kernel, 20)?;
    let layout = bundle.layout.clone();
    let joints = layout.joints.clone();
    let period = Duration::from_secs_f64(1.0 / layout.rate_hz);
    let period_s = period.as_secs_f64();
    let p = &valid.params;
    let identity = Identity::of(&p.node_name, &bundle);
    let mut engine = bundle.into_engine(valid)?;
    let mut statuses = StatusBuilder::new(engine.kernel(), &identity, 1000);
    let mut trajectory = engine
        .trajectory_enabled()
        .then(|| TrajectoryBuilder::new(&layout));
    let mut recorder = opts.out.as_deref().map(Recorder::create).transpose()?;
    let t0 = rec.input[0].0;
    let ns = |t: f64| ((t.max(0.0)) * 1e9).round() as u64;
    let mut latencies_us = Vec::with_capacity(rec.input.len());
    let mut trajectory_us = Vec::with_capacity(rec.input.len());
    let mut missed = 0;
    let (mut live, mut model) = (Score::default(), Score::default());
    let mut status_latencies = crate::latency::Latencies::new(1000, period);
    let (mut next_status, mut next_diagnostics) = (0.0, 0.0);
    let k = engine.future_distance();
    let mut prediction = msg::prediction_msg(msg::Time::default(), &joints, &[0.0; 8]);
    let wall = Instant::now();
    for (i, (t, original)) in rec.input.iter().enumerate() {
        let clock = Duration::from_secs_f64(t - t0);
        let due = if opts.speed > 0.0 {
            let due = wall + clock.div_f64(opts.speed);
            sleep_until(due);
            due
        } else {
            Instant::now()
        };
        // What the node does per message: decode CDR, run, guard, encode.
        let received = Instant::now();
        let cdr = match &rec.input_cdr {
            Some(c) => std::borrow::Cow::Borrowed(&c[i]),
            None => std::borrow::Cow::Owned(original.encode_cdr()),
        };
        let mut changed = engine.tick(clock);
        let step = match JointState::decode_cdr(&cdr) {
            Ok(m) => engine.on_message(clock, &m),
            Err(_) => {
                engine.note_malformed();
                Default::default()
            }
        };
        changed |= step.mode_changed;
        let mut published = step.output.map(|out| {
            msg::set_prediction(&mut prediction, step.stamp, &out);
            (prediction.encode_cdr(), out, None)
        });
        if let Some((_, out, window)) = &mut published {
            let done = Instant::now();
            let us = (done - received).as_secs_f64() * 1e6;
            latencies_us.push(us);
            status_latencies.record(done - received);
            missed += (done.saturating_duration_since(due) > period) as usize;
            // After the prediction is out, as the node does: the rows after the horizon.
            if let Some(b) = trajectory.as_mut() {
                let rows = engine.trajectory_rows();
                *window = Some(b.update(step.stamp, k, out, rows).0.encode_cdr());
                trajectory_us.push((Instant::now() - received).as_secs_f64() * 1e6);
            }
        }
        if let Some(out) = &published {
            if !out.1.held {
                if let Some(truth) = target(rec, period_s, i, k) {
                    live.add(&out.1.state, &truth);
                }
            }
        }
        if let (Some(raw), Some(truth)) = (step.raw, target(rec, period_s, i, k)) {
            if raw.iter().all(|v| v.is_finite()) {
                model.add(&raw, &truth);
            }
        }
        if let Some(r) = recorder.as_mut() {
            let log = ns(*t);
            r.raw(&p.input_topic, log, &cdr)?;
            if let Some((bytes, _, window)) = &published {
                r.raw(&p.output_topic, log, bytes)?;
                if let Some(window) = window {
                    r.trajectory(&p.trajectory_topic, log, window)?;
                }
            }
            if let (Some(tau), Some(_)) = (step.torque_nm, &published) {
                r.joint_state(
                    &p.torque_topic,
                    log,
                    &msg::torque_msg(original.header.stamp, &joints, &tau),
                )?;
            }
        }
        // Status and /diagnostics at their rates, as the node makes them, recorded when asked.
        let log = ns(*t);
        let (status_due, diagnostics_due) = (
            changed || t - t0 >= next_status,
            changed || t - t0 >= next_diagnostics,
        );
        if status_due || diagnostics_due {
            let s = statuses.update(&engine, &status_latencies, Extra::default());
            if status_due {
                if let Some(r) = recorder.as_mut() {
                    r.status(&p.status_topic, log, &s.0)?;
                }
                next_status = t - t0 + valid.status_period.as_secs_f64();
            }
        }
        if diagnostics_due {
            let a = statuses.diagnostics(msg::Time::from_nanos(log as i64));
            if let Some(r) = recorder.as_mut() {
                r.diagnostics(&p.diagnostics_topic, log, &a.0)?;
            }
            next_diagnostics = t - t0 + valid.diagnostics_period.as_secs_f64();
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let recording_s = rec.input.last().map_or(0.0, |l| l.0) - t0;
    let out = match recorder {
        Some(mut r) => {
            if let Some(truth) = &rec.truth {
                for (t, s) in truth.time_s.iter().zip(&truth.states) {
                    let m = msg::prediction_msg(msg::Time::from_nanos(ns(*t) as i64), &joints, s);
                    r.joint_state(&opts.truth_topic, ns(*t), &m)?;
                }
            }
            Some(r.finish()?)
        }
        None => None,
    };
    Ok(Report {
        messages: rec.input.len(),
        counters: *engine.counters(),
        latency: summarize(&latencies_us),
        latencies_us,
        trajectory_latencies_us: trajectory_us,
        missed_deadlines: missed,
        period,
        recording_s,
        wall_s,
        live: live.rmse(),
        model: model.rmse(),
        out,
        kernel: engine.kernel(),
        input_rate_hz: engine.input_rate_hz(),
        input_rate: engine.input_rate().as_str(),
    })
}

/// Sleeps most of the way, then spins: `thread::sleep` alone overshoots by 50–100 µs.
fn sleep_until(due: Instant) {
    let spin = Duration::from_micros(200);
    let now = Instant::now();
    if due > now + spin {
        std::thread::sleep(due - now - spin);
    }
    while Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// The windows the live node predicts from: every 50 consecutive usable samples (finite, with
/// no gap longer than the stale timeout), by the index of their newest sample.
pub(crate) struct Windows {
    features: Vec<Option<[f32; FEATURES]>>,
    pub ends: Vec<usize>,
}

impl Windows {
    pub fn of(rec: &Recording, layout: &Layout, stale_timeout: Duration) -> Windows {
        let map = crate::decode::JointMap::new(layout.joints.clone());
        let features: Vec<Option<[f32; FEATURES]>> = rec
            .input
            .iter()
            .map(|(_, m)| {
                map.features(m)
                    .ok()
                    .filter(|f| f.iter().all(|v| v.is_finite()))
                    .map(|f| f.map(|v| v as f32))
            })
            .collect();
        // Length of the run of usable, gap-free samples ending at each index.
        let mut run = vec![0usize; features.len()];
        for i in 0..features.len() {
            let joined = i > 0 && rec.input[i].0 - rec.input[i - 1].0 <= stale_timeout.as_secs_f64();
            run[i] = match features[i] {
                None => 0,
                Some(_) if joined => run[i - 1] + 1,
                Some(_) => 1,
            };
        }
        let ends = (0..features.len()).filter(|&i| run[i] >= WINDOW).collect();
        Windows { features, ends }
    }

    /// The input windows `(B, 50, 8)` ending at `ends`.
    pub fn values(&self, ends: &[usize]) -> Vec<f32> {
        ends.iter()
            .flat_map(|&end| {
                self.features[end + 1 - WINDOW..=end]
                    .iter()
                    .flatten()
                    .flatten()
                    .copied()
            })
            .collect()
    }

    /// The model's whole output windows `(B, 50, 8)` for the windows ending at `ends`.
    pub fn predict(
        &self,
        model: &mut dyn Predictor,
        rec: &Recording,
        ends: &[usize],
    ) -> Result<Vec<f32>, NodeError> {
        model.predict(&self.values(ends)).map_err(|e| NodeError::Replay {
            path: rec.path.clone(),
            message: format!("offline evaluation: {e}"),
        })
    }
}

/// A predictor whose every output row is corrected for a patient: the offline check of a
/// replay with `patient` set.
pub struct Corrected<P> {
    pub model: P,
    pub correction: Option<dyad_bundle::Correction>,
}

impl<P: Predictor> Predictor for Corrected<P> {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        let mut out = self.model.predict(window)?;
        if let Some(c) = &self.correction {
            c.apply_f32(&mut out);
        }
        Ok(out)
    }
}

/// The therapist's recorded state at input sample `index` (the truth of an output row).
pub(crate) fn truth_at(rec: &Recording, period_s: f64, index: usize) -> Option<[f64; 8]> {
    let t = rec.input.get(index)?.0;
    rec.truth.as_ref()?.at(t, 1.5 * period_s)
}

/// The model's rMSE over the windows the live node predicts from — every 50 consecutive usable
/// samples with no gap longer than `stale_timeout` — computed in batches like an offline
/// evaluation.
pub fn offline_rmse(
    model: &mut dyn Predictor,
    layout: &Layout,
    rec: &Recording,
    future_distance: usize,
    stale_timeout: Duration,
    batch: usize,
) -> Result<Option<Rmse>, NodeError> {
    let period_s = 1.0 / layout.rate_hz;
    let windows = Windows::of(rec, layout, stale_timeout);
    let row = layout.row(future_distance);
    let mut score = Score::default();
    for chunk in windows.ends.chunks(batch.max(1)) {
        let out = windows.predict(model, rec, chunk)?;
        for (b, &end) in chunk.iter().enumerate() {
            let at = (b * WINDOW + row) * FEATURES;
            let pred: State8 = std::array::from_fn(|f| out[at + f] as f64);
            if let Some(truth) = target(rec, period_s, end, future_distance) {
                score.add(&pred, &truth);
            }
        }
    }
    Ok(score.rmse())
}
