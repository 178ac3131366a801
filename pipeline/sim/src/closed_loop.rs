//! The session with the human therapist replaced by a robot controller (issue 22): the loop
//! the Synthetic Therapist closes on the robot.
//!
//! The patient's side is the open-loop simulator's, unchanged: the same intent (gait, impairment,
//! abnormal strides, stride-to-stride variation, posture drift), the same springs (the block's
//! K_p against the patient's joint impedance, α = K_p/(K_h + K_p)). The other side is no longer
//! a body: the patient's exoskeleton renders its spring toward an *anchor*, the controller's
//! output, so the patient's joint settles at `(1 − α)·intent + α·anchor`. The controller sees
//! only what the robot sees: the patient exoskeleton's samples on its own jittery clock (the
//! recording's ticks, drops and duplicates, sensor noise), each arriving after the network's
//! latency and the node's compute latency; it holds its last anchor between outputs.
//!
//! The coupling stays quasi-static, as in the open-loop simulator: within a 1 ms grid step the
//! joint reaches the impedance-weighted balance of intent and anchor (the damper B acts on the
//! interaction torque, `K·(anchor − q) + B·(anchor' − q')`, not on the motion). What makes the
//! loop a loop is time: the anchor is computed from samples milliseconds to 150 ms old, and the
//! patient's next samples depend on it. A controller that feeds its own errors back therefore
//! shows up as growing deviation and torque, which the trial's metrics measure.
//!
//! The exoskeleton's actuators render the commanded anchor through their torque-control
//! bandwidth ([`Exoskeleton::bandwidth_hz`], a first-order low-pass; the closedloop stage's
//! default is 20 Hz), so the rendered anchor moves, and has the velocity of its own motion.
//! Rendered at once, a massless quasi-static joint would take the controller's commanded
//! *velocity* as its own within the grid step: an algebraic loop from the controller's velocity
//! output to its velocity input that no joint with inertia has, which made a trial's outcome
//! hinge on whether an answer arrived one sample sooner or later (the software-in-the-loop
//! trial found it; BENCHMARKS.md, "Software in the loop").

use crate::dual::Dual;
use crate::physics::{hermite, sample_points, simulate_coupled, Grid, GridPoint, JointStep, OtherSide};
use crate::profile::DyadProfile;
use crate::record::{make_ticks, Ticks, PATIENT};
use crate::rng::{stream, Rng};
use crate::session::SessionPlan;
use std::collections::{BTreeMap, VecDeque};

/// One sample of the patient's exoskeleton as the robot receives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// True time the sample was taken, and the exoskeleton's clock stamp of it, s.
    pub taken_s: f64,
    pub stamp_s: f64,
    /// True time it reached the controller, s.
    pub arrived_s: f64,
    /// Joint positions (rad) and velocities (rad/s), patient CORC order.
    pub position: [f64; 4],
    pub velocity: [f64; 4],
}

/// The samples that have reached the controller, oldest first.
#[derive(Clone, Debug, Default)]
pub struct Stream {
    samples: Vec<Sample>,
}

impl Sample {
    /// The exoskeleton's stamp in whole microseconds, as its clock wrote it (and as a
    /// JointState carries it).
    pub fn stamp_us(&self) -> i64 {
        (self.stamp_s * 1e6).round() as i64
    }
}

impl Stream {
    pub fn latest(&self) -> Option<&Sample> {
        self.samples.last()
    }

    /// Patient joint `p` at true time τ, cubic Hermite between the two samples around it
    /// (the latest one after it); `None` before the first.
    pub fn at(&self, tau: f64, p: usize) -> Option<Dual> {
        let i = self.samples.partition_point(|s| s.taken_s <= tau);
        let a = self.samples.get(i.checked_sub(1)?)?;
        let Some(b) = self.samples.get(i).filter(|b| b.taken_s > a.taken_s) else {
            return Some(Dual::new(a.position[p], a.velocity[p]));
        };
        let h = b.taken_s - a.taken_s;
        let at = |s: &Sample| Dual::new(s.position[p], s.velocity[p]);
        Some(hermite(at(a), at(b), h, (tau - a.taken_s) / h))
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

/// A robot controller on the therapist's side of the patient's springs.
pub trait Controller {
    /// Once per grid step, before the samples that reached the controller by `tau`: a
    /// controller on the wall clock (software in the loop) waits for `tau` here and takes
    /// what its peer answered meanwhile.
    fn advance(&mut self, _tau: f64) {}

    /// A sample reached the controller (`stream` already holds it).
    fn on_sample(&mut self, sample: &Sample, stream: &Stream);

    /// The anchor of therapist joint `step.q`, the spring of patient joint `step.p`, at
    /// `step.tau`: position and velocity.
    fn anchor(&mut self, step: &JointStep, stream: &Stream) -> Dual;

    /// Whether the exoskeleton renders the spring at all (`transparent`: no).
    fn assists(&self) -> bool {
        true
    }

    /// What the controller counted (the node's guard events), by name.
    fn events(&self) -> BTreeMap<String, u64> {
        BTreeMap::new()
    }
}

/// The simulator's own noiseless therapist policy, computed from the robot's samples: the
/// policy from the patient at t − d as the stream has it, and the therapist body's pull toward
/// the patient (β) from the latest sample. It validates the loop: it should walk the patient
/// as the human therapist did.
#[derive(Clone, Copy, Debug, Default)]
pub struct Oracle;

impl Controller for Oracle {
    fn on_sample(&mut self, _: &Sample, _: &Stream) {}

    fn anchor(&mut self, s: &JointStep, stream: &Stream) -> Dual {
        let then = |p: usize| stream.at(s.tau - s.delay_s, p);
        let (Some(tp), Some(to), Some(now)) = (then(s.p), then(s.other()), stream.at(s.tau, s.p)) else {
            return s.intent;
        };
        (1.0 - s.b) * s.policy_from(tp, to) + s.b * now
    }
}

/// No assistance: the exoskeleton renders no spring (K = 0), the floor of help.
#[derive(Clone, Copy, Debug, Default)]
pub struct Transparent;

impl Controller for Transparent {
    fn on_sample(&mut self, _: &Sample, _: &Stream) {}

    fn anchor(&mut self, s: &JointStep, _: &Stream) -> Dual {
        s.intent
    }

    fn assists(&self) -> bool {
        false
    }
}

/// How samples reach the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Latency {
    /// The session's network latency (mean + exponential, as the recording's partner
    /// messages) plus the node's compute latency: the in-process trial.
    Modelled { compute_s: f64 },
    /// As soon as the grid holds the sample: the transport and the computation are outside
    /// the simulator (software in the loop), or the controller delays them itself.
    Immediate,
}

/// What can go wrong between the patient's exoskeleton and the controller, for a while.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum InputFault {
    /// Every sample taken in the window carries NaN positions and velocities.
    NanBurst,
    /// No sample taken in the window ever arrives (the stream stalls, then resumes).
    Stall,
    /// Samples taken in the window arrive [`LATENCY_SPIKE_S`] late.
    LatencySpike,
}

/// The extra delay of [`InputFault::LatencySpike`], s.
pub const LATENCY_SPIKE_S: f64 = 0.020;

impl InputFault {
    pub const ALL: [InputFault; 3] = [InputFault::NanBurst, InputFault::Stall, InputFault::LatencySpike];

    pub fn name(self) -> &'static str {
        match self {
            InputFault::NanBurst => "nan_burst",
            InputFault::Stall => "stall",
            InputFault::LatencySpike => "latency_spike",
        }
    }
}

/// A fault over true times `from_s..to_s`, repeated every `every_s` seconds of the trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultWindows {
    pub fault: InputFault,
    pub from_s: f64,
    pub to_s: f64,
    pub every_s: f64,
}

impl FaultWindows {
    fn covers(&self, tau: f64) -> bool {
        tau >= self.from_s && (tau - self.from_s).rem_euclid(self.every_s) < self.to_s - self.from_s
    }
}

/// The patient's exoskeleton and the robot's controller, on the other side of the springs.
struct Robot<'c> {
    controller: &'c mut dyn Controller,
    ticks: Ticks,
    next_tick: usize,
    rng: Rng,
    velocity_noise_rad_s: f64,
    network_s: (f64, f64),
    latency: Latency,
    last_arrival_s: f64,
    pending: VecDeque<Sample>,
    stream: Stream,
    fault: Option<FaultWindows>,
    actuator: Option<Actuator>,
}

impl OtherSide for Robot<'_> {
    fn begin_step(&mut self, tau: f64, points: &[GridPoint]) {
        self.controller.advance(tau);
        // A tick is sampled once the grid holds the points around it.
        let known_s = points.len() as f64 * Grid::h() - 2.0 * Grid::h();
        while self.next_tick < self.ticks.tau.len() && self.ticks.tau[self.next_tick] <= known_s {
            let i = self.next_tick;
            self.next_tick += 1;
            let taken_s = self.ticks.tau[i];
            let mut position = [0.0; 4];
            let mut velocity = [0.0; 4];
            for p in 0..4 {
                let s = sample_points(points, taken_s, |g| g.patient[p]);
                position[p] = s.v + 1e-4 * self.rng.normal();
                velocity[p] = s.d + self.velocity_noise_rad_s * self.rng.normal();
            }
            // Drawn whatever the latency model, so every model sees the same sensor noise.
            let network = self.network_s.0 + self.rng.exponential(self.network_s.1);
            let mut spike = 0.0;
            let fault = self.fault.filter(|f| f.covers(taken_s)).map(|f| f.fault);
            match fault {
                Some(InputFault::Stall) => continue,
                Some(InputFault::NanBurst) => {
                    position = [f64::NAN; 4];
                    velocity = [f64::NAN; 4];
                }
                Some(InputFault::LatencySpike) => spike = LATENCY_SPIKE_S,
                None => {}
            }
            let stamp_us = self.ticks.clock_us[i];
            let arrival_s = match &self.latency {
                Latency::Modelled { compute_s } => taken_s + network + compute_s + spike,
                Latency::Immediate => taken_s + spike,
            };
            self.last_arrival_s = self.last_arrival_s.max(arrival_s);
            let sample = Sample {
                taken_s,
                stamp_s: stamp_us as f64 * 1e-6,
                arrived_s: self.last_arrival_s,
                position,
                velocity,
            };
            for _ in 0..self.ticks.copies[i] {
                self.pending.push_back(sample);
            }
        }
        while self.pending.front().is_some_and(|s| s.arrived_s <= tau) {
            let s = self.pending.pop_front().expect("a pending sample");
            self.stream.samples.push(s);
            self.controller.on_sample(&s, &self.stream);
        }
    }

    fn couple(&mut self, s: &JointStep) -> (Dual, Dual) {
        if !self.controller.assists() {
            return (s.intent, s.intent);
        }
        let command = self.controller.anchor(s, &self.stream);
        let anchor = match &mut self.actuator {
            Some(a) => a.render(s.q, command.v),
            None => command,
        };
        ((1.0 - s.a) * s.intent + s.a * anchor, anchor)
    }
}

/// The patient's exoskeleton on the robot's side of the springs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exoskeleton {
    /// How samples reach the controller.
    pub latency: Latency,
    /// The actuators' torque-control bandwidth, Hz: the anchor the controller commands is
    /// rendered through a first-order low-pass of this cutoff, so the rendered anchor's
    /// velocity is its own motion's. `None`: rendered at once, with the controller's velocity
    /// (the ideal actuator).
    pub bandwidth_hz: Option<f64>,
    /// What goes wrong on the way to the controller.
    pub fault: Option<FaultWindows>,
}

impl Exoskeleton {
    /// `latency`, the actuators' `bandwidth_hz` (0 = ideal), no fault.
    pub fn new(latency: Latency, bandwidth_hz: f64) -> Exoskeleton {
        Exoskeleton {
            latency,
            bandwidth_hz: (bandwidth_hz > 0.0).then_some(bandwidth_hz),
            fault: None,
        }
    }

    pub fn with_fault(self, fault: Option<FaultWindows>) -> Exoskeleton {
        Exoskeleton { fault, ..self }
    }
}

/// A closed-loop trial: the session `plan` of `profile` with `controller` on the other side
/// of the springs, rendered by `exo`. The grid's `therapist` holds the anchor each therapist
/// joint rendered (the patient's own position where the controller renders no spring).
pub fn closed_loop(
    seed: u64,
    (profile, plan): (&DyadProfile, &SessionPlan),
    exo: Exoskeleton,
    controller: &mut dyn Controller,
) -> Grid {
    let mut robot = Robot {
        controller,
        ticks: make_ticks(seed, plan, PATIENT),
        next_tick: 0,
        rng: Rng::new(
            seed,
            &[stream::CLOSED_LOOP, plan.dyad as u64, plan.session as u64],
        ),
        velocity_noise_rad_s: profile.policy.velocity_sensor_noise_rad_s,
        network_s: plan.latency_s,
        latency: exo.latency,
        last_arrival_s: f64::MIN,
        pending: VecDeque::new(),
        stream: Stream::default(),
        fault: exo.fault,
        actuator: exo.bandwidth_hz.map(Actuator::new),
    };
    simulate_coupled(seed, profile, plan, &mut robot)
}

/// The actuators of the four joints: each rendered anchor follows the commanded one through a
/// first-order low-pass, discretised exactly on the grid.
#[derive(Clone, Copy, Debug)]
struct Actuator {
    tau_s: f64,
    gain: f64,
    rendered: [Option<f64>; 4],
}

impl Actuator {
    fn new(bandwidth_hz: f64) -> Actuator {
        let tau_s = 1.0 / (std::f64::consts::TAU * bandwidth_hz);
        Actuator {
            tau_s,
            gain: 1.0 - (-Grid::h() / tau_s).exp(),
            rendered: [None; 4],
        }
    }

    /// The anchor joint `q` renders at this grid step for the commanded `command`: its
    /// position, and its velocity (toward the command).
    fn render(&mut self, q: usize, command: f64) -> Dual {
        let y = self.rendered[q].get_or_insert(command);
        let velocity = (command - *y) / self.tau_s;
        let now = Dual::new(*y, velocity);
        *y += self.gain * (command - *y);
        now
    }
}
