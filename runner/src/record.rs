//! The runner's record of a run in the store: the run row (new, or resumed when the previous
//! runner of the same experiment died), one row per job, its state changes and its metrics.

use crate::exec::{JobState, RunEvent};
use crate::plan::PlannedJob;
use crate::spec::Metric;
use dyad_store::{MetricRow, Provenance, Store, StoreError};
use std::collections::BTreeMap;

pub struct Recorder<'a> {
    store: &'a Store,
    pub run: i64,
    pub resumed: bool,
    job_ids: BTreeMap<String, i64>,
}

fn metric_row(m: &Metric) -> MetricRow {
    MetricRow {
        key: m.key.clone(),
        value: m.value,
        step: m.step,
        labels: serde_json::to_string(&m.labels).expect("labels serialise"),
    }
}

impl<'a> Recorder<'a> {
    pub fn start(
        store: &'a Store,
        name: &str,
        content: &str,
        plan: &[PlannedJob],
        provenance: &Provenance,
    ) -> Result<Recorder<'a>, StoreError> {
        let hash = crate::plan::ContentHash::of(content.as_bytes());
        let experiment = store.experiment(name, content, &hash.0)?;
        let (run, resumed) = match store.resumable_run(experiment)? {
            Some(run) => {
                store.resume_run(run)?;
                (run, true)
            }
            None => (store.create_run(experiment, provenance)?, false),
        };
        let mut job_ids = BTreeMap::new();
        for j in plan {
            let params: Vec<(String, String)> = j
                .params
                .as_object()
                .map(|o| o.iter().map(|(k, v)| (k.clone(), v.to_string())).collect())
                .unwrap_or_default();
            job_ids.insert(
                j.name.clone(),
                store.job(run, &j.name, j.stage.name(), &j.key.0, &params)?,
            );
        }
        Ok(Recorder {
            store,
            run,
            resumed,
            job_ids,
        })
    }

    pub fn event(&self, e: &RunEvent) -> Result<(), StoreError> {
        match e {
            RunEvent::Started { name, .. } => self.store.job_started(self.job_ids[name]),
            RunEvent::Finished(o) => {
                let (state, tail) = match &o.state {
                    JobState::Executed => ("succeeded", None),
                    JobState::Cached => ("cached", None),
                    JobState::Failed { exit, stderr_tail } => {
                        ("failed", Some(format!("{exit}\n{stderr_tail}")))
                    }
                    JobState::Skipped { because } => ("skipped", Some(because.clone())),
                };
                let rows: Vec<MetricRow> = o.metrics.iter().map(metric_row).collect();
                self.store.job_finished(
                    self.run,
                    self.job_ids[&o.name],
                    state,
                    o.seconds,
                    tail.as_deref(),
                    &rows,
                )
            }
        }
    }

    pub fn finish(&self, succeeded: bool) -> Result<(), StoreError> {
        self.store
            .finish_run(self.run, if succeeded { "succeeded" } else { "failed" })
    }
}
