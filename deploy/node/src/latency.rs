//! Message-in → prediction-out latencies: a rolling window for the status topic and a full
//! record for replay reports.

use std::time::Duration;

/// The last `capacity` latencies plus totals since start.
#[derive(Clone, Debug)]
pub struct Latencies {
    recent_us: Vec<f64>,
    next: usize,
    capacity: usize,
    deadline: Duration,
    pub count: u64,
    pub missed_deadlines: u64,
    pub max_us: f64,
    pub last_us: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    pub count: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

impl Latencies {
    pub fn new(capacity: usize, deadline: Duration) -> Latencies {
        Latencies {
            recent_us: Vec::with_capacity(capacity),
            next: 0,
            capacity: capacity.max(1),
            deadline,
            count: 0,
            missed_deadlines: 0,
            max_us: 0.0,
            last_us: 0.0,
        }
    }

    pub fn record(&mut self, latency: Duration) {
        let us = latency.as_secs_f64() * 1e6;
        if self.recent_us.len() < self.capacity {
            self.recent_us.push(us);
        } else {
            self.recent_us[self.next] = us;
        }
        self.next = (self.next + 1) % self.capacity;
        self.count += 1;
        self.missed_deadlines += (latency > self.deadline) as u64;
        self.max_us = self.max_us.max(us);
        self.last_us = us;
    }

    /// Percentiles of the recent window (max is since start).
    pub fn recent(&self) -> Summary {
        self.recent_with(&mut Vec::new())
    }

    /// [`Latencies::recent`] sorting in `scratch`: no allocation once `scratch` has room for
    /// the window (the status topic's call).
    pub fn recent_with(&self, scratch: &mut Vec<f64>) -> Summary {
        let mut s = summarize_with(&self.recent_us, scratch);
        s.max_us = self.max_us;
        s
    }
}

/// Nearest-rank percentiles of a set of latencies in µs.
pub fn summarize(values_us: &[f64]) -> Summary {
    summarize_with(values_us, &mut Vec::new())
}

/// [`summarize`] sorting a copy in `scratch` (unstable sort: no buffer of its own).
pub fn summarize_with(values_us: &[f64], scratch: &mut Vec<f64>) -> Summary {
    if values_us.is_empty() {
        return Summary::default();
    }
    scratch.clear();
    scratch.extend_from_slice(values_us);
    scratch.sort_unstable_by(f64::total_cmp);
    let v = &scratch[..];
    let rank = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Summary {
        count: v.len(),
        p50_us: rank(0.50),
        p99_us: rank(0.99),
        max_us: v[v.len() - 1],
        mean_us: v.iter().sum::<f64>() / v.len() as f64,
    }
}

/// Counts per bin of width `bin_us`, the last bin open-ended: `(lower_us, count)`.
pub fn histogram(values_us: &[f64], bin_us: f64, bins: usize) -> Vec<(f64, usize)> {
    let mut counts = vec![0usize; bins.max(1)];
    for &v in values_us {
        let i = ((v / bin_us).floor().max(0.0) as usize).min(counts.len() - 1);
        counts[i] += 1;
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(i, c)| (i as f64 * bin_us, c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = summarize(&v);
        assert_eq!((s.p50_us, s.p99_us, s.max_us, s.count), (50.0, 99.0, 100.0, 100));
        assert_eq!(summarize(&[]), Summary::default());
    }

    #[test]
    fn rolling_window_forgets_but_max_and_misses_do_not() {
        let mut l = Latencies::new(4, Duration::from_millis(3));
        l.record(Duration::from_millis(5));
        for _ in 0..4 {
            l.record(Duration::from_micros(100));
        }
        let s = l.recent();
        assert_eq!((s.count, s.p99_us), (4, 100.0));
        assert_eq!((l.max_us, l.missed_deadlines, l.count), (5000.0, 1, 5));
    }

    #[test]
    fn histogram_bins_and_overflow() {
        let h = histogram(&[10.0, 110.0, 120.0, 5000.0], 100.0, 3);
        assert_eq!(h, vec![(0.0, 1), (100.0, 2), (200.0, 1)]);
    }
}
