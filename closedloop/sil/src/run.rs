//! The trial over DDS, then the same trial in process twice: replaying the measured arrivals,
//! and with the closedloop stage's latency model.

use crate::report::{patient_rms_deg, SilReport, Spread};
use crate::{node_engine, replay_arrivals, Link, NodeArgs, Remote, SilError, SilTrial, Timing};
use dyad_closedloop::SyntheticTherapist;
use dyad_node::Recorder;
use dyad_sim::closed_loop::{closed_loop, Controller, Latency, Sample, Stream};
use dyad_sim::dual::Dual;
use dyad_sim::physics::{Grid, JointStep};
use dyad_sim::trial::trial_metrics;
use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

/// How long answers still in flight are waited for once the trial is over.
const DRAIN: Duration = Duration::from_millis(500);

/// Walks `trial` in real time with the node behind `link` as the Synthetic Therapist;
/// `progress` hears the trial time every 5 s.
pub fn walk(
    trial: &SilTrial,
    link: &Link,
    recorder: Option<&mut Recorder>,
    progress: &dyn Fn(f64),
) -> (Grid, Timing, Option<String>) {
    let mut remote = Remote::new(link, recorder, progress);
    let grid = closed_loop(
        trial.seed,
        &trial.profile,
        &trial.plan,
        Latency::Immediate,
        &mut remote,
    );
    let end = grid.points.len() as f64 * 1e-3;
    remote.drain(end, DRAIN);
    (grid, remote.timing, remote.record_error)
}

/// Records how late each sample reached the controller it wraps.
struct Timed<'c> {
    inner: &'c mut dyn Controller,
    latency_s: Vec<f64>,
}

impl Controller for Timed<'_> {
    fn on_sample(&mut self, s: &Sample, stream: &Stream) {
        self.latency_s.push(s.arrived_s - s.taken_s);
        self.inner.on_sample(s, stream);
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        self.inner.anchor(s, stream)
    }
}

/// The in-process engine on the other side of the springs, fed each sample at the grid time
/// the node's answer to it was read in the DDS trial ([`replay_arrivals`]). The samples reach
/// the exoskeleton's stream as they did there (at once): only the engine waits.
struct Delayed<C> {
    inner: C,
    due_s: BTreeMap<i64, f64>,
    queue: VecDeque<(f64, Sample)>,
}

impl<C: Controller> Controller for Delayed<C> {
    fn advance(&mut self, tau: f64) {
        self.inner.advance(tau);
        while self.queue.front().is_some_and(|(due, _)| *due <= tau) {
            let (due, mut s) = self.queue.pop_front().expect("a queued sample");
            s.arrived_s = due;
            // The stream is not read past the first output, and before it the answers'
            // stream is the one the samples went into at once.
            self.inner.on_sample(&s, &Stream::default());
        }
    }

    fn on_sample(&mut self, s: &Sample, _: &Stream) {
        let us = (s.stamp_s * 1e6).round() as i64;
        let due = self.due_s.get(&us).copied().unwrap_or(s.arrived_s);
        self.queue.push_back((due.max(s.arrived_s), *s));
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        self.inner.anchor(s, stream)
    }

    fn events(&self) -> BTreeMap<String, u64> {
        self.inner.events()
    }
}

/// The DDS trial's `grid` and `timing` beside its in-process replay and the in-process trial
/// of the stage's latency model (`compute_latency_ms`), all against the human's trial.
pub fn compare(
    trial: &SilTrial,
    node: (&NodeArgs, &[String]),
    (grid, timing): (&Grid, &Timing),
    compute_latency_ms: f64,
) -> Result<SilReport, SilError> {
    let st = || -> Result<_, SilError> {
        let (engine, valid) = node_engine(node.0)?;
        Ok(SyntheticTherapist::from_engine(engine, valid.limits.clone()))
    };
    let mut delayed = Delayed {
        inner: st()?.answer_only(timing.answered.keys().copied().collect()),
        due_s: replay_arrivals(timing),
        queue: VecDeque::new(),
    };
    let replay = closed_loop(
        trial.seed,
        &trial.profile,
        &trial.plan,
        Latency::Immediate,
        &mut delayed,
    );
    let replayed_st = delayed.inner;
    let mut in_process_st = st()?;
    let mut timed = Timed {
        inner: &mut in_process_st,
        latency_s: Vec::new(),
    };
    let modelled = Latency::Modelled {
        compute_s: compute_latency_ms * 1e-3,
    };
    let in_process = closed_loop(trial.seed, &trial.profile, &trial.plan, modelled, &mut timed);
    let modelled_latency = Spread::of(timed.latency_s);
    let (loop_latency, transport, unanswered) = SilReport::latencies(timing);
    let metrics = |g: &Grid| trial_metrics(&trial.profile, &trial.plan, g, &trial.human);
    Ok(SilReport {
        patient: trial.patient.clone(),
        session: trial.session,
        seed: trial.seed,
        seconds: trial.seconds,
        node_args: node.1.to_vec(),
        samples_sent: timing.sent.len(),
        samples_answered: timing.answered.len(),
        unanswered,
        loop_latency,
        transport,
        modelled_latency,
        late_steps: timing.late_steps,
        max_behind_ms: timing.max_behind_s * 1e3,
        publish_errors: timing.publish_errors,
        node_status: timing.node_status.clone(),
        replay_events: replayed_st.events(),
        sil: metrics(grid),
        replay: metrics(&replay),
        in_process: metrics(&in_process),
        sil_vs_replay_deg: patient_rms_deg(grid, &replay),
        same_anchor_until_s: first_difference_s(grid, &replay),
        sil_vs_in_process_deg: patient_rms_deg(grid, &in_process),
        record_error: None,
    })
}

/// The first grid time at which the two trials' anchors differ (the end when they never do).
fn first_difference_s(a: &Grid, b: &Grid) -> f64 {
    let j = a
        .points
        .iter()
        .zip(&b.points)
        .position(|(x, y)| x.therapist != y.therapist)
        .unwrap_or(a.points.len().min(b.points.len()));
    j as f64 / dyad_sim::physics::GRID_HZ
}
