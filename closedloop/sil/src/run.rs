//! The trial over DDS, then the same trial in process twice: replaying the measured arrivals,
//! and with the closedloop stage's latency model.

use crate::report::{patient_rms_deg, SilReport, Spread};
use crate::{node_engine, replay_arrivals, Link, NodeArgs, Remote, SilError, SilTrial, Timing};
use dyad_closedloop::SyntheticTherapist;
use dyad_node::Recorder;
use dyad_sim::closed_loop::{closed_loop, Controller, Exoskeleton, Latency, Sample, Stream};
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
    let exo = Exoskeleton::new(Latency::Immediate, trial.actuator_bandwidth_hz);
    let grid = closed_loop(trial.seed, (&trial.profile, &trial.plan), exo, &mut remote);
    let end = grid.points.len() as f64 * 1e-3;
    remote.drain(end, DRAIN);
    (grid, remote.timing, remote.record_error)
}

/// Records how late (true time taken → grid time delivered) each sample reached the
/// controller it wraps.
struct Timed<'c> {
    inner: &'c mut dyn Controller,
    tau: f64,
    latency_s: Vec<f64>,
}

impl Controller for Timed<'_> {
    fn advance(&mut self, tau: f64) {
        self.tau = tau;
        self.inner.advance(tau);
    }

    fn on_sample(&mut self, s: &Sample, stream: &Stream) {
        self.latency_s.push(self.tau - s.taken_s);
        self.inner.on_sample(s, stream);
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        self.inner.anchor(s, stream)
    }
}

/// When a [`Delayed`] controller takes each sample.
enum Due {
    /// At the grid time recorded for its stamp (µs).
    Recorded(BTreeMap<i64, f64>),
    /// This long after it reached the exoskeleton's stream, s.
    After(f64),
}

/// The in-process engine on the other side of the springs, fed each sample late: at the
/// grid time the node's answer to it was read in the DDS trial ([`replay_arrivals`]), or a
/// fixed time after it was taken. The samples reach the exoskeleton's stream at once, as in
/// the DDS trial: only the engine waits.
struct Delayed<C> {
    inner: C,
    due: Due,
    tau: f64,
    queue: VecDeque<(f64, Sample)>,
}

impl<C: Controller> Delayed<C> {
    fn new(inner: C, due: Due) -> Delayed<C> {
        Delayed {
            inner,
            due,
            tau: 0.0,
            queue: VecDeque::new(),
        }
    }
}

impl<C: Controller> Controller for Delayed<C> {
    fn advance(&mut self, tau: f64) {
        self.tau = tau;
        self.inner.advance(tau);
        while self.queue.front().is_some_and(|(due, _)| *due <= tau) {
            let (due, mut s) = self.queue.pop_front().expect("a queued sample");
            s.arrived_s = due;
            // The engine reads no stream; the anchor before its first output reads the
            // exoskeleton's, which [`Controller::anchor`] is given.
            self.inner.on_sample(&s, &Stream::default());
        }
    }

    fn on_sample(&mut self, s: &Sample, _: &Stream) {
        let due = match &self.due {
            Due::Recorded(at) => at.get(&s.stamp_us()).copied().unwrap_or(self.tau),
            Due::After(delay_s) => self.tau + delay_s,
        };
        self.queue.push_back((due.max(self.tau), *s));
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        self.inner.anchor(s, stream)
    }

    fn events(&self) -> BTreeMap<String, u64> {
        self.inner.events()
    }
}

/// The DDS trial's `grid` and `timing` beside three in-process trials of the node's engine:
/// replaying the measured arrivals, at the measured median transport latency, and with the
/// closedloop stage's latency model (`compute_latency_ms`); all against the human's trial.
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
    let in_process_trial = |latency: Latency, c: &mut dyn Controller| {
        let exo = Exoskeleton::new(latency, trial.actuator_bandwidth_hz);
        closed_loop(trial.seed, (&trial.profile, &trial.plan), exo, c)
    };
    let answered = timing.answered.keys().copied().collect();
    let mut replayed = Delayed::new(
        st()?.answer_only(answered),
        Due::Recorded(replay_arrivals(timing)),
    );
    let replay = in_process_trial(Latency::Immediate, &mut replayed);
    let (loop_latency, transport, unanswered) = SilReport::latencies(timing);
    let mut at_median = Delayed::new(st()?, Due::After(transport.median_ms * 1e-3));
    let median = in_process_trial(Latency::Immediate, &mut at_median);
    let mut in_process_st = st()?;
    let mut timed = Timed {
        inner: &mut in_process_st,
        tau: 0.0,
        latency_s: Vec::new(),
    };
    let modelled = Latency::Modelled {
        compute_s: compute_latency_ms * 1e-3,
    };
    let in_process = in_process_trial(modelled, &mut timed);
    let modelled_latency = Spread::of(timed.latency_s);
    let metrics = |g: &Grid| trial_metrics(&trial.profile, &trial.plan, g, &trial.human);
    Ok(SilReport {
        patient: trial.patient.clone(),
        session: trial.session,
        seed: trial.seed,
        seconds: trial.seconds,
        actuator_bandwidth_hz: trial.actuator_bandwidth_hz,
        compute_latency_ms,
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
        replay_events: replayed.events(),
        sil: metrics(grid),
        replay: metrics(&replay),
        at_median_latency: metrics(&median),
        in_process: metrics(&in_process),
        sil_vs_replay_deg: patient_rms_deg(grid, &replay),
        same_anchor_until_s: first_difference_s(grid, &replay),
        sil_vs_median_latency_deg: patient_rms_deg(grid, &median),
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
