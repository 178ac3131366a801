//! One sample in, at most one prediction out: the window, the model and the safety guard,
//! with no DDS in sight, so the ROS 2 node and replay run the very same logic.

use crate::bundle::Layout;
use crate::decode::{Features64, JointMap};
use crate::error::NodeError;
use crate::guard::{Counters, Fault, Guard, Mode, Output, State8};
use crate::msg::JointState;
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

impl Predictor for Modules {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        match &mut self.native {
            Some(k) => k.forward(window).map_err(|e| e.to_string()),
            None => self.window.predict(window),
        }
    }

    fn predict_row(&mut self, window: &[f32], row: usize) -> Option<Result<Vec<f32>, String>> {
        if let Some(k) = &mut self.native {
            let mut out = [0.0f32; FEATURES];
            return Some(
                k.row_into(window, row, &mut out)
                    .map(|()| out.to_vec())
                    .map_err(|e| e.to_string()),
            );
        }
        let model = self.rows.get(&row)?;
        Some(
            Window::new(window.to_vec())
                .and_then(|w| model.forward_row(&w))
                .map(|r| r.values)
                .map_err(|e| e.to_string()),
        )
    }

    fn kernel(&self) -> String {
        match &self.native {
            Some(k) => format!("native ({})", k.isa().name()),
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

    fn kernel(&self) -> String {
        (**self).kernel()
    }
}

/// What one message led to.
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
}

pub struct Engine<P> {
    predictor: P,
    layout: Layout,
    joints: JointMap,
    guard: Guard,
    ring: Ring,
    window: Vec<f32>,
    future_distance: usize,
    torque: Option<SpringDamper>,
}

impl<P: Predictor> Engine<P> {
    pub fn new(predictor: P, layout: Layout, valid: &Valid) -> Engine<P> {
        Engine {
            predictor,
            joints: JointMap::new(layout.joints.clone()),
            layout,
            guard: Guard::new(valid.limits.clone(), valid.stale_timeout),
            ring: Ring::default(),
            window: Vec::with_capacity(WINDOW * FEATURES),
            future_distance: valid.params.future_distance,
            torque: valid.torque.clone(),
        }
    }

    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// What computes the predictions ("native (avx2+fma)", "torchscript", ...).
    pub fn kernel(&self) -> String {
        self.predictor.kernel()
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

    pub fn on_message(&mut self, now: Duration, msg: &JointState) -> Step {
        match self.joints.features(msg) {
            Ok(features) => self.on_sample(now, &features),
            Err(why) => {
                self.guard.malformed();
                Step {
                    malformed: Some(why),
                    ..Step::default()
                }
            }
        }
    }

    pub fn on_sample(&mut self, now: Duration, features: &Features64) -> Step {
        let before = self.guard.mode();
        let mut step = Step::default();
        let finite = features.iter().all(|v| v.is_finite());
        match self.guard.sample(now, finite) {
            crate::guard::Verdict::Reject => {
                self.ring.clear();
                step.output = self.guard.held(now);
            }
            crate::guard::Verdict::Use { restart } => {
                if restart {
                    self.ring.clear();
                }
                self.ring.push(features.map(|v| v as f32));
                if self.ring.window_into(&mut self.window).is_none() {
                    step.output = self.guard.filling(now);
                } else {
                    let raw = self.run_model();
                    step.raw = raw.ok();
                    step.output = self.guard.output(now, raw);
                }
            }
        }
        if let (Some(law), Some(out)) = (&self.torque, &step.output) {
            if finite {
                step.torque_nm = Some(law.patient_torque_nm(features, &out.state));
            }
        }
        step.mode_changed = self.guard.mode() != before;
        step
    }

    /// Applies the stale timeout; true when the mode changed.
    pub fn tick(&mut self, now: Duration) -> bool {
        let changed = self.guard.tick(now);
        if self.guard.mode() == Mode::Stale {
            self.ring.clear();
        }
        changed
    }

    fn run_model(&mut self) -> Result<State8, Fault> {
        let row = self.layout.row(self.future_distance);
        if let Some(out) = self.predictor.predict_row(&self.window, row) {
            let values = out.map_err(|_| Fault::ModelError)?;
            if values.len() != FEATURES {
                return Err(Fault::ModelError);
            }
            return Ok(std::array::from_fn(|i| values[i] as f64));
        }
        let out = self
            .predictor
            .predict(&self.window)
            .map_err(|_| Fault::ModelError)?;
        let values = out
            .get(row * FEATURES..(row + 1) * FEATURES)
            .ok_or(Fault::ModelError)?;
        Ok(std::array::from_fn(|i| values[i] as f64))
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

    fn engine(fake: Fake) -> Engine<Fake> {
        let layout = Layout::authors(-24).unwrap();
        let mut p = Params::default();
        p.limits.max_step_rad = 1.0;
        p.limits.max_step_rad_s = 10.0;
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
        let s = e.on_sample(at(53), &sample(53));
        assert!(!s.output.unwrap().held, "recovers on the next good output");
        // A NaN input empties the window: hold while fresh, then inactive until refilled.
        let mut bad = sample(54);
        bad[5] = f64::NAN;
        let s = e.on_sample(at(54), &bad);
        assert!(s.output.unwrap().held && s.torque_nm.is_none());
        let calls = e.predictor.calls;
        let mut i = 55;
        while e.on_sample(at(i), &sample(i)).output.is_some() {
            i += 1;
        }
        assert_eq!(i, 60, "held while the output of sample 53 is at most 20 ms old");
        assert!(!e.mode().is_active());
        let refilled = 55 + WINDOW - 1;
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
}
