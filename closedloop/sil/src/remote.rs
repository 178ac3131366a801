//! The node on the other side of the springs, over DDS and on the wall clock.

use crate::Link;
use dyad_node::msg::{DiagnosticStatus, JointState, Time};
use dyad_node::Recorder;
use dyad_sim::closed_loop::{Controller, Sample, Stream};
use dyad_sim::dual::Dual;
use dyad_sim::physics::JointStep;
use std::collections::BTreeMap;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// A grid step later than this behind its wall-clock time counts as late.
const LATE_S: f64 = 1e-3;

/// When things happened, for the report and the replay.
#[derive(Clone, Debug, Default)]
pub struct Timing {
    /// Every sample published, in order: its stamp (µs), true time taken and wall time
    /// published (s since the trial's start).
    pub sent: Vec<(i64, f64, f64)>,
    /// Per stamp answered: the grid time its first answer was read, and the wall time (s since
    /// the trial's start) it was taken off DDS.
    pub answered: BTreeMap<i64, (f64, f64)>,
    /// Grid steps that began more than 1 ms after their wall-clock time, and the most behind.
    pub late_steps: u64,
    pub max_behind_s: f64,
    pub publish_errors: u64,
    /// The node's last status: its counters by name.
    pub node_status: BTreeMap<String, String>,
}

impl Timing {
    /// The index in `sent` of the first sample the node answered (its window was the first
    /// full one); `None` when it answered none.
    pub fn first_answered(&self) -> Option<usize> {
        self.sent
            .iter()
            .position(|(us, ..)| self.answered.contains_key(us))
    }
}

/// A [`Controller`] that is the node: samples go out on DDS, answers come back.
pub struct Remote<'a> {
    link: &'a Link,
    recorder: Option<&'a mut Recorder>,
    progress: &'a dyn Fn(f64),
    start: Option<Instant>,
    next_progress_s: f64,
    msg: JointState,
    anchor: Option<[f64; 8]>,
    pub timing: Timing,
    /// The first recording error (the trial goes on; the report says it).
    pub record_error: Option<String>,
}

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn stamp_us(t: Time) -> i64 {
    (t.as_nanos() as f64 / 1e3).round() as i64
}

impl<'a> Remote<'a> {
    /// `progress` hears the trial time every 5 s.
    pub fn new(link: &'a Link, recorder: Option<&'a mut Recorder>, progress: &'a dyn Fn(f64)) -> Remote<'a> {
        Remote {
            link,
            recorder,
            progress,
            start: None,
            next_progress_s: 5.0,
            msg: dyad_closedloop::patient_msg(),
            anchor: None,
            timing: Timing::default(),
            record_error: None,
        }
    }

    fn since_start(&self) -> f64 {
        self.start.map_or(0.0, |s| s.elapsed().as_secs_f64())
    }

    fn record(&mut self, topic: &str, m: &JointState) {
        if let Some(r) = self.recorder.as_deref_mut() {
            if let Err(e) = r.joint_state(topic, wall_ns(), m) {
                self.record_error.get_or_insert(e.to_string());
            }
        }
    }

    /// Everything the node sent since the last grid step.
    fn take_answers(&mut self, tau: f64) {
        while let Ok(Some((m, _))) = self.link.output.take() {
            let at = self.since_start();
            if m.position.len() == 4 && m.velocity.len() == 4 {
                let mut a = [0.0; 8];
                a[..4].copy_from_slice(&m.position);
                a[4..].copy_from_slice(&m.velocity);
                self.anchor = Some(a);
                self.timing
                    .answered
                    .entry(stamp_us(m.header.stamp))
                    .or_insert((tau, at));
            }
            let topic = self.link.output_topic.clone();
            self.record(&topic, &m);
        }
        while let Ok(Some((s, _))) = self.link.status.take() {
            self.note_status(&s);
        }
    }

    fn note_status(&mut self, s: &DiagnosticStatus) {
        self.timing.node_status = s
            .values
            .iter()
            .map(|kv| (kv.key.clone(), kv.value.clone()))
            .collect();
    }

    /// Reads the answers and statuses still in flight once the trial is over.
    pub fn drain(&mut self, tau: f64, wait: Duration) {
        let until = Instant::now() + wait;
        while Instant::now() < until {
            self.take_answers(tau);
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Controller for Remote<'_> {
    fn advance(&mut self, tau: f64) {
        let start = *self.start.get_or_insert_with(Instant::now);
        let due = start + Duration::from_secs_f64(tau);
        match due.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => {
                let behind = start.elapsed().as_secs_f64() - tau;
                self.timing.late_steps += (behind > LATE_S) as u64;
                self.timing.max_behind_s = self.timing.max_behind_s.max(behind);
            }
        }
        if tau >= self.next_progress_s {
            (self.progress)(tau);
            self.next_progress_s += 5.0;
        }
        self.take_answers(tau);
    }

    fn on_sample(&mut self, s: &Sample, _: &Stream) {
        let us = s.stamp_us();
        self.msg.header.stamp = Time::from_nanos(us * 1000);
        self.msg.position.copy_from_slice(&s.position);
        self.msg.velocity.copy_from_slice(&s.velocity);
        let sent_s = self.since_start();
        self.timing.publish_errors += self.link.input.publish(self.msg.clone()).is_err() as u64;
        self.timing.sent.push((us, s.taken_s, sent_s));
        let (topic, m) = (self.link.input_topic.clone(), self.msg.clone());
        self.record(&topic, &m);
    }

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        dyad_closedloop::anchor_of(self.anchor.as_ref(), s, stream)
    }
}
