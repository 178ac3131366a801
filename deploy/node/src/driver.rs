//! The node's engine thread without DDS: takes what the reader thread queued (a
//! [`Mailbox`](crate::mailbox::Mailbox) of [`Arrival`]s), enters it all into the [`Engine`],
//! answers the newest window state once, and fills in the messages to publish — the
//! prediction, the torque and the status — in place, so that none of it allocates per message
//! after start-up ([`Shared`]). `node.rs` adds only the DDS calls; the fault campaign and the
//! allocation test drive this very code.

use crate::clock::SimClock;
use crate::engine::{Engine, Predictor, Step};
use crate::latency::{Latencies, Summary};
use crate::mailbox::Taken;
use crate::msg::{self, DiagnosticArray, DiagnosticStatus, JointState, JointTrajectory, Shared, Time};
use crate::status::{Extra, Identity, StatusBuilder};
use crate::trajectory::TrajectoryBuilder;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Latencies the status topic summarises.
const STATUS_WINDOW: usize = 1000;

/// A sample as the reader thread took it from DDS, stamped on arrival.
#[derive(Clone, Debug)]
pub struct Arrival {
    pub at: Instant,
    pub msg: JointState,
}

/// What one batch led to: the messages to publish now.
#[derive(Debug, Default)]
pub struct Answer {
    pub prediction: Option<Shared<JointState>>,
    pub torque: Option<Shared<JointState>>,
    pub step: Step,
    /// Arrival of the sample answered.
    pub arrived: Option<Instant>,
    /// The mode or the horizon changed: publish a status now.
    pub changed: bool,
}

pub struct Driver<P> {
    engine: Engine<P>,
    start: Instant,
    prediction: Arc<JointState>,
    torque: Arc<JointState>,
    trajectory: Option<TrajectoryBuilder>,
    /// The last output published, for its trajectory ([`Driver::trajectory`]).
    published: Option<(Time, crate::guard::Output)>,
    status: StatusBuilder,
    latencies: Latencies,
    dropped: u64,
    publish_errors: u64,
    /// Under `use_sim_time`, the engine's clock (arrivals still time the latency).
    sim: Option<Arc<SimClock>>,
}

impl<P: Predictor> Driver<P> {
    /// `start` is the engine's time zero (arrivals are measured from it); `identity` names the
    /// node and its model in the status. A trajectory is made when `publish_trajectory` is on.
    pub fn new(engine: Engine<P>, start: Instant, identity: impl Into<Identity>) -> Driver<P> {
        let identity = identity.into();
        let joints = engine.layout().joints.clone();
        let period = Duration::from_secs_f64(1.0 / engine.layout().rate_hz);
        let mut prediction = msg::prediction_msg(Time::default(), &joints, &[0.0; 8]);
        prediction.header.frame_id.reserve(16);
        let torque = msg::torque_msg(Time::default(), &joints, &[0.0; 4]);
        let trajectory = engine
            .trajectory_enabled()
            .then(|| TrajectoryBuilder::new(engine.layout()));
        Driver {
            status: StatusBuilder::new(engine.kernel(), &identity, STATUS_WINDOW),
            trajectory,
            published: None,
            engine,
            start,
            prediction: Arc::new(prediction),
            torque: Arc::new(torque),
            latencies: Latencies::new(STATUS_WINDOW, period),
            dropped: 0,
            publish_errors: 0,
            sim: None,
        }
    }

    /// Runs the engine on `/clock` instead of the arrival times (`use_sim_time`).
    pub fn use_sim_clock(&mut self, clock: Arc<SimClock>) {
        self.sim = Some(clock);
    }

    /// The engine's time of `at`: since start, or the simulated time now.
    fn engine_time(&self, at: Instant) -> Duration {
        match &self.sim {
            Some(c) => c.elapsed(),
            None => at.saturating_duration_since(self.start),
        }
    }

    pub fn engine(&self) -> &Engine<P> {
        &self.engine
    }

    pub fn engine_mut(&mut self) -> &mut Engine<P> {
        &mut self.engine
    }

    pub fn latencies(&self) -> &Latencies {
        &self.latencies
    }

    pub fn latency(&self) -> Summary {
        self.latencies.recent()
    }

    /// Samples the input queue dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    pub fn publish_errors(&self) -> u64 {
        self.publish_errors
    }

    pub fn note_publish_errors(&mut self, n: u64) {
        self.publish_errors += n;
    }

    /// Enters every arrival in `batch` (oldest first, emptying it) and answers the newest
    /// window state once; `taken` is what the mailbox reported with it, `future_distance`
    /// the horizon wanted now (the ROS 2 parameter).
    pub fn handle(&mut self, batch: &mut VecDeque<Arrival>, taken: Taken, future_distance: usize) -> Answer {
        let mut answer = Answer::default();
        self.dropped = taken.dropped;
        for _ in 0..taken.undecodable {
            self.engine.note_malformed();
        }
        if future_distance != self.engine.future_distance() {
            // Range-checked by the parameter validator; a refused value keeps the horizon.
            answer.changed |= self.engine.set_future_distance(future_distance).is_ok();
        }
        let mut newest = None;
        let mut malformed = None;
        while let Some(a) = batch.pop_front() {
            let now = self.engine_time(a.at);
            malformed = self.engine.enter(now, &a.msg).or(malformed);
            newest = Some(a.at);
        }
        let Some(at) = newest else {
            return answer;
        };
        let step = self.engine.answer(self.engine_time(at));
        answer.changed |= step.mode_changed;
        if let Some(out) = &step.output {
            msg::set_prediction(Arc::make_mut(&mut self.prediction), step.stamp, out);
            answer.prediction = Some(Shared(Arc::clone(&self.prediction)));
            self.published = Some((step.stamp, *out));
            if let Some(tau) = &step.torque_nm {
                msg::set_torque(Arc::make_mut(&mut self.torque), step.stamp, tau);
                answer.torque = Some(Shared(Arc::clone(&self.torque)));
            }
            answer.arrived = Some(at);
        }
        answer.step = step;
        answer.step.malformed = malformed;
        answer
    }

    /// The trajectory of the output [`Driver::handle`] just answered, when `publish_trajectory`
    /// is on: asked for after the prediction is published, because the rows after the horizon
    /// take as long again to compute. `None` when that answer published nothing.
    pub fn trajectory(&mut self) -> Option<Shared<JointTrajectory>> {
        let (stamp, out) = self.published.take()?;
        let builder = self.trajectory.as_mut()?;
        let future_distance = self.engine.future_distance();
        let rows = self.engine.trajectory_rows();
        Some(builder.update(stamp, future_distance, &out, rows))
    }

    /// Message in → prediction published, for the status and the report.
    pub fn record_latency(&mut self, latency: Duration) {
        self.latencies.record(latency);
    }

    /// The stale watchdog; true when the mode changed.
    pub fn tick(&mut self, now: Instant) -> bool {
        self.engine.tick(self.engine_time(now))
    }

    /// The status message now (rewritten in place).
    pub fn status(&mut self) -> Shared<DiagnosticStatus> {
        let extra = Extra {
            dropped: self.dropped,
            publish_errors: self.publish_errors,
        };
        self.status.update(&self.engine, &self.latencies, extra)
    }

    /// The last [`Driver::status`] as the `/diagnostics` array stamped `stamp` (rewritten in
    /// place).
    pub fn diagnostics(&mut self, stamp: Time) -> Shared<DiagnosticArray> {
        self.status.diagnostics(stamp)
    }

    pub fn into_engine(self) -> Engine<P> {
        self.engine
    }
}
