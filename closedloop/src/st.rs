//! The Synthetic Therapist as a closed-loop controller: each patient sample that reaches the
//! robot goes into the node's own engine (input checks, window, native kernel, guard,
//! horizon) as a `JointState`, and the engine's latest guarded output is the anchor of every
//! spring until the next one.

use dyad_formats::ros2::JOINT_NAMES;
use dyad_kernel::NativeLstm;
use dyad_node::msg::{Header, JointState, Time};
use dyad_node::{Engine, Layout, NodeError, Params, Predictor};
use dyad_sim::closed_loop::{Controller, Sample, Stream};
use dyad_sim::dual::Dual;
use dyad_sim::physics::JointStep;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

/// The fold's kernel, or the same kernel with every output's sign flipped: a deliberately
/// wrong model, for the guard to contain.
pub struct Kernel {
    pub native: NativeLstm,
    pub flipped: bool,
}

impl Predictor for Kernel {
    fn predict(&mut self, window: &[f32]) -> Result<Vec<f32>, String> {
        let mut y = self.native.predict(window)?;
        self.flip(&mut y);
        Ok(y)
    }

    fn predict_row_into(
        &mut self,
        window: &[f32],
        row: usize,
        out: &mut [f32; 8],
    ) -> Option<Result<(), String>> {
        let r = self.native.predict_row_into(window, row, out)?;
        self.flip(out);
        Some(r)
    }

    fn predict_rows_into(
        &mut self,
        window: &[f32],
        first: usize,
        out: &mut [f32],
    ) -> Option<Result<(), String>> {
        let r = self.native.predict_rows_into(window, first, out)?;
        self.flip(out);
        Some(r)
    }

    fn kernel(&self) -> String {
        self.native.kernel()
    }
}

impl Kernel {
    fn flip(&self, y: &mut [f32]) {
        if self.flipped {
            y.iter_mut().for_each(|v| *v = -*v);
        }
    }
}

/// The node's engine as a controller: on a fold's [`Kernel`], or on whatever a bundle's
/// engine runs (`dyad_node::Bundle::into_engine`, as the software-in-the-loop trial replays).
pub struct SyntheticTherapist<P = Kernel> {
    engine: Engine<P>,
    /// The latest guarded therapist state: positions then velocities, therapist joint order.
    anchor: Option<[f64; 8]>,
    msg: JointState,
    limits: dyad_node::Limits,
    /// Stamps (µs) to answer; any other sample only enters the window ([`Self::answer_only`]).
    answer_only: Option<BTreeSet<i64>>,
}

impl SyntheticTherapist {
    /// The node's engine on `kernel` with its default parameters at `horizon`, for a model
    /// whose output row `newest_row` predicts the newest input's time, at `rate_hz`.
    pub fn new(
        kernel: Kernel,
        newest_row: usize,
        rate_hz: f64,
        horizon: usize,
    ) -> Result<SyntheticTherapist, NodeError> {
        let layout = Layout {
            joints: JOINT_NAMES.map(String::from),
            rate_hz,
            newest_output_row: newest_row,
            max_future_distance: (dyad_kernel::STEPS - 1 - newest_row).min(dyad_node::MAX_FUTURE_DISTANCE),
        };
        let params = Params {
            future_distance: horizon,
            ..Params::default()
        };
        let valid = params.validate(&layout)?;
        Ok(SyntheticTherapist::from_engine(
            Engine::new(kernel, layout, &valid),
            valid.limits.clone(),
        ))
    }
}

impl<P: Predictor> SyntheticTherapist<P> {
    /// `engine` made under parameters whose guard holds `limits`.
    pub fn from_engine(engine: Engine<P>, limits: dyad_node::Limits) -> SyntheticTherapist<P> {
        SyntheticTherapist {
            limits,
            engine,
            anchor: None,
            answer_only: None,
            msg: patient_msg(),
        }
    }

    /// The guard's limits: every anchor stays within their position range.
    pub fn limits(&self) -> &dyad_node::Limits {
        &self.limits
    }

    /// As the node's driver does when a newer sample is already waiting: once the first
    /// output is out, a sample whose stamp (µs) is not among `stamps` enters the window but is
    /// not answered. The software-in-the-loop replay answers what the node answered.
    pub fn answer_only(mut self, stamps: BTreeSet<i64>) -> Self {
        self.answer_only = Some(stamps);
        self
    }

    /// A patient's output correction (`affine`, `offset`), applied as the node applies it.
    pub fn set_correction(&mut self, c: dyad_calibration::Correction) {
        self.engine.set_correction(Some(c));
    }
}

impl<P: Predictor> Controller for SyntheticTherapist<P> {
    fn on_sample(&mut self, s: &Sample, _: &Stream) {
        self.msg.header.stamp = Time::from_nanos((s.stamp_s * 1e9).round() as i64);
        self.msg.position.copy_from_slice(&s.position);
        self.msg.velocity.copy_from_slice(&s.velocity);
        let now = Duration::from_secs_f64(s.arrived_s.max(0.0));
        let stamp_us = s.stamp_us();
        let superseded = self
            .answer_only
            .as_ref()
            .is_some_and(|only| self.anchor.is_some() && !only.contains(&stamp_us));
        if superseded {
            self.engine.enter(now, &self.msg);
            return;
        }
        let step = self.engine.on_message(now, &self.msg);
        if let Some(out) = step.output {
            self.anchor = Some(out.state);
        }
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        anchor_of(self.anchor.as_ref(), s, stream)
    }

    fn events(&self) -> BTreeMap<String, u64> {
        let c = self.engine.counters();
        BTreeMap::from([
            ("predictions".into(), c.predictions),
            ("held".into(), c.held),
            ("clamped_limit".into(), c.clamped_limit),
            ("clamped_step".into(), c.clamped_step),
            ("stale_events".into(), c.stale_events),
            ("fault_events".into(), c.fault_events),
            ("nonfinite_input".into(), c.nonfinite_input),
            ("rate_refused".into(), c.rate_refused),
            ("stamp_errors".into(), c.stamp_errors),
        ])
    }
}

/// The anchor of `s`'s spring given the node's latest guarded output (positions then
/// velocities, therapist joint order). Before its first output the exoskeleton holds the
/// spring at the patient's own last sample: no pull.
pub fn anchor_of(latest: Option<&[f64; 8]>, s: &JointStep, stream: &Stream) -> Dual {
    match (latest, stream.latest()) {
        (Some(a), _) => Dual::new(a[s.q], a[4 + s.q]),
        (None, Some(l)) => Dual::new(l.position[s.p], l.velocity[s.p]),
        (None, None) => s.intent,
    }
}

/// A patient sample's JointState in the exoskeleton's joint order, zeroed, to be filled in
/// place per sample.
pub fn patient_msg() -> JointState {
    JointState {
        header: Header::default(),
        name: JOINT_NAMES.map(String::from).to_vec(),
        position: vec![0.0; 4],
        velocity: vec![0.0; 4],
        effort: Vec::new(),
    }
}
