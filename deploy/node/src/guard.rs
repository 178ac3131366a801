//! The safety state machine between the model and the robot, free of DDS and of libtorch so
//! each rule is tested on its own. Time is a `Duration` since the node started (a monotonic
//! clock), given by the caller.
//!
//! Rules:
//! - Every published output lies within the joint limits and within `max_step_*` of the
//!   previous published output (the step rule restarts when the node was inactive, because the
//!   controller dropped the coupling then and re-engages it itself).
//! - A sample with a non-finite value, a non-finite model output or a failed forward pass
//!   raises a fault: the last safe output is held (republished) while it is younger than the
//!   stale timeout, after which the node goes inactive — a hold must never become a frozen
//!   prediction.
//! - No usable sample for longer than the stale timeout → inactive (`Stale`); the window is
//!   refilled from fresh samples before predicting again, since a window spanning a gap would
//!   shift the model's time axis.

use std::time::Duration;

/// Therapist state in model output order: positions 1..4 (rad), then velocities 1..4 (rad/s).
pub type State8 = [f64; 8];

#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    pub position_min_rad: [f64; 4],
    pub position_max_rad: [f64; 4],
    /// Velocities are clamped to ±this.
    pub velocity_max_rad_s: [f64; 4],
    /// Largest change of a position between two published outputs.
    pub max_step_rad: f64,
    /// Largest change of a velocity between two published outputs.
    pub max_step_rad_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Collecting a full window; nothing to publish yet.
    Filling,
    /// Publishing fresh predictions.
    Active,
    /// Republishing the last safe output after a fault, for at most the stale timeout.
    Holding,
    /// No usable input for longer than the stale timeout.
    Stale,
    /// Faults went on past the stale timeout: nothing safe to publish.
    Fault,
}

impl Mode {
    /// Whether the controller may couple to the published output.
    pub fn is_active(self) -> bool {
        matches!(self, Mode::Active | Mode::Holding)
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Filling => "filling",
            Mode::Active => "active",
            Mode::Holding => "holding",
            Mode::Stale => "stale",
            Mode::Fault => "fault",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    NonFiniteInput,
    NonFiniteOutput,
    ModelError,
}

impl Fault {
    pub fn as_str(self) -> &'static str {
        match self {
            Fault::NonFiniteInput => "nonfinite_input",
            Fault::NonFiniteOutput => "nonfinite_output",
            Fault::ModelError => "model_error",
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub samples: u64,
    pub malformed: u64,
    pub nonfinite_input: u64,
    pub nonfinite_output: u64,
    pub model_errors: u64,
    pub predictions: u64,
    pub held: u64,
    pub clamped_limit: u64,
    pub clamped_step: u64,
    pub stale_events: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output {
    pub state: State8,
    /// A republished earlier output rather than a fresh prediction.
    pub held: bool,
}

/// What to do with an arriving sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Enter it into the window; `restart` empties the window first (input had stopped).
    Use { restart: bool },
    /// Do not enter it (non-finite); the window restarts and the caller publishes [`Guard::held`].
    Reject,
}

#[derive(Clone, Debug)]
pub struct Guard {
    limits: Limits,
    stale_timeout: Duration,
    mode: Mode,
    fault: Option<Fault>,
    last_usable_input: Option<Duration>,
    /// The last published output and when the prediction it came from was computed.
    last_safe: Option<(Duration, State8)>,
    counters: Counters,
}

impl Guard {
    pub fn new(limits: Limits, stale_timeout: Duration) -> Guard {
        Guard {
            limits,
            stale_timeout,
            mode: Mode::Filling,
            fault: None,
            last_usable_input: None,
            last_safe: None,
            counters: Counters::default(),
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The most recent fault, cleared by the next fresh prediction.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub fn malformed(&mut self) {
        self.counters.malformed += 1;
    }

    pub fn sample(&mut self, now: Duration, finite: bool) -> Verdict {
        self.counters.samples += 1;
        if !finite {
            self.counters.nonfinite_input += 1;
            self.fault = Some(Fault::NonFiniteInput);
            return Verdict::Reject;
        }
        let gap = self
            .last_usable_input
            .is_some_and(|t| now.saturating_sub(t) > self.stale_timeout);
        if gap && self.mode != Mode::Stale {
            self.enter_stale();
        }
        self.last_usable_input = Some(now);
        Verdict::Use {
            restart: gap || self.mode == Mode::Stale,
        }
    }

    /// The window is not full: hold a fresh safe output through a refill after a fault,
    /// otherwise publish nothing.
    pub fn filling(&mut self, now: Duration) -> Option<Output> {
        if self.mode == Mode::Holding || self.fault.is_some() {
            if let Some(out) = self.held(now) {
                return Some(out);
            }
        }
        self.mode = Mode::Filling;
        None
    }

    /// The last safe output if it is younger than the stale timeout (mode `Holding`);
    /// otherwise the node goes inactive (`Fault`).
    pub fn held(&mut self, now: Duration) -> Option<Output> {
        match self.last_safe {
            Some((t, state)) if now.saturating_sub(t) <= self.stale_timeout => {
                self.mode = Mode::Holding;
                self.counters.held += 1;
                Some(Output { state, held: true })
            }
            _ => {
                self.mode = Mode::Fault;
                self.last_safe = None;
                None
            }
        }
    }

    /// Checks and limits a model output for publishing.
    pub fn output(&mut self, now: Duration, prediction: Result<State8, Fault>) -> Option<Output> {
        let raw = match prediction {
            Ok(p) if p.iter().all(|v| v.is_finite()) => p,
            Ok(_) => {
                self.counters.nonfinite_output += 1;
                self.fault = Some(Fault::NonFiniteOutput);
                return self.held(now);
            }
            Err(f) => {
                if f == Fault::ModelError {
                    self.counters.model_errors += 1;
                } else {
                    self.counters.nonfinite_output += 1;
                }
                self.fault = Some(f);
                return self.held(now);
            }
        };
        let previous = match self.mode {
            Mode::Active | Mode::Holding => self.last_safe.map(|(_, s)| s),
            _ => None,
        };
        let state = self.limit(raw, previous);
        self.mode = Mode::Active;
        self.fault = None;
        self.last_safe = Some((now, state));
        self.counters.predictions += 1;
        Some(Output { state, held: false })
    }

    /// Applies the time rules; returns true when the mode changed (publish a status now).
    pub fn tick(&mut self, now: Duration) -> bool {
        let before = self.mode;
        let input_stale = self
            .last_usable_input
            .is_none_or(|t| now.saturating_sub(t) > self.stale_timeout);
        let started = self.last_usable_input.is_some();
        if started && input_stale && self.mode != Mode::Stale {
            self.enter_stale();
        } else if self.mode == Mode::Holding
            && self
                .last_safe
                .is_none_or(|(t, _)| now.saturating_sub(t) > self.stale_timeout)
        {
            self.mode = Mode::Fault;
            self.last_safe = None;
        }
        self.mode != before
    }

    fn enter_stale(&mut self) {
        self.mode = Mode::Stale;
        self.last_safe = None;
        self.counters.stale_events += 1;
    }

    fn limit(&mut self, raw: State8, previous: Option<State8>) -> State8 {
        let l = &self.limits;
        let mut out = raw;
        let (mut stepped, mut clamped) = (false, false);
        for (i, v) in out.iter_mut().enumerate() {
            let (j, step) = if i < 4 {
                (i, l.max_step_rad)
            } else {
                (i - 4, l.max_step_rad_s)
            };
            if let Some(prev) = previous {
                let limited = v.clamp(prev[i] - step, prev[i] + step);
                stepped |= limited != *v;
                *v = limited;
            }
            let (lo, hi) = if i < 4 {
                (l.position_min_rad[j], l.position_max_rad[j])
            } else {
                (-l.velocity_max_rad_s[j], l.velocity_max_rad_s[j])
            };
            let limited = v.clamp(lo, hi);
            clamped |= limited != *v;
            *v = limited;
        }
        self.counters.clamped_step += stepped as u64;
        self.counters.clamped_limit += clamped as u64;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STALE: Duration = Duration::from_millis(20);

    fn limits() -> Limits {
        Limits {
            position_min_rad: [-0.5, -2.0, -0.5, -2.0],
            position_max_rad: [1.5, 0.0, 1.5, 0.0],
            velocity_max_rad_s: [5.0; 4],
            max_step_rad: 0.1,
            max_step_rad_s: 1.0,
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn state(p: f64, v: f64) -> State8 {
        [p, -p, p, -p, v, v, v, v]
    }

    /// A guard that has published `state(0.2, 0.0)` at 3 ms.
    fn active() -> Guard {
        let mut g = Guard::new(limits(), STALE);
        assert_eq!(g.sample(ms(3), true), Verdict::Use { restart: false });
        let out = g.output(ms(3), Ok(state(0.2, 0.0))).unwrap();
        assert!(!out.held);
        assert_eq!(g.mode(), Mode::Active);
        g
    }

    #[test]
    fn starts_filling_and_inactive() {
        let mut g = Guard::new(limits(), STALE);
        assert_eq!(g.mode(), Mode::Filling);
        assert!(!g.mode().is_active());
        g.sample(ms(0), true);
        assert_eq!(g.filling(ms(0)), None);
        assert!(!g.tick(ms(10)), "no change within the timeout");
    }

    #[test]
    fn outputs_are_clamped_to_joint_limits() {
        let mut g = Guard::new(limits(), STALE);
        g.sample(ms(0), true);
        let out = g
            .output(ms(0), Ok([2.0, 0.5, -1.0, -3.0, 9.0, -9.0, 1.0, 0.0]))
            .unwrap();
        assert_eq!(out.state, [1.5, 0.0, -0.5, -2.0, 5.0, -5.0, 1.0, 0.0]);
        assert_eq!(g.counters().clamped_limit, 1);
        assert_eq!(g.counters().clamped_step, 0, "no previous output to step from");
    }

    #[test]
    fn change_per_step_is_limited_and_limits_still_hold() {
        let mut g = active();
        g.sample(ms(6), true);
        let out = g.output(ms(6), Ok(state(1.0, 4.0))).unwrap();
        let expected = [0.3, -0.3, 0.3, -0.3, 1.0, 1.0, 1.0, 1.0];
        for (a, b) in out.state.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{:?}", out.state);
        }
        assert_eq!(g.counters().clamped_step, 1);
        // Near a limit the step rule cannot push past it.
        let mut g = Guard::new(limits(), STALE);
        g.sample(ms(0), true);
        g.output(ms(0), Ok(state(1.45, 0.0))).unwrap();
        g.sample(ms(3), true);
        let out = g.output(ms(3), Ok(state(3.0, 0.0))).unwrap();
        assert_eq!(out.state[0], 1.5);
        assert_eq!(out.state[1], -1.55);
    }

    #[test]
    fn nonfinite_input_holds_the_last_safe_output_and_flags() {
        let mut g = active();
        assert_eq!(g.sample(ms(6), false), Verdict::Reject);
        let out = g.held(ms(6)).unwrap();
        assert!(out.held);
        assert_eq!(out.state, state(0.2, 0.0));
        assert_eq!(g.mode(), Mode::Holding);
        assert!(g.mode().is_active());
        assert_eq!(g.fault(), Some(Fault::NonFiniteInput));
        assert_eq!((g.counters().nonfinite_input, g.counters().held), (1, 1));
        // The refill that follows keeps holding while the output is fresh ...
        assert_eq!(g.sample(ms(9), true), Verdict::Use { restart: false });
        assert!(g.filling(ms(9)).unwrap().held);
        // ... and goes inactive once it is older than the stale timeout.
        g.sample(ms(24), true);
        assert_eq!(g.filling(ms(24)), None);
        assert!(!g.mode().is_active());
    }

    #[test]
    fn nonfinite_output_and_model_errors_hold_then_recover() {
        let mut g = active();
        g.sample(ms(6), true);
        let out = g.output(ms(6), Ok([f64::NAN; 8])).unwrap();
        assert!(out.held && out.state == state(0.2, 0.0));
        assert_eq!(g.fault(), Some(Fault::NonFiniteOutput));
        g.sample(ms(9), true);
        let out = g
            .output(ms(9), Ok([0.2, -0.2, 0.2, -0.2, f64::INFINITY, 0.0, 0.0, 0.0]))
            .unwrap();
        assert!(out.held);
        g.sample(ms(12), true);
        assert!(g.output(ms(12), Err(Fault::ModelError)).unwrap().held);
        assert_eq!(g.counters().nonfinite_output, 2);
        assert_eq!(g.counters().model_errors, 1);
        // A good prediction clears the flag; the step rule applies to the held value.
        g.sample(ms(15), true);
        let out = g.output(ms(15), Ok(state(0.25, 0.0))).unwrap();
        assert!(!out.held);
        assert_eq!(g.fault(), None);
        assert_eq!(g.mode(), Mode::Active);
    }

    #[test]
    fn a_fault_with_nothing_fresh_to_hold_publishes_nothing() {
        let mut g = Guard::new(limits(), STALE);
        g.sample(ms(0), true);
        assert_eq!(g.output(ms(0), Ok([f64::NAN; 8])), None);
        assert_eq!(g.mode(), Mode::Fault);
        let mut g = active();
        g.sample(ms(30), true);
        assert_eq!(
            g.output(ms(30), Ok([f64::NAN; 8])),
            None,
            "3 ms output is 27 ms old"
        );
        assert_eq!(g.mode(), Mode::Fault);
    }

    #[test]
    fn holding_expires_on_tick() {
        let mut g = active();
        g.sample(ms(6), false);
        g.held(ms(6)).unwrap();
        assert!(!g.tick(ms(20)));
        assert!(g.tick(ms(24)), "the held output is 21 ms old");
        assert!(!g.mode().is_active());
    }

    #[test]
    fn no_input_for_the_stale_timeout_goes_inactive_and_restarts_the_window() {
        let mut g = active();
        assert!(!g.tick(ms(23)), "20 ms after the last sample is not yet stale");
        assert!(g.tick(ms(24)));
        assert_eq!(g.mode(), Mode::Stale);
        assert_eq!(g.counters().stale_events, 1);
        assert!(!g.tick(ms(40)), "stays stale without counting again");
        assert_eq!(g.sample(ms(41), true), Verdict::Use { restart: true });
        // After a restart the first output is only limited by the joint limits.
        let out = g.output(ms(41), Ok(state(1.0, 0.0))).unwrap();
        assert_eq!(out.state[0], 1.0);
        assert_eq!(g.counters().clamped_step, 0);
    }

    #[test]
    fn a_gap_seen_only_by_the_next_sample_also_restarts() {
        let mut g = active();
        assert_eq!(g.sample(ms(30), true), Verdict::Use { restart: true });
        assert_eq!(g.counters().stale_events, 1);
        assert_eq!(g.filling(ms(30)), None);
        assert_eq!(g.mode(), Mode::Filling);
    }

    #[test]
    fn malformed_messages_are_counted_and_do_not_keep_the_node_alive() {
        let mut g = active();
        for _ in 0..5 {
            g.malformed();
        }
        assert_eq!(g.counters().malformed, 5);
        assert!(g.tick(ms(30)));
        assert_eq!(g.mode(), Mode::Stale);
    }
}
