//! Samples in, at most one prediction out per answer: input sanity (stamps, rate), the window,
//! the model and the safety guard, with no DDS in sight, so the ROS 2 node and replay run the
//! very same logic.
//!
//! [`Engine::enter`] puts a message into the window; [`Engine::answer`] answers the newest
//! window state. Replay answers every message ([`Engine::on_message`]); the node enters a
//! backlog message by message and answers once, so a backlog costs one prediction, not one per
//! message (the superseded ones are counted as `skipped`).

use crate::bundle::Layout;
use crate::decode::{Features64, JointMap};
use crate::error::NodeError;
use crate::guard::{Counters, Fault, Guard, Mode, Output, State8};
use crate::input::{Admit, InputRate, Intake, MAX_EMIT};
use crate::msg::{JointState, Time};
use crate::params::Valid;
use crate::ring::Ring;
use crate::torque::SpringDamper;
use dyad_torchscript::{Model, Window, FEATURES, WINDOW};
use std::collections::BTreeMap;
use std::time::Duration;

/// Runs windows `(B, WINDOW, FEATURES)` (row-major, oldest sample first) through a model; the
/// node passes one window, an offline evaluation many.
pub trait Predictor {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String>;

    /// Output row `row` only, `(B, FEATURES)`, when a module that computes just that row is at
    /// hand (the LSTM is causal: row r needs steps 0..=r); `None` sends the caller to
    /// [`Predictor::predict`].
    fn predict_row(&mut self, _window: &[f32], _row: usize) -> Option<Result<Vec<f32>, String>> {
        None
    }

    /// [`Predictor::predict_row`] for one window into `out`: the node's per-sample call. The
    /// native kernel overrides it to allocate nothing; by default it copies `predict_row`.
    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; FEATURES],
    ) -> Option<Result<(), String>> {
        let values = self.predict_row(window, row)?;
        Some(values.and_then(|v| {
            let v: &[f32; FEATURES] = v
                .as_slice()
                .try_into()
                .map_err(|_| format!("a row of {} values, not {FEATURES}", v.len()))?;
            *out = *v;
            Ok(())
        }))
    }

    /// Output rows `first..first + out.len() / FEATURES` of one window into `out`, allocating
    /// nothing, when the predictor can stop after the last of them (the native kernel); `None`
    /// sends the caller to [`Predictor::predict`].
    fn predict_rows_into(
        &mut self,
        _window: &[f32],
        _first: usize,
        _out: &mut [f32],
    ) -> Option<Result<(), String>> {
        None
    }

    /// What computes the predictions, for the status topic.
    fn kernel(&self) -> String {
        "model".into()
    }
}

/// A bundle's modules: the window module, the row modules it ships per horizon (about half
/// the steps for the near horizons, so half the latency), and the native kernel when it runs
/// instead of them (any row, a fifth of a row module's time).
pub struct Modules {
    pub window: Model,
    pub rows: BTreeMap<usize, Model>,
    pub native: Option<dyad_kernel::NativeLstm>,
}

/// The native kernel alone: any row, allocating nothing per sample (what `Modules` runs when
/// the bundle has its weights, a calibration from a recording, a closed-loop trial).
impl Predictor for dyad_kernel::NativeLstm {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        self.forward(window).map_err(|e| e.to_string())
    }

    fn predict_row(&mut self, window: &[f32], row: usize) -> Option<Result<Vec<f32>, String>> {
        let mut out = [0.0f32; FEATURES];
        Some(
            self.row_into(window, row, &mut out)
                .map(|()| out.to_vec())
                .map_err(|e| e.to_string()),
        )
    }

    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; FEATURES],
    ) -> Option<Result<(), String>> {
        Some(self.row_into(window, row, out).map_err(|e| e.to_string()))
    }

    fn predict_rows_into(
        &mut self,
        window: &[f32],
        first: usize,
        out: &mut [f32],
    ) -> Option<Result<(), String>> {
        Some(self.rows_into(window, first, out).map_err(|e| e.to_string()))
    }

    fn kernel(&self) -> String {
        format!("native ({})", self.isa().name())
    }
}

impl Predictor for Modules {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        match &mut self.native {
            Some(k) => k.predict(window),
            None => self.window.predict(window),
        }
    }

    fn predict_row(&mut self, window: &[f32], row: usize) -> Option<Result<Vec<f32>, String>> {
        if let Some(k) = &mut self.native {
            return k.predict_row(window, row);
        }
        let model = self.rows.get(&row)?;
        Some(
            Window::new(window.to_vec())
                .and_then(|w| model.forward_row(&w))
                .map(|r| r.values)
                .map_err(|e| e.to_string()),
        )
    }

    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; FEATURES],
    ) -> Option<Result<(), String>> {
        match &mut self.native {
            // No allocation per sample (dyad_kernel::NativeLstm::row_into).
            Some(k) => k.predict_row_into(window, row, out),
            None => {
                let values = self.predict_row(window, row)?;
                Some(values.and_then(|v| {
                    let v: &[f32; FEATURES] =
                        v.as_slice().try_into().map_err(|_| "row length".to_string())?;
                    *out = *v;
                    Ok(())
                }))
            }
        }
    }

    fn predict_rows_into(
        &mut self,
        window: &[f32],
        first: usize,
        out: &mut [f32],
    ) -> Option<Result<(), String>> {
        self.native.as_mut()?.predict_rows_into(window, first, out)
    }

    fn kernel(&self) -> String {
        match &self.native {
            Some(k) => k.kernel(),
            None if self.rows.is_empty() => "torchscript".into(),
            None => "torchscript (row modules)".into(),
        }
    }
}

impl Predictor for Model {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        let input = Window::new(window.to_vec()).map_err(|e| e.to_string())?;
        self.forward(&input).map(|w| w.values).map_err(|e| e.to_string())
    }
}

impl<P: Predictor + ?Sized> Predictor for &mut P {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        (**self).predict(window)
    }

    fn predict_row(&mut self, window: &[f32], row: usize) -> Option<Result<Vec<f32>, String>> {
        (**self).predict_row(window, row)
    }

    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; FEATURES],
    ) -> Option<Result<(), String>> {
        (**self).predict_row_into(window, row, out)
    }

    fn predict_rows_into(
        &mut self,
        window: &[f32],
        first: usize,
        out: &mut [f32],
    ) -> Option<Result<(), String>> {
        (**self).predict_rows_into(window, first, out)
    }

    fn kernel(&self) -> String {
        (**self).kernel()
    }
}

/// What one answer led to.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Step {
    /// The guarded therapist state to publish (positions then velocities, output joint order).
    pub output: Option<Output>,
    /// The model's row for the horizon before the guard, when the model ran.
    pub raw: Option<State8>,
    /// Spring–damper torque on the patient's joints for `output`, when enabled.
    pub torque_nm: Option<[f64; 4]>,
    /// The message could not be used.
    pub malformed: Option<String>,
    pub mode_changed: bool,
    /// The header stamp of the sample answered (what the output is stamped with).
    pub stamp: Time,
}

/// The newest sample entered and not yet answered.
#[derive(Clone, Copy, Debug)]
struct Pending {
    stamp: Time,
    features: Features64,
    /// It went into the window (else it was refused and is answered with a hold).
    entered: bool,
    /// The window was full with it: answering it would run the model.
    full: bool,
}

pub struct Engine<P> {
    predictor: P,
    layout: Layout,
    joints: JointMap,
    guard: Guard,
    intake: Intake,
    ring: Ring,
    window: Vec<f32>,
    row_out: [f32; FEATURES],
    grid: [Features64; MAX_EMIT],
    future_distance: usize,
    torque: Option<SpringDamper>,
    pending: Option<Pending>,
    /// The mode the last answer or tick reported.
    mode_seen: Mode,
    /// What the last answer published ([`Output::kind`], or "none").
    last_output: &'static str,
    /// Whether the rows after the horizon (the trajectory) are wanted.
    trajectory: bool,
    /// The model's rows from the horizon on, as computed (f32) and held to the limits (f64).
    rows_out: Vec<f32>,
    trajectory_rows: Vec<f64>,
    rows: Rows,
    /// The patient's calibration, applied to every row the model gives (prediction and
    /// trajectory alike) before the guard.
    correction: Option<dyad_bundle::Correction>,
}

/// The trajectory rows of the last answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Rows {
    /// The last answer did not run the model (or they could not be had).
    None,
    /// The model ran for the horizon; the rows after it are computed when asked for.
    Due,
    Ready,
}

impl<P: Predictor> Engine<P> {
    pub fn new(predictor: P, layout: Layout, valid: &Valid) -> Engine<P> {
        Engine {
            predictor,
            joints: JointMap::new(layout.joints.clone()),
            intake: Intake::new(layout.rate_hz, valid.stale_timeout),
            layout,
            guard: Guard::new(valid.limits.clone(), valid.stale_timeout),
            ring: Ring::default(),
            window: Vec::with_capacity(WINDOW * FEATURES),
            row_out: [0.0; FEATURES],
            grid: [[0.0; 8]; MAX_EMIT],
            future_distance: valid.params.future_distance,
            torque: valid.torque.clone(),
            pending: None,
            mode_seen: Mode::Filling,
            last_output: "none",
            trajectory: valid.params.publish_trajectory,
            rows_out: Vec::with_capacity(WINDOW * FEATURES),
            trajectory_rows: Vec::with_capacity(WINDOW * FEATURES),
            rows: Rows::None,
            correction: None,
        }
    }

    /// Corrects every output for the patient (`None`: as the model gives them).
    pub fn set_correction(&mut self, correction: Option<dyad_bundle::Correction>) {
        self.correction = correction;
    }

    pub fn trajectory_enabled(&self) -> bool {
        self.trajectory
    }

    /// The model's rows from the horizon to the last the bundle predicts (`FEATURES` values
    /// each, held to the joint limits and the velocity clamp) for the window of the last
    /// answer, when it ran the model and `publish_trajectory` is on. Computed here, after the
    /// answer, so the prediction goes out first at the latency of its own row; `None` also when
    /// a row after the horizon is not finite.
    pub fn trajectory_rows(&mut self) -> Option<&[f64]> {
        if self.rows == Rows::Due {
            self.rows = match self.run_model_rows() {
                Ok(()) => Rows::Ready,
                Err(_) => Rows::None,
            };
        }
        (self.rows == Rows::Ready).then_some(&self.trajectory_rows[..])
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// What computes the predictions ("native (avx2+fma)", "torchscript", ...).
    pub fn kernel(&self) -> String {
        self.predictor.kernel()
    }

    /// The model in use, e.g. to swap a fault into it in a test.
    pub fn predictor_mut(&mut self) -> &mut P {
        &mut self.predictor
    }

    pub fn mode(&self) -> Mode {
        self.guard.mode()
    }

    pub fn fault(&self) -> Option<Fault> {
        self.guard.fault()
    }

    pub fn counters(&self) -> &Counters {
        self.guard.counters()
    }

    /// Whether the input stream is used as it comes, resampled or refused.
    pub fn input_rate(&self) -> InputRate {
        self.intake.rate()
    }

    /// The input stream's rate measured on its header stamps (0 until measured).
    pub fn input_rate_hz(&self) -> f64 {
        self.intake.measured_hz()
    }

    /// What the last answer published: "fresh", "ramping", "clamped", "held" or "none".
    pub fn last_output(&self) -> &'static str {
        self.last_output
    }

    pub fn future_distance(&self) -> usize {
        self.future_distance
    }

    pub fn set_future_distance(&mut self, samples: usize) -> Result<(), NodeError> {
        if samples > self.layout.max_future_distance {
            return Err(NodeError::param(
                "future_distance",
                samples,
                format!(
                    "this bundle predicts 0..={} samples ahead",
                    self.layout.max_future_distance
                ),
            ));
        }
        self.future_distance = samples;
        Ok(())
    }

    /// A message that could not even be decoded (bad CDR).
    pub fn note_malformed(&mut self) {
        self.guard.malformed();
    }

    /// Enters and answers one message.
    pub fn on_message(&mut self, now: Duration, msg: &JointState) -> Step {
        let malformed = self.enter(now, msg);
        let mut step = self.answer(now);
        step.malformed = malformed;
        step
    }

    /// Enters and answers one sample stamped with its arrival time.
    pub fn on_sample(&mut self, now: Duration, features: &Features64) -> Step {
        self.enter_sample(now, Time::from_nanos(now.as_nanos() as i64), features);
        self.answer(now)
    }

    /// Puts a message into the window without answering it; why it could not be used, if so.
    pub fn enter(&mut self, now: Duration, msg: &JointState) -> Option<String> {
        match self.joints.features(msg) {
            Ok(features) => {
                self.enter_sample(now, msg.header.stamp, &features);
                None
            }
            Err(why) => {
                self.guard.malformed();
                Some(why)
            }
        }
    }

    /// A decoded sample that arrived at `now`, stamped `stamp` by its sender.
    pub fn enter_sample(&mut self, now: Duration, stamp: Time, features: &Features64) {
        let finite = features.iter().all(|v| v.is_finite());
        let admit = self
            .intake
            .admit(stamp.as_nanos(), finite.then_some(features), &mut self.grid);
        if admit == Admit::BadStamp {
            // A repeat (or a sample from the past) carries nothing new: skipped, counted, and
            // no sign of life; only a stream of nothing else is a fault (`Guard::tick`).
            self.guard.stamp_error(now);
            return;
        }
        if self.guard.arrive(now) {
            self.ring.clear();
        }
        let refused = |fault| (Some(fault), false);
        let (fault, entered) = match (finite, admit) {
            (false, _) => refused(Fault::NonFiniteInput),
            // (Bad stamps returned above.)
            (true, Admit::Refused | Admit::BadStamp) => refused(Fault::InputRate),
            (true, Admit::Samples { n, restart }) => {
                if restart {
                    self.ring.clear();
                }
                if self.intake.rate() == InputRate::Resampled {
                    self.guard.counters_mut().resampled += n as u64;
                }
                for x in &self.grid[..n] {
                    self.ring.push(x.map(|v| v as f32));
                    self.guard.clean_sample();
                }
                if n == 0 {
                    // Between two grid times of a resampled stream: nothing new to answer.
                    return;
                }
                (None, true)
            }
        };
        if let Some(fault) = fault {
            self.guard.raise(now, fault);
            // The window would span the bad sample's place (or a rate change).
            self.ring.clear();
        }
        // A full window superseded before it was answered: a prediction not made.
        if self.pending.is_some_and(|p| p.full) {
            self.guard.counters_mut().skipped += 1;
        }
        self.pending = Some(Pending {
            stamp,
            features: *features,
            entered,
            full: entered && self.ring.is_full(),
        });
    }

    /// Answers the newest window state entered since the last answer: at most one output.
    pub fn answer(&mut self, now: Duration) -> Step {
        let mut step = Step::default();
        self.rows = Rows::None;
        if let Some(p) = self.pending.take() {
            step.stamp = p.stamp;
            step.output = if !p.entered {
                self.guard.held(now)
            } else if self.ring.window_into(&mut self.window).is_none() {
                self.guard.filling(now)
            } else {
                let raw = self.run_model();
                step.raw = raw.ok();
                if self.trajectory && raw.is_ok() {
                    self.rows = Rows::Due;
                }
                self.guard.output(now, raw)
            };
            if let (Some(law), Some(out), true) = (&self.torque, &step.output, p.entered) {
                step.torque_nm = Some(law.patient_torque_nm(&p.features, &out.state));
            }
            self.last_output = step.output.as_ref().map_or("none", Output::kind);
        }
        step.mode_changed = self.take_mode_change();
        step
    }

    /// Applies the stale timeout; true when the mode changed since the last answer or tick.
    pub fn tick(&mut self, now: Duration) -> bool {
        self.guard.tick(now);
        if self.guard.mode() == Mode::Stale {
            self.ring.clear();
            self.last_output = "none";
        }
        self.take_mode_change()
    }

    fn take_mode_change(&mut self) -> bool {
        let mode = self.guard.mode();
        std::mem::replace(&mut self.mode_seen, mode) != mode
    }

    fn run_model(&mut self) -> Result<State8, Fault> {
        let row = self.layout.row(self.future_distance);
        if let Some(out) = self
            .predictor
            .predict_row_into(&self.window, row, &mut self.row_out)
        {
            out.map_err(|_| Fault::ModelError)?;
            return Ok(self.corrected(std::array::from_fn(|i| self.row_out[i] as f64)));
        }
        let values = self.window_rows(row, row)?;
        Ok(self.corrected(std::array::from_fn(|i| values[i] as f64)))
    }

    fn corrected(&self, mut row: State8) -> State8 {
        if let Some(c) = &self.correction {
            c.apply(&mut row);
        }
        row
    }

    /// Rows `first..=last` of the window module's output for the current window (it allocates:
    /// the path without the native kernel or a row module).
    fn window_rows(&mut self, first: usize, last: usize) -> Result<Vec<f32>, Fault> {
        let mut out = self
            .predictor
            .predict(&self.window)
            .map_err(|_| Fault::ModelError)?;
        if out.len() < (last + 1) * FEATURES {
            return Err(Fault::ModelError);
        }
        out.truncate((last + 1) * FEATURES);
        out.drain(..first * FEATURES);
        Ok(out)
    }

    /// The rows from the horizon to the last (the trajectory) of the window last answered: one
    /// kernel run to the last row, or the window module.
    fn run_model_rows(&mut self) -> Result<(), Fault> {
        let first = self.layout.row(self.future_distance);
        let last = self.layout.row(self.layout.max_future_distance);
        // Within the capacity made at start: no allocation.
        self.rows_out.resize((last + 1 - first) * FEATURES, 0.0);
        match self
            .predictor
            .predict_rows_into(&self.window, first, &mut self.rows_out)
        {
            Some(out) => out.map_err(|_| Fault::ModelError)?,
            None => {
                let rows = self.window_rows(first, last)?;
                self.rows_out.copy_from_slice(&rows);
            }
        }
        if !self.rows_out.iter().all(|v| v.is_finite()) {
            return Err(Fault::NonFiniteOutput);
        }
        self.trajectory_rows.clear();
        self.trajectory_rows
            .extend(self.rows_out.iter().map(|v| *v as f64));
        if let Some(c) = &self.correction {
            for row in self.trajectory_rows.chunks_exact_mut(FEATURES) {
                let row: &mut State8 = row.try_into().expect("rows of FEATURES values");
                c.apply(row);
            }
        }
        crate::trajectory::limit_rows(&mut self.trajectory_rows, self.guard.limits());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    /// Output row r, feature f = the window's newest sample feature f + r / 100; `fail`
    /// makes the next call fail, `nan` the next output NaN.
    #[derive(Default)]
    struct Fake {
        calls: usize,
        fail: bool,
        nan: bool,
        last_window: Vec<f32>,
        /// Also a row module for every row (same numbers as the window's row).
        rows: bool,
        row_calls: Vec<usize>,
    }

    impl Predictor for Fake {
        fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
            self.calls += 1;
            self.last_window = window.to_vec();
            if std::mem::take(&mut self.fail) {
                return Err("boom".into());
            }
            let newest = &window[(WINDOW - 1) * FEATURES..];
            let nan = std::mem::take(&mut self.nan);
            Ok((0..WINDOW * FEATURES)
                .map(|i| {
                    if nan {
                        f32::NAN
                    } else {
                        newest[i % FEATURES] + (i / FEATURES) as f32 / 100.0
                    }
                })
                .collect())
        }

        fn predict_row(&mut self, window: &[f32], row: usize) -> Option<Result<Vec<f32>, String>> {
            if !self.rows {
                return None;
            }
            self.row_calls.push(row);
            let newest = &window[(WINDOW - 1) * FEATURES..];
            Some(Ok((0..FEATURES)
                .map(|f| newest[f] + row as f32 / 100.0)
                .collect()))
        }
    }

    #[test]
    fn a_row_module_for_the_horizon_is_used_instead_of_the_whole_window() {
        let mut whole = engine(Fake::default());
        let mut rows = engine(Fake {
            rows: true,
            ..Fake::default()
        });
        rows.set_future_distance(3).unwrap();
        whole.set_future_distance(3).unwrap();
        let (mut a, mut b) = (None, None);
        for i in 0..WINDOW {
            a = whole.on_sample(at(i), &sample(i)).output;
            b = rows.on_sample(at(i), &sample(i)).output;
        }
        assert!(a.is_some());
        assert_eq!(a, b, "same prediction either way");
        assert_eq!(
            (rows.predictor.calls, rows.predictor.row_calls.clone()),
            (0, vec![24 + 3])
        );
        assert_eq!(whole.predictor.calls, 1);
    }

    #[test]
    fn the_trajectory_is_the_windows_rows_from_the_horizon_held_to_the_limits() {
        let mut e = engine(Fake {
            rows: true,
            ..Fake::default()
        });
        e.set_future_distance(20).unwrap();
        let mut out = None;
        for i in 0..WINDOW {
            out = e.on_sample(at(i), &sample(i)).output;
        }
        let out = out.unwrap();
        // The answer used the horizon's row module; the trajectory, asked for after, the window.
        assert_eq!((e.predictor.calls, e.predictor.row_calls.clone()), (0, vec![44]));
        let limits = e.guard.limits().clone();
        let rows = e.trajectory_rows().unwrap().to_vec();
        assert_eq!(e.predictor.calls, 1);
        e.trajectory_rows().unwrap();
        assert_eq!(e.predictor.calls, 1, "computed once per answer");
        assert_eq!(rows.len(), 6 * FEATURES, "rows 44..=49");
        let newest = sample(WINDOW - 1);
        for (k, row) in rows.chunks_exact(FEATURES).enumerate() {
            for f in 0..FEATURES {
                let raw = (newest[f] as f32 + (44 + k) as f32 / 100.0) as f64;
                let (lo, hi) = limits.range(f);
                assert_eq!(row[f], raw.clamp(lo, hi), "row {} feature {f}", 44 + k);
            }
        }
        assert_eq!(
            &rows[..FEATURES],
            &out.state[..],
            "the first point is the published output"
        );
        // Not after an answer that did not run the model.
        e.tick(at(WINDOW) + Duration::from_secs(1));
        e.on_sample(at(WINDOW) + Duration::from_secs(1), &sample(0));
        assert!(e.trajectory_rows().is_none());
    }

    #[test]
    fn a_patient_s_correction_moves_the_prediction_and_every_trajectory_row() {
        let run = |correction: Option<dyad_bundle::Correction>| {
            let mut e = engine(Fake {
                rows: true,
                ..Fake::default()
            });
            e.set_future_distance(20).unwrap();
            e.set_correction(correction);
            let mut raw = None;
            for i in 0..WINDOW {
                raw = e.on_sample(at(i), &sample(i)).raw;
            }
            (raw.unwrap(), e.trajectory_rows().unwrap().to_vec())
        };
        let (plain, plain_rows) = run(None);
        let mut c = dyad_bundle::Correction::identity(dyad_bundle::CalibrationMethod::Affine);
        c.offset = [0.01, -0.02, 0.03, -0.04, 0.1, -0.2, 0.3, -0.4];
        c.scale[1] = 0.5;
        let (got, rows) = run(Some(c.clone()));
        let mut want = plain;
        c.apply(&mut want);
        assert_eq!(got, want);
        assert_ne!(got, plain);
        for (row, plain) in rows.chunks_exact(FEATURES).zip(plain_rows.chunks_exact(FEATURES)) {
            let mut want: State8 = plain.try_into().unwrap();
            c.apply(&mut want);
            // The fake's rows are within the limits before and after the correction.
            assert_eq!(row, &want[..]);
        }
    }

    fn engine(fake: Fake) -> Engine<Fake> {
        let layout = Layout::authors(-24).unwrap();
        let mut p = Params::default();
        p.limits.max_step_rad = 1.0;
        p.limits.max_step_rad_s = 10.0;
        // A step of 1 rad per sample is 333 rad/s: the velocity clamp must allow it.
        p.limits.velocity_max_rad_s = [400.0; 4];
        p.interaction.publish_torque = true;
        p.interaction.stiffness_nm_per_rad = Some([10.0; 4]);
        p.interaction.damping_nm_s_per_rad = Some([0.0; 4]);
        let valid = p.validate(&layout).unwrap();
        Engine::new(fake, layout, &valid)
    }

    fn sample(i: usize) -> Features64 {
        let p = 0.1 + i as f64 * 1e-3;
        [p, -0.5 - p, p, -0.5 - p, 0.5, 0.5, 0.5, 0.5]
    }

    fn at(i: usize) -> Duration {
        Duration::from_micros(3003 * i as u64)
    }

    #[test]
    fn predicts_on_every_sample_once_the_window_is_full() {
        let mut e = engine(Fake::default());
        for i in 0..WINDOW - 1 {
            let s = e.on_sample(at(i), &sample(i));
            assert_eq!(s.output, None);
            assert_eq!(e.mode(), Mode::Filling);
        }
        assert_eq!(e.predictor.calls, 0);
        let s = e.on_sample(at(49), &sample(49));
        assert!(s.mode_changed && e.mode() == Mode::Active);
        // Horizon 1 -> row 25 of the authors' future layout.
        let expected = sample(49)[0] + 0.25;
        // Not two implementations: the fake's own sum, rounded to f32 once on the way through.
        assert!((s.output.unwrap().state[0] - expected).abs() < 1e-6);
        assert_eq!(s.raw.unwrap(), s.output.unwrap().state);
        // The window fed to the model is the 50 samples, oldest first, as float32.
        assert_eq!(e.predictor.last_window[0], sample(0)[0] as f32);
        assert_eq!(e.predictor.last_window[49 * 8 + 4], 0.5);
        e.set_future_distance(0).unwrap();
        let s = e.on_sample(at(50), &sample(50));
        // Not two implementations: as above.
        assert!((s.output.unwrap().state[0] - (sample(50)[0] + 0.24)).abs() < 1e-6);
        assert_eq!(e.predictor.calls, 2);
        assert!(e.set_future_distance(26).is_err());
    }

    #[test]
    fn torque_follows_the_published_output() {
        let mut e = engine(Fake::default());
        let mut last = Step::default();
        for i in 0..WINDOW {
            last = e.on_sample(at(i), &sample(i));
        }
        let out = last.output.unwrap().state;
        let tau = last.torque_nm.unwrap();
        // Patient joint 1 couples to therapist joint 3 (index 2). Not two implementations: the
        // spring law in f64, written out by hand.
        assert!((tau[0] - 10.0 * (out[2] - sample(49)[0])).abs() < 1e-9);
    }

    #[test]
    fn malformed_messages_are_skipped_and_counted() {
        let mut e = engine(Fake::default());
        let s = e.on_message(at(0), &JointState::default());
        assert!(s.malformed.unwrap().contains("no joint names"));
        assert_eq!((e.counters().malformed, e.counters().samples), (1, 0));
    }

    #[test]
    fn faults_hold_then_go_inactive_and_the_window_refills() {
        let mut e = engine(Fake::default());
        for i in 0..WINDOW {
            e.on_sample(at(i), &sample(i));
        }
        let good = e.on_sample(at(50), &sample(50)).output.unwrap();
        e.predictor.nan = true;
        let s = e.on_sample(at(51), &sample(51));
        assert_eq!(s.output.unwrap().state, good.state);
        assert!(s.output.unwrap().held && s.raw.unwrap()[0].is_nan());
        e.predictor.fail = true;
        let s = e.on_sample(at(52), &sample(52));
        assert!(s.output.unwrap().held && s.raw.is_none());
        // Hysteresis: the hold ends after HOLD_CLEAR_SAMPLES good outputs in a row.
        for i in 53..55 {
            let s = e.on_sample(at(i), &sample(i));
            assert!(s.output.unwrap().held, "sample {i}: still holding");
        }
        let s = e.on_sample(at(55), &sample(55));
        assert!(!s.output.unwrap().held, "recovers on the third good output");
        assert_eq!(e.mode(), Mode::Active);
        // A NaN input empties the window: hold while fresh, then inactive until refilled.
        let mut bad = sample(56);
        bad[5] = f64::NAN;
        let s = e.on_sample(at(56), &bad);
        assert!(s.output.unwrap().held && s.torque_nm.is_none());
        let calls = e.predictor.calls;
        let mut i = 57;
        while e.on_sample(at(i), &sample(i)).output.is_some() {
            i += 1;
        }
        assert_eq!(i, 62, "held while the output of sample 55 is at most 20 ms old");
        assert!(!e.mode().is_active());
        assert_eq!(e.mode(), Mode::Fault);
        let refilled = 57 + WINDOW - 1;
        for j in i + 1..refilled {
            assert!(e.on_sample(at(j), &sample(j)).output.is_none());
        }
        assert_eq!(e.predictor.calls, calls, "no model run on a partial window");
        let s = e.on_sample(at(refilled), &sample(refilled));
        assert!(
            !s.output.unwrap().held,
            "predicts again once 50 fresh samples are in"
        );
        assert_eq!(e.counters().nonfinite_input, 1);
        assert_eq!(e.counters().nonfinite_output, 1);
        assert_eq!(e.counters().model_errors, 1);
        assert_eq!(e.counters().fault_events, 1);
    }

    #[test]
    fn silence_goes_stale_and_restarts_the_window() {
        let mut e = engine(Fake::default());
        for i in 0..WINDOW {
            e.on_sample(at(i), &sample(i));
        }
        assert!(!e.tick(at(49) + Duration::from_millis(20)));
        assert!(e.tick(at(49) + Duration::from_millis(21)));
        assert_eq!(e.mode(), Mode::Stale);
        let resume = at(49) + Duration::from_millis(40);
        assert!(e.on_sample(resume, &sample(60)).output.is_none());
        assert_eq!(e.mode(), Mode::Filling);
    }

    fn msg_at(i: usize, stamp_ns: i64, s: &Features64) -> JointState {
        JointState {
            header: crate::msg::Header {
                stamp: Time::from_nanos(stamp_ns),
                frame_id: String::new(),
            },
            name: Vec::new(),
            position: s[..4].to_vec(),
            velocity: s[4..].to_vec(),
            effort: vec![i as f64],
        }
    }

    #[test]
    fn a_backlog_is_entered_whole_and_answered_once() {
        let mut e = engine(Fake::default());
        for i in 0..60 {
            e.enter_sample(at(i), Time::from_nanos(at(i).as_nanos() as i64), &sample(i));
        }
        let s = e.answer(at(59));
        assert_eq!(e.predictor.calls, 1, "one prediction for the newest window");
        assert_eq!(e.counters().skipped, 10, "full windows 49..=58 were superseded");
        assert_eq!(e.predictor.last_window[49 * 8], sample(59)[0] as f32);
        assert_eq!(s.stamp, Time::from_nanos(at(59).as_nanos() as i64));
        assert!(s.output.is_some() && e.mode() == Mode::Active);
        assert_eq!(e.answer(at(59)), Step::default(), "nothing new to answer");
    }

    #[test]
    fn a_1khz_or_500hz_stream_is_resampled_to_the_models_rate() {
        for (period_ns, hz) in [(1_000_000i64, 1000.0), (2_000_000, 500.0)] {
            let mut e = engine(Fake::default());
            let n = 1000;
            let mut outputs = 0;
            for i in 0..n {
                let t = i as i64 * period_ns;
                let now = Duration::from_nanos(t as u64);
                outputs += e.on_message(now, &msg_at(i, t, &sample(i))).output.is_some() as usize;
            }
            assert_eq!(e.input_rate(), InputRate::Resampled, "{hz} Hz");
            assert!((e.input_rate_hz() - hz).abs() < 1.0, "{}", e.input_rate_hz());
            // One output per 3.003 ms of stamps once the window is full.
            let span_ms = (n - 1) as f64 * period_ns as f64 / 1e6;
            let grid = (span_ms / 3.003003) as usize;
            assert!(
                outputs + WINDOW >= grid - 4 && outputs + WINDOW <= grid + 4,
                "{hz} Hz: {outputs} outputs"
            );
            assert_eq!(e.predictor.calls, outputs);
            assert_eq!(e.fault(), None);
        }
    }

    #[test]
    fn a_slow_stream_is_refused_and_a_repeated_stamp_skipped() {
        let mut e = engine(Fake::default());
        for i in 0..200 {
            let t = i as i64 * 4_000_000;
            let s = e.on_message(Duration::from_nanos(t as u64), &msg_at(i, t, &sample(i)));
            assert!(s.output.is_none(), "250 Hz: nothing is published");
        }
        assert_eq!(e.input_rate(), InputRate::Refused);
        assert_eq!((e.mode(), e.fault()), (Mode::Fault, Some(Fault::InputRate)));
        assert!(e.counters().rate_refused > 150);
        let mut e = engine(Fake::default());
        for i in 0..WINDOW {
            e.on_sample(at(i), &sample(i));
        }
        // A repeated stamp is not a new sample: skipped and counted, no hold.
        let t = at(49).as_nanos() as i64;
        let s = e.on_message(at(50), &msg_at(50, t, &sample(50)));
        assert_eq!(s.output, None);
        assert_eq!(
            (e.mode(), e.fault(), e.counters().stamp_errors),
            (Mode::Active, None, 1)
        );
        let s = e.on_message(at(51), &msg_at(51, at(51).as_nanos() as i64, &sample(51)));
        assert!(!s.output.unwrap().held, "the next real sample is answered fresh");
        // Nothing but repeats for the stale timeout: a fault that says so.
        for k in 1..=8 {
            e.on_message(at(51 + k), &msg_at(51, at(51).as_nanos() as i64, &sample(51)));
            e.tick(at(51 + k));
        }
        assert_eq!((e.mode(), e.fault()), (Mode::Fault, Some(Fault::InputStamp)));
        assert_eq!(e.counters().stale_events, 0);
    }
}
