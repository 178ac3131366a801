//! Where a stage's metrics and progress go. Libraries never print: the binary's sink writes
//! JSON lines for the runner, a test's sink keeps them.

use crate::Metric;

/// `Send`, so a stage whose work runs on several threads can share it behind a mutex.
pub trait Sink: Send {
    fn metric(&mut self, m: Metric);
    /// `done` of `total` `unit`s (sessions, epochs, mixtures) are finished.
    fn progress(&mut self, done: usize, total: usize, unit: &str);
}

/// A sink that keeps everything, for tests and for callers that want the metrics as values.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Collected {
    pub metrics: Vec<Metric>,
    pub progress: Vec<(usize, usize, String)>,
}

impl Collected {
    /// The values of every metric under `key`, in the order they came.
    pub fn values(&self, key: &str) -> Vec<f64> {
        self.metrics.iter().filter(|m| m.key == key).map(|m| m.value).collect()
    }
}

impl Sink for Collected {
    fn metric(&mut self, m: Metric) {
        self.metrics.push(m);
    }

    fn progress(&mut self, done: usize, total: usize, unit: &str) {
        self.progress.push((done, total, unit.into()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collected_keeps_metrics_in_order_and_filters_by_key() {
        let mut c = Collected::default();
        let sink: &mut dyn Sink = &mut c;
        sink.metric(Metric::new("a", 1.0));
        sink.metric(Metric::new("b", 2.0));
        sink.metric(Metric::new("a", 3.0));
        sink.progress(1, 4, "mixtures");
        assert_eq!(c.values("a"), [1.0, 3.0]);
        assert_eq!(c.progress, [(1, 4, "mixtures".to_string())]);
    }
}
