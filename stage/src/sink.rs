//! Where a stage's metrics and progress go. Libraries never print: the binary's sink writes
//! JSON lines for the runner, a test's sink keeps them.

use crate::{Metric, Progress, Threads};
use std::io::Write;
use std::sync::Mutex;

/// `Send`, so a stage whose work runs on several threads can share it behind a mutex.
pub trait Sink: Send {
    fn metric(&mut self, m: Metric);
    /// `done` of `total` `unit`s (sessions, epochs, mixtures) are finished.
    fn progress(&mut self, done: usize, total: usize, unit: &str);
    /// The threads the runner grants the job as it runs, where it grants any (a local run's
    /// job whose output is the same on any thread count): a stage that can change its thread
    /// count as it goes reads [`Threads::now`] between its steps.
    fn granted_threads(&self) -> Option<Threads> {
        None
    }
}

/// A sink the threads of one stage share for progress: a library's progress callback is
/// `Fn + Sync` (a thread pool calls it), which a `&mut dyn Sink` is not.
pub struct Shared<'a>(Mutex<&'a mut dyn Sink>);

impl<'a> Shared<'a> {
    pub fn new(sink: &'a mut dyn Sink) -> Shared<'a> {
        Shared(Mutex::new(sink))
    }

    pub fn progress(&self, done: usize, total: usize, unit: &str) {
        // A poisoned lock means another thread panicked mid-report: that panic is the error
        // the caller sees, not a lost progress line.
        if let Ok(mut s) = self.0.lock() {
            s.progress(done, total, unit);
        }
    }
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
        self.metrics
            .iter()
            .filter(|m| m.key == key)
            .map(|m| m.value)
            .collect()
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

/// Writes each metric and progress report as one JSON line (`Metric::line`,
/// `Progress::line`) to the writer the caller owns: a job process hands it stdout, which the
/// runner reads line by line. A failed write is dropped: the stage's files are its result,
/// and a runner that stopped reading has gone.
pub struct JsonLines<W: Write + Send>(pub W);

impl<W: Write + Send> Sink for JsonLines<W> {
    fn metric(&mut self, m: Metric) {
        let _ = writeln!(self.0, "{}", m.line()).and_then(|()| self.0.flush());
    }

    fn progress(&mut self, done: usize, total: usize, unit: &str) {
        let p = Progress {
            done: done as u64,
            total: total as u64,
            unit: unit.into(),
        };
        let _ = writeln!(self.0, "{}", p.line()).and_then(|()| self.0.flush());
    }
}

/// A job process's sink toward its runner: metrics and progress as [`JsonLines`] on `out` (the
/// job's stdout, which the runner reads), and the [`Threads`] the runner grants where it sends
/// grants (the caller follows them on the job's stdin).
pub struct ToRunner<W: Write + Send> {
    lines: JsonLines<W>,
    threads: Option<Threads>,
}

impl<W: Write + Send> ToRunner<W> {
    pub fn new(out: W, threads: Option<Threads>) -> ToRunner<W> {
        ToRunner {
            lines: JsonLines(out),
            threads,
        }
    }
}

impl<W: Write + Send> Sink for ToRunner<W> {
    fn metric(&mut self, m: Metric) {
        self.lines.metric(m);
    }

    fn progress(&mut self, done: usize, total: usize, unit: &str) {
        self.lines.progress(done, total, unit);
    }

    fn granted_threads(&self) -> Option<Threads> {
        self.threads.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runners_sink_writes_json_lines_and_hands_out_the_grants_it_follows() {
        let threads = Threads::default();
        let mut sink = ToRunner::new(Vec::new(), Some(threads.clone()));
        sink.progress(1, 2, "epochs");
        threads.grant(2);
        assert_eq!(sink.granted_threads().and_then(|t| t.now()), Some(2));
        let out = String::from_utf8(sink.lines.0).unwrap();
        let p = Progress::parse(out.trim_end()).expect("one progress line");
        assert_eq!((p.done, p.total, p.unit.as_str()), (1, 2, "epochs"));
        assert!(ToRunner::new(Vec::new(), None).granted_threads().is_none());
    }

    #[test]
    fn threads_report_progress_through_one_shared_sink() {
        let mut c = Collected::default();
        {
            let shared = Shared::new(&mut c);
            std::thread::scope(|scope| {
                for i in 0..4 {
                    let shared = &shared;
                    scope.spawn(move || shared.progress(i, 4, "files"));
                }
            });
        }
        let mut done: Vec<usize> = c.progress.iter().map(|p| p.0).collect();
        done.sort();
        assert_eq!(done, [0, 1, 2, 3]);
        assert!(c.progress.iter().all(|p| p.1 == 4 && p.2 == "files"));
    }

    #[test]
    fn json_lines_are_what_the_runner_parses() {
        let mut sink = JsonLines(Vec::new());
        sink.metric(Metric::new("pairs", 3.0).label("dyad", 1));
        sink.progress(2, 4, "mixtures");
        let text = String::from_utf8(sink.0).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(Metric::parse(lines[0]).unwrap().labels["dyad"], "1");
        assert_eq!(Progress::parse(lines[1]).unwrap().done, 2);
    }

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
