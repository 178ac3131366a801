//! Input sanity before the window: header stamps must move forward, and the stream's rate
//! (measured on those stamps, the sender's clock) must be the model's. The model was trained on
//! 50 samples at 333 Hz (150 ms); the same 50 samples from a 1 kHz stream span 50 ms, a
//! different time axis. A faster stream is therefore resampled onto the model's grid (linear
//! interpolation between the samples that bracket each grid time); a slower one cannot be, and
//! is refused. The status topic says which (`input_rate`, `input_rate_hz`).

use crate::decode::Features64;
use std::time::Duration;

/// Rates within this fraction of the model's are used as they come.
pub const RATE_TOLERANCE: f64 = 0.05;
/// Once resampling (or refusing), the measured rate must come back within this fraction
/// before the stream counts as native again: a rate on the boundary does not flap.
const RATE_REENTER: f64 = 0.03;
/// Stamp intervals the rate is the median of.
const DELTAS: usize = 15;
/// Intervals needed before the rate is decided (the window needs 50 samples anyway).
const DECIDE_AFTER: usize = 8;
/// Most model samples one message may complete; more means a gap, and the window restarts.
pub const MAX_EMIT: usize = 8;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputRate {
    /// Too few stamps yet; samples are used as they come.
    Unknown,
    /// The model's rate (within [`RATE_TOLERANCE`]): samples are used as they come.
    Native,
    /// Faster than the model: resampled onto the model's grid.
    Resampled,
    /// Slower than the model: refused (fault `input_rate`).
    Refused,
}

impl InputRate {
    pub fn as_str(self) -> &'static str {
        match self {
            InputRate::Unknown => "unknown",
            InputRate::Native => "native",
            InputRate::Resampled => "resampled",
            InputRate::Refused => "refused",
        }
    }
}

/// What became of one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admit {
    /// `n` model samples to enter (0..=[`MAX_EMIT`]; 0 while a resampled stream has not reached
    /// the next grid time); `restart` empties the window first (a gap in the stamps, or the
    /// rate decision changed).
    Samples { n: usize, restart: bool },
    /// The stamp is not after the previous sample's (a duplicate, reordered or unstamped
    /// message).
    BadStamp,
    /// The stream is slower than the model.
    Refused,
}

#[derive(Clone, Debug)]
pub struct Intake {
    period_ns: i64,
    gap_ns: i64,
    last_stamp: Option<i64>,
    deltas: [i64; DELTAS],
    n_deltas: usize,
    next_delta: usize,
    rate: InputRate,
    measured_hz: f64,
    /// The previous usable sample, for interpolation.
    prev: Option<(i64, Features64)>,
    /// The next grid time to emit when resampling.
    next_grid: i64,
}

impl Intake {
    /// For a model at `rate_hz`; stamp intervals over `gap` restart the window.
    pub fn new(rate_hz: f64, gap: Duration) -> Intake {
        Intake {
            period_ns: (1e9 / rate_hz).round() as i64,
            gap_ns: gap.as_nanos().min(i64::MAX as u128) as i64,
            last_stamp: None,
            deltas: [0; DELTAS],
            n_deltas: 0,
            next_delta: 0,
            rate: InputRate::Unknown,
            measured_hz: 0.0,
            prev: None,
            next_grid: 0,
        }
    }

    pub fn rate(&self) -> InputRate {
        self.rate
    }

    /// The stream's rate from the median stamp interval (0 until measured).
    pub fn measured_hz(&self) -> f64 {
        self.measured_hz
    }

    /// A sample stamped `stamp_ns`: `Some(features)` when they are finite, `None` when not (its
    /// stamp still counts for the rate; interpolation does not bridge it). Model samples go to
    /// `out[..n]`.
    pub fn admit(
        &mut self,
        stamp_ns: i64,
        x: Option<&Features64>,
        out: &mut [Features64; MAX_EMIT],
    ) -> Admit {
        let mut restart = false;
        if let Some(last) = self.last_stamp {
            let d = stamp_ns - last;
            if d <= 0 {
                return Admit::BadStamp;
            }
            if d > self.gap_ns {
                restart = true;
                self.prev = None;
            } else {
                self.deltas[self.next_delta] = d;
                self.next_delta = (self.next_delta + 1) % DELTAS;
                self.n_deltas = (self.n_deltas + 1).min(DELTAS);
            }
        }
        self.last_stamp = Some(stamp_ns);
        if self.decide() {
            restart = true;
            self.prev = None;
        }
        let Some(x) = x else {
            self.prev = None;
            return Admit::Samples { n: 0, restart };
        };
        match self.rate {
            InputRate::Refused => {
                self.prev = None;
                Admit::Refused
            }
            InputRate::Unknown | InputRate::Native => {
                out[0] = *x;
                self.prev = Some((stamp_ns, *x));
                Admit::Samples { n: 1, restart }
            }
            InputRate::Resampled => {
                let n = match self.prev {
                    None => {
                        // The grid starts at the first sample after a (re)start.
                        out[0] = *x;
                        self.next_grid = stamp_ns + self.period_ns;
                        1
                    }
                    Some((t0, x0)) => {
                        let mut n = 0;
                        while self.next_grid <= stamp_ns && n < MAX_EMIT {
                            let a = (self.next_grid - t0) as f64 / (stamp_ns - t0) as f64;
                            out[n] = std::array::from_fn(|f| x0[f] + a * (x[f] - x0[f]));
                            n += 1;
                            self.next_grid += self.period_ns;
                        }
                        if self.next_grid <= stamp_ns {
                            restart = true;
                            out[0] = *x;
                            self.next_grid = stamp_ns + self.period_ns;
                            n = 1;
                        }
                        n
                    }
                };
                self.prev = Some((stamp_ns, *x));
                Admit::Samples { n, restart }
            }
        }
    }

    /// Updates the rate decision from the median interval; true when it changed in a way that
    /// changes the window's time axis (anything but Unknown → Native).
    fn decide(&mut self) -> bool {
        if self.n_deltas < DECIDE_AFTER {
            return false;
        }
        let mut d = self.deltas;
        let d = &mut d[..self.n_deltas];
        d.sort_unstable();
        let median = d[d.len() / 2];
        self.measured_hz = 1e9 / median as f64;
        // Input rate over model rate.
        let ratio = self.period_ns as f64 / median as f64;
        let tol = if self.rate == InputRate::Native || self.rate == InputRate::Unknown {
            RATE_TOLERANCE
        } else {
            RATE_REENTER
        };
        let next = if ratio > 1.0 + tol {
            InputRate::Resampled
        } else if ratio < 1.0 - tol {
            InputRate::Refused
        } else {
            InputRate::Native
        };
        let before = std::mem::replace(&mut self.rate, next);
        before != next && !(before == InputRate::Unknown && next == InputRate::Native)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NS_333: i64 = 3_003_003;

    fn feed(intake: &mut Intake, period_ns: i64, n: usize) -> (usize, Vec<Features64>) {
        let mut out = [[0.0; 8]; MAX_EMIT];
        let mut emitted = Vec::new();
        let mut restarts = 0;
        for i in 0..n {
            let t = 1_000_000_000 + i as i64 * period_ns;
            // A ramp in time: feature 0 is the stamp in ms, so interpolation is exact.
            let x = [t as f64 / 1e6; 8];
            match intake.admit(t, Some(&x), &mut out) {
                Admit::Samples { n, restart } => {
                    if restart {
                        restarts += 1;
                        emitted.clear();
                    }
                    emitted.extend_from_slice(&out[..n]);
                }
                other => panic!("sample {i}: {other:?}"),
            }
        }
        (restarts, emitted)
    }

    #[test]
    fn the_models_rate_passes_through() {
        let mut intake = Intake::new(333.0, Duration::from_millis(20));
        let (restarts, emitted) = feed(&mut intake, NS_333, 100);
        assert_eq!((restarts, emitted.len()), (0, 100));
        assert_eq!(intake.rate(), InputRate::Native);
        assert!((intake.measured_hz() - 333.0).abs() < 0.1);
    }

    #[test]
    fn faster_streams_are_resampled_onto_the_models_grid() {
        for (period_ns, hz) in [(1_000_000, 1000.0), (2_000_000, 500.0)] {
            let mut intake = Intake::new(333.0, Duration::from_millis(20));
            let (restarts, emitted) = feed(&mut intake, period_ns, 3000);
            assert_eq!(intake.rate(), InputRate::Resampled, "{hz} Hz");
            assert_eq!(
                restarts, 1,
                "{hz} Hz: the window restarts once, when the rate is known"
            );
            assert!((intake.measured_hz() - hz).abs() < 0.5);
            // One model sample per 3.003 ms of stamps, at exactly the grid's times.
            let span_ms = emitted.last().unwrap()[0] - emitted[0][0];
            assert_eq!(
                emitted.len(),
                (span_ms / 3.003003).round() as usize + 1,
                "{hz} Hz"
            );
            for w in emitted.windows(2) {
                assert!((w[1][0] - w[0][0] - 3.003003).abs() < 1e-6, "{hz} Hz: {w:?}");
            }
        }
    }

    #[test]
    fn slower_streams_are_refused_and_bad_stamps_named() {
        let mut intake = Intake::new(333.0, Duration::from_millis(20));
        let mut out = [[0.0; 8]; MAX_EMIT];
        let mut last = Admit::Samples { n: 0, restart: false };
        for i in 0..20 {
            last = intake.admit(i * 4_000_000, Some(&[0.0; 8]), &mut out);
        }
        assert_eq!((last, intake.rate()), (Admit::Refused, InputRate::Refused));
        let mut intake = Intake::new(333.0, Duration::from_millis(20));
        intake.admit(5, Some(&[0.0; 8]), &mut out);
        assert_eq!(intake.admit(5, Some(&[0.0; 8]), &mut out), Admit::BadStamp);
        assert_eq!(intake.admit(4, Some(&[0.0; 8]), &mut out), Admit::BadStamp);
        assert_eq!(
            intake.admit(5 + NS_333, Some(&[0.0; 8]), &mut out),
            Admit::Samples { n: 1, restart: false }
        );
        // A gap in the stamps longer than the stale timeout restarts the window.
        assert_eq!(
            intake.admit(5 + NS_333 + 30_000_000, Some(&[0.0; 8]), &mut out),
            Admit::Samples { n: 1, restart: true }
        );
    }
}
