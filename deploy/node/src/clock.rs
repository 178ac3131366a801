//! Simulated time for `use_sim_time`, as ROS 2 nodes keep it: the latest `/clock` message is
//! "now". The node's engine then measures the stale timeout, the hold and the fault hysteresis
//! on it, and stamps `/diagnostics` with it, so a session replayed slower or faster than real
//! time (`dyad-node replay --publish --speed S`) behaves as it did when recorded. Until the
//! first `/clock` arrives, time stands at zero, and while `/clock` is silent it stands still:
//! nothing goes stale. That is what simulation wants and never what a robot wants, so
//! `use_sim_time` stays off on the robot.

use crate::msg::Time;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;

/// No `/clock` yet.
const NONE: i64 = i64::MIN;

/// The latest `/clock`, shared by the thread that reads it and the engine's.
#[derive(Debug)]
pub struct SimClock {
    first_ns: AtomicI64,
    latest_ns: AtomicI64,
}

impl Default for SimClock {
    fn default() -> Self {
        SimClock {
            first_ns: AtomicI64::new(NONE),
            latest_ns: AtomicI64::new(NONE),
        }
    }
}

impl SimClock {
    /// A `/clock` message arrived. Time never runs backwards: an earlier value is ignored.
    pub fn set(&self, t: Time) {
        let ns = t.as_nanos();
        let _ = self
            .first_ns
            .compare_exchange(NONE, ns, Ordering::Relaxed, Ordering::Relaxed);
        self.latest_ns.fetch_max(ns, Ordering::Relaxed);
    }

    /// Simulated time since the first `/clock` (zero before it): the engine's clock.
    pub fn elapsed(&self) -> Duration {
        let (first, latest) = (
            self.first_ns.load(Ordering::Relaxed),
            self.latest_ns.load(Ordering::Relaxed),
        );
        if first == NONE {
            return Duration::ZERO;
        }
        Duration::from_nanos(latest.saturating_sub(first).max(0) as u64)
    }

    /// ROS time now: the latest `/clock` (zero before the first).
    pub fn now(&self) -> Time {
        match self.latest_ns.load(Ordering::Relaxed) {
            NONE => Time::default(),
            ns => Time::from_nanos(ns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_is_the_latest_clock_and_never_runs_back() {
        let c = SimClock::default();
        assert_eq!((c.elapsed(), c.now()), (Duration::ZERO, Time::default()));
        c.set(Time::from_nanos(5_000_000_000));
        assert_eq!(c.elapsed(), Duration::ZERO);
        c.set(Time::from_nanos(5_003_000_000));
        c.set(Time::from_nanos(5_001_000_000));
        assert_eq!(c.elapsed(), Duration::from_millis(3));
        assert_eq!(c.now(), Time::from_nanos(5_003_000_000));
    }
}
