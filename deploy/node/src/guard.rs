//! The safety state machine between the model and the robot, free of DDS and of libtorch so
//! each rule is tested on its own. Time is a `Duration` since the node started (a monotonic
//! clock), given by the caller.
//!
//! Rules:
//! - Every published output lies within the joint limits and within `max_step_*` of the
//!   previous *published* output, always: after a stale period or a fault too, so the output
//!   ramps from where it was to where the model is, at most one step per sample, and never
//!   jumps (`Output::step_limited` while it catches up).
//! - A sample with a non-finite value or an unusable stamp or rate, a non-finite model output
//!   or a failed forward pass raises a fault. The last published output is held (republished,
//!   `Output::held`) while the prediction it came from is younger than the stale timeout
//!   (`Holding`), after which the node goes inactive (`Fault`) — a hold must never become a
//!   frozen prediction.
//! - Faults clear with hysteresis: a hold ends after [`HOLD_CLEAR_SAMPLES`] clean samples in a
//!   row, the `Fault` state after [`FAULT_CLEAR_SAMPLES`] (a whole fresh window). A source that
//!   keeps failing stays in one state instead of flapping.
//! - No sample at all (finite or not) for longer than the stale timeout → inactive (`Stale`);
//!   the window is refilled from fresh samples before predicting again, since a window spanning
//!   a gap would shift the model's time axis. A stream of bad samples is a `Fault`, not silence.

use dyad_torchscript::WINDOW;
use std::time::Duration;

/// Therapist state in model output order: positions 1..4 (rad), then velocities 1..4 (rad/s).
pub type State8 = [f64; 8];

/// Clean samples in a row that end a hold (`Holding` → `Active`): 9 ms at 333 Hz, inside the
/// default 20 ms hold, so a single bad sample costs three held outputs, not an outage.
pub const HOLD_CLEAR_SAMPLES: u32 = 3;

/// Clean samples in a row that end a `Fault`: a whole fresh window (150 ms at 333 Hz).
pub const FAULT_CLEAR_SAMPLES: u32 = WINDOW as u32;

#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    pub position_min_rad: [f64; 4],
    pub position_max_rad: [f64; 4],
    /// Velocities are clamped to ±this.
    pub velocity_max_rad_s: [f64; 4],
    /// Largest change of each joint's position between two published outputs: never more
    /// than its velocity clamp allows in one sample period ([`crate::Params::validate`]).
    pub max_step_rad: [f64; 4],
    /// Largest change of a velocity between two published outputs.
    pub max_step_rad_s: f64,
}

impl Limits {
    /// The range output feature `i` (positions 0..4, then velocities) is held to.
    pub fn range(&self, i: usize) -> (f64, f64) {
        if i < 4 {
            (self.position_min_rad[i], self.position_max_rad[i])
        } else {
            (-self.velocity_max_rad_s[i - 4], self.velocity_max_rad_s[i - 4])
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Collecting a full window; nothing to publish yet.
    Filling,
    /// Publishing fresh predictions.
    Active,
    /// Republishing the last output after a fault, for at most the stale timeout.
    Holding,
    /// No sample for longer than the stale timeout.
    Stale,
    /// Faults went on past the hold: nothing safe to publish until the fault clears.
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
    /// Only samples whose header stamp is not after the previous one (a frozen publisher).
    InputStamp,
    /// An input stream slower than the model's rate (it cannot be resampled up).
    InputRate,
}

impl Fault {
    pub fn as_str(self) -> &'static str {
        match self {
            Fault::NonFiniteInput => "nonfinite_input",
            Fault::NonFiniteOutput => "nonfinite_output",
            Fault::ModelError => "model_error",
            Fault::InputStamp => "input_stamp",
            Fault::InputRate => "input_rate",
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Decoded messages (usable or not).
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
    /// Entries into `Fault`.
    pub fault_events: u64,
    /// Samples whose stamp was not after the previous one (skipped).
    pub stamp_errors: u64,
    /// Samples refused because the stream's rate is below the model's.
    pub rate_refused: u64,
    /// Model-rate samples made by interpolating a faster stream.
    pub resampled: u64,
    /// Full windows not answered (no prediction made) because a newer sample was already
    /// waiting: predictions + skipped = every full window.
    pub skipped: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output {
    pub state: State8,
    /// A republished earlier output rather than a fresh prediction.
    pub held: bool,
    /// The step rule moved it off the prediction (ramping toward it).
    pub step_limited: bool,
    /// A joint limit or the velocity clamp moved it off the prediction.
    pub clamped: bool,
}

impl Output {
    /// What the published value is, for the status topic and the output's `frame_id`.
    pub fn kind(&self) -> &'static str {
        if self.held {
            "held"
        } else if self.clamped {
            "clamped"
        } else if self.step_limited {
            "ramping"
        } else {
            "fresh"
        }
    }
}

/// What to do with an arriving sample ([`Guard::sample`], the unit tests' shorthand).
#[cfg(test)]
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
    /// The fault not yet cleared (hysteresis), or the last one until a fresh output.
    fault: Option<Fault>,
    /// Arrival of the newest decoded sample, usable or not (bad stamps aside).
    last_arrival: Option<Duration>,
    /// Arrival of the newest sample whose stamp did not move forward.
    last_bad_stamp: Option<Duration>,
    /// The newest published output: what a hold republishes and what the step rule steps
    /// from, across stale periods and faults alike.
    last_published: Option<State8>,
    /// When the newest fresh (not held) output was published: the age of a hold.
    last_fresh: Option<Duration>,
    /// Clean samples in a row since the last fault.
    clean: u32,
    counters: Counters,
}

impl Guard {
    pub fn new(limits: Limits, stale_timeout: Duration) -> Guard {
        Guard {
            limits,
            stale_timeout,
            mode: Mode::Filling,
            fault: None,
            last_arrival: None,
            last_bad_stamp: None,
            last_published: None,
            last_fresh: None,
            clean: 0,
            counters: Counters::default(),
        }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The fault not yet cleared, or the most recent one until the next fresh prediction.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub(crate) fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
    }

    pub fn malformed(&mut self) {
        self.counters.malformed += 1;
    }

    /// A decoded sample arrived at `now` (usable or not): it keeps the node from going stale.
    /// Returns true when it ends a silence longer than the stale timeout (the window restarts).
    pub fn arrive(&mut self, now: Duration) -> bool {
        self.counters.samples += 1;
        let gap = self
            .last_arrival
            .is_some_and(|t| now.saturating_sub(t) > self.stale_timeout);
        if gap && self.mode != Mode::Stale {
            self.enter_stale();
        }
        self.last_arrival = Some(now);
        // Samples again after silence: the window starts over, once (a backlog after a stall
        // is entered whole before it is answered).
        let restart = self.mode == Mode::Stale;
        if restart {
            self.mode = Mode::Filling;
        }
        restart
    }

    /// A sample, or the model's answer to it, could not be used: the fault is raised and the
    /// mode becomes `Holding` while the last fresh output is young enough to hold, else
    /// `Fault`. The caller answers with [`Guard::held`].
    pub fn raise(&mut self, now: Duration, fault: Fault) {
        match fault {
            Fault::NonFiniteInput => self.counters.nonfinite_input += 1,
            Fault::InputStamp => {}
            Fault::InputRate => self.counters.rate_refused += 1,
            Fault::NonFiniteOutput => self.counters.nonfinite_output += 1,
            Fault::ModelError => self.counters.model_errors += 1,
        }
        self.fault = Some(fault);
        self.clean = 0;
        match self.mode {
            Mode::Active | Mode::Holding if self.hold_is_fresh(now) => self.mode = Mode::Holding,
            _ => self.enter_fault(),
        }
    }

    /// A sample whose stamp is not after the previous one (a repeat, or from the past): it is
    /// skipped and is no sign of life; only when nothing else arrives for the stale timeout
    /// does it become a fault ([`Guard::tick`]).
    pub fn stamp_error(&mut self, now: Duration) {
        self.counters.samples += 1;
        self.counters.stamp_errors += 1;
        self.last_bad_stamp = Some(now);
    }

    /// A clean sample went into the window.
    pub fn clean_sample(&mut self) {
        self.clean = self.clean.saturating_add(1);
    }

    /// [`Guard::arrive`], then [`Guard::raise`] or [`Guard::clean_sample`].
    #[cfg(test)]
    pub fn sample(&mut self, now: Duration, finite: bool) -> Verdict {
        let restart = self.arrive(now);
        if !finite {
            self.raise(now, Fault::NonFiniteInput);
            return Verdict::Reject;
        }
        self.clean_sample();
        Verdict::Use { restart }
    }

    /// The window is not full: hold through a refill after a fault while the hold is fresh,
    /// otherwise publish nothing.
    pub fn filling(&mut self, now: Duration) -> Option<Output> {
        match self.mode {
            Mode::Holding => self.held(now),
            Mode::Fault => None,
            _ => {
                self.mode = Mode::Filling;
                None
            }
        }
    }

    /// While `Holding`, the last published output as long as the prediction it came from is
    /// younger than the stale timeout; once older, the node goes inactive (`Fault`). Out of
    /// any other mode there is nothing to hold.
    pub fn held(&mut self, now: Duration) -> Option<Output> {
        if self.mode == Mode::Holding && self.hold_is_fresh(now) {
            if let Some(state) = self.last_published {
                self.counters.held += 1;
                return Some(Output {
                    state,
                    held: true,
                    step_limited: false,
                    clamped: false,
                });
            }
        }
        if self.mode != Mode::Stale {
            self.enter_fault();
        }
        None
    }

    fn hold_is_fresh(&self, now: Duration) -> bool {
        self.last_published.is_some()
            && self
                .last_fresh
                .is_some_and(|t| now.saturating_sub(t) <= self.stale_timeout)
    }

    /// Checks and limits a model output for publishing.
    pub fn output(&mut self, now: Duration, prediction: Result<State8, Fault>) -> Option<Output> {
        let raw = match prediction {
            Ok(p) if p.iter().all(|v| v.is_finite()) => p,
            Ok(_) => {
                self.raise(now, Fault::NonFiniteOutput);
                return self.held(now);
            }
            Err(f) => {
                self.raise(now, f);
                return self.held(now);
            }
        };
        // Hysteresis: a fault clears only after enough clean samples in a row.
        let need = match self.mode {
            Mode::Holding => HOLD_CLEAR_SAMPLES,
            Mode::Fault => FAULT_CLEAR_SAMPLES,
            _ => 0,
        };
        if self.fault.is_some() && self.clean < need {
            return match self.mode {
                Mode::Holding => self.held(now),
                _ => None,
            };
        }
        let (state, step_limited, clamped) = self.limit(raw, self.last_published);
        self.mode = Mode::Active;
        self.fault = None;
        self.last_published = Some(state);
        self.last_fresh = Some(now);
        self.counters.predictions += 1;
        Some(Output {
            state,
            held: false,
            step_limited,
            clamped,
        })
    }

    /// Applies the time rules; returns true when the mode changed (publish a status now).
    pub fn tick(&mut self, now: Duration) -> bool {
        let before = self.mode;
        let old = |t: Option<Duration>| t.is_none_or(|t| now.saturating_sub(t) > self.stale_timeout);
        let silent = self.last_arrival.is_some() && old(self.last_arrival);
        let repeating = !old(self.last_bad_stamp);
        if old(self.last_arrival) && repeating {
            // Messages keep coming but none is new (a frozen publisher): a fault, not silence.
            self.fault = Some(Fault::InputStamp);
            self.clean = 0;
            self.enter_fault();
        } else if silent && self.mode != Mode::Stale {
            self.enter_stale();
        } else if self.mode == Mode::Holding && !self.hold_is_fresh(now) {
            self.enter_fault();
        }
        self.mode != before
    }

    fn enter_fault(&mut self) {
        if self.mode != Mode::Fault {
            self.mode = Mode::Fault;
            self.counters.fault_events += 1;
        }
    }

    /// Silence: whatever was pending is over; the window refills before anything is published.
    fn enter_stale(&mut self) {
        self.mode = Mode::Stale;
        self.fault = None;
        self.clean = 0;
        self.counters.stale_events += 1;
    }

    /// The step rule from `previous` (the last published output), then the joint limits and the
    /// velocity clamp; whether each changed the value.
    fn limit(&mut self, raw: State8, previous: Option<State8>) -> (State8, bool, bool) {
        let l = &self.limits;
        let mut out = raw;
        let (mut stepped, mut clamped) = (false, false);
        for (i, v) in out.iter_mut().enumerate() {
            let step = if i < 4 {
                l.max_step_rad[i]
            } else {
                l.max_step_rad_s
            };
            if let Some(prev) = previous {
                let limited = v.clamp(prev[i] - step, prev[i] + step);
                stepped |= limited != *v;
                *v = limited;
            }
            let (lo, hi) = l.range(i);
            let limited = v.clamp(lo, hi);
            clamped |= limited != *v;
            *v = limited;
        }
        self.counters.clamped_step += stepped as u64;
        self.counters.clamped_limit += clamped as u64;
        (out, stepped, clamped)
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
            max_step_rad: [0.1; 4],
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
            assert!((a - b).abs() <= f64::EPSILON, "{:?}", out.state);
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
        // Good predictions clear the flag after HOLD_CLEAR_SAMPLES in a row (hysteresis): until
        // then the hold goes on; the step rule applies from the held value.
        for t in [15, 18] {
            g.sample(ms(t), true);
            let out = g.output(ms(t), Ok(state(0.25, 0.0))).unwrap();
            assert!(out.held, "{t} ms: still holding");
            assert_eq!(g.fault(), Some(Fault::ModelError));
        }
        g.sample(ms(21), true);
        let out = g.output(ms(21), Ok(state(0.25, 0.0))).unwrap();
        assert!(!out.held);
        assert_eq!(out.state, state(0.25, 0.0), "within one step of the held 0.2");
        assert_eq!(g.fault(), None);
        assert_eq!(g.mode(), Mode::Active);
    }

    #[test]
    fn a_fault_that_keeps_coming_back_does_not_flap() {
        // Every other prediction NaN: the hold never clears, expires, and the node stays in
        // Fault instead of toggling Active/Holding per sample.
        let mut g = active();
        let mut modes = vec![g.mode()];
        for k in 1..200u64 {
            let t = ms(3 + 3 * k);
            g.sample(t, true);
            let p = if k % 2 == 1 {
                [f64::NAN; 8]
            } else {
                state(0.2, 0.0)
            };
            let out = g.output(t, Ok(p));
            g.tick(t);
            if let Some(out) = out {
                assert!(
                    out.held,
                    "sample {k}: nothing fresh is published while faults recur"
                );
            }
            if modes.last() != Some(&g.mode()) {
                modes.push(g.mode());
            }
        }
        assert_eq!(modes, [Mode::Active, Mode::Holding, Mode::Fault]);
        assert_eq!(g.counters().fault_events, 1);
        // A clean stretch of a whole window ends it, ramping from the last published value.
        let mut published = None;
        for k in 200..200 + u64::from(FAULT_CLEAR_SAMPLES) {
            let t = ms(3 + 3 * k);
            g.sample(t, true);
            published = g.output(t, Ok(state(1.2, 0.0)));
            if k < 200 + u64::from(FAULT_CLEAR_SAMPLES) - 1 {
                assert_eq!(published, None, "sample {k}: the fault has not cleared yet");
            }
        }
        let out = published.unwrap();
        assert_eq!(g.mode(), Mode::Active);
        assert!(
            out.step_limited && (out.state[0] - 0.3).abs() <= f64::EPSILON,
            "{out:?}"
        );
    }

    #[test]
    fn continuous_nan_input_is_one_fault_not_stale_fault_flapping() {
        let mut g = active();
        let mut modes = vec![g.mode()];
        for k in 1..=333u64 {
            let t = ms(3 + 3 * k);
            g.tick(t);
            assert_eq!(g.sample(t, false), Verdict::Reject);
            let out = g.held(t);
            assert!(out.is_none_or(|o| o.held && o.state == state(0.2, 0.0)));
            if modes.last() != Some(&g.mode()) {
                modes.push(g.mode());
            }
        }
        assert_eq!(
            modes,
            [Mode::Active, Mode::Holding, Mode::Fault],
            "one second of NaN"
        );
        assert_eq!(g.fault(), Some(Fault::NonFiniteInput));
        assert_eq!((g.counters().stale_events, g.counters().fault_events), (0, 1));
        // Silence after the storm is a change of reason, once.
        assert!(g.tick(ms(3 + 3 * 333 + 21)));
        assert_eq!(g.mode(), Mode::Stale);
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
        // After a restart the output ramps from the last published value, one step per
        // sample; it never jumps to wherever the model is.
        let mut last = state(0.2, 0.0);
        for k in 0..10u64 {
            let t = ms(41 + 3 * k);
            if k > 0 {
                g.sample(t, true);
            }
            let out = g.output(t, Ok(state(0.95, 0.0))).unwrap();
            for (now, before) in out.state.iter().zip(last) {
                assert!((now - before).abs() <= 0.1 + 1e-12, "{k}: {out:?}");
            }
            assert_eq!(out.step_limited, k < 7, "{k}: {out:?}");
            last = out.state;
        }
        assert_eq!(
            last,
            state(0.95, 0.0),
            "arrived after 7 steps of 0.1 and a last 0.05"
        );
        assert_eq!(g.counters().clamped_step, 7);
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
