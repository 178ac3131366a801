//! The runner's terminal view: an overall bar and one line per running job (indicatif, on
//! stderr, drawn only on a terminal), plus one plain stdout line per finished job so logs and
//! pipes get the same story.

use dyad_runner::{JobState, RunEvent};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::time::Duration;

pub struct View {
    multi: MultiProgress,
    overall: ProgressBar,
    jobs: BTreeMap<String, ProgressBar>,
}

impl View {
    pub fn new(total_jobs: usize) -> View {
        let multi = MultiProgress::new();
        let overall = multi.add(ProgressBar::new(total_jobs as u64));
        overall.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} jobs {msg}")
                .expect("template is valid")
                .progress_chars("=> "),
        );
        overall.enable_steady_tick(Duration::from_millis(250));
        View {
            multi,
            overall,
            jobs: BTreeMap::new(),
        }
    }

    fn println(&self, line: String) {
        self.multi.suspend(|| println!("{line}"));
    }

    pub fn event(&mut self, e: &RunEvent) {
        match e {
            RunEvent::Started { name, .. } => {
                let bar = self.multi.add(ProgressBar::new_spinner());
                bar.set_style(
                    ProgressStyle::with_template("  {spinner} {prefix:<10} {elapsed:>4} {wide_msg}")
                        .expect("template is valid"),
                );
                bar.set_prefix(name.clone());
                bar.set_message("running");
                bar.enable_steady_tick(Duration::from_millis(120));
                self.jobs.insert(name.clone(), bar);
            }
            RunEvent::Progress { name, progress } => {
                if let Some(bar) = self.jobs.get(name) {
                    let unit = if progress.unit.is_empty() {
                        "steps"
                    } else {
                        &progress.unit
                    };
                    bar.set_message(format!("{}/{} {unit}", progress.done, progress.total));
                }
            }
            RunEvent::Metric { .. } => {}
            RunEvent::Retrying { name, attempt, exit } => {
                if let Some(bar) = self.jobs.remove(name) {
                    bar.finish_and_clear();
                    self.multi.remove(&bar);
                }
                self.println(format!("  {name:<10} failed ({exit}); attempt {attempt} starts"));
            }
            RunEvent::Finished(o) => {
                if let Some(bar) = self.jobs.remove(&o.name) {
                    bar.finish_and_clear();
                    self.multi.remove(&bar);
                }
                self.overall.inc(1);
                let what = match &o.state {
                    JobState::Cached => "cached".to_string(),
                    JobState::Executed => format!("done in {:.1} s", o.seconds),
                    JobState::Failed { exit, .. } => format!("FAILED: {exit}"),
                    JobState::Skipped { because } => format!("skipped: {because}"),
                };
                self.println(format!("  {:<10} {}  {what}", o.name, o.key.short()));
            }
        }
    }

    pub fn finish(self) {
        self.overall.finish_and_clear();
    }
}
