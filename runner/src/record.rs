//! The runner's record of a run in the store: the run row (new, or resumed when the previous
//! runner of the same experiment died), one row per job, its state changes and its metrics.
//! Every write is the run's lease holder's: once another runner took the run over, the store
//! refuses them ([`StoreError::LeaseLost`]).

use crate::exec::{JobOutcome, JobState, RunEvent};
use crate::plan::{PlannedJob, Stage};
use crate::spec::Metric;
use dyad_store::{ArtifactRow, MetricRow, Provenance, Store, StoreError};
use std::collections::BTreeMap;
use std::path::Path;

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
    /// A new run of this experiment, or the unfinished one whose runner's lease expired (it
    /// died, or was stopped or cut off for longer than the lease), taken over.
    pub fn start(
        store: &'a Store,
        name: &str,
        content: &str,
        plan: &[PlannedJob],
        provenance: &Provenance,
    ) -> Result<Recorder<'a>, StoreError> {
        let hash = crate::plan::ContentHash::of(content.as_bytes());
        let experiment = store.experiment(name, content, &hash.0)?;
        let (run, resumed) = match store.claim_resumable_run(experiment)? {
            Some(run) => (run, true),
            None => (store.create_run(experiment, provenance)?, false),
        };
        Self::attach(store, run, resumed, plan)
    }

    /// A run this process already owns (claimed from the queue, or taken over by a worker).
    pub fn attach(
        store: &'a Store,
        run: i64,
        resumed: bool,
        plan: &[PlannedJob],
    ) -> Result<Recorder<'a>, StoreError> {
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

    /// What a finished job adds besides its state and metrics: its artifact row, and for
    /// ingest the dataset's file hashes in the run's provenance.
    fn record_output(&self, o: &JobOutcome) -> Result<(), StoreError> {
        self.store.artifact(&ArtifactRow {
            hash: o.key.0.clone(),
            path: o.output.display().to_string(),
            bytes: folder_bytes(&o.output) as i64,
            kind: o.stage.name().to_string(),
        })?;
        if o.stage == Stage::Ingest {
            if let Some(files) = manifest_hashes(&o.output.join("manifest.json")) {
                self.store
                    .add_provenance(self.run, "dataset", &files.to_string())?;
            }
        }
        Ok(())
    }

    pub fn event(&self, e: &RunEvent) -> Result<(), StoreError> {
        match e {
            RunEvent::Started { name, .. } => self.store.job_started(self.run, self.job_ids[name]),
            // The next attempt's Started counts it; the failure is in the job's stderr tail if
            // the last attempt fails too.
            RunEvent::Progress { .. } | RunEvent::Retrying { .. } => Ok(()),
            RunEvent::Metric { name, metric } => {
                self.store
                    .metrics_seen(self.run, self.job_ids[name], &[metric_row(metric)])
            }
            RunEvent::Finished(o) => {
                let (state, tail) = match &o.state {
                    JobState::Executed => ("succeeded", None),
                    JobState::Cached => ("cached", None),
                    JobState::Failed { exit, stderr_tail } => {
                        ("failed", Some(format!("{exit}\n{stderr_tail}")))
                    }
                    JobState::Skipped { because } => ("skipped", Some(because.clone())),
                };
                if matches!(o.state, JobState::Executed | JobState::Cached) {
                    self.record_output(o)?;
                }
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

fn folder_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => folder_bytes(&e.path()),
            _ => e.metadata().map(|m| m.len()).unwrap_or(0),
        })
        .sum()
}

/// `{"manifest_sha256": ..., "files": {source file name: sha256}}` from an ingest manifest.
fn manifest_hashes(manifest: &Path) -> Option<serde_json::Value> {
    let bytes = std::fs::read(manifest).ok()?;
    let m: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    let files: serde_json::Map<String, serde_json::Value> = m
        .get("streams")?
        .as_array()?
        .iter()
        .filter_map(|s| {
            let source = Path::new(s.get("source")?.as_str()?)
                .file_name()?
                .to_string_lossy()
                .into_owned();
            Some((source, s.get("sha256")?.clone()))
        })
        .collect();
    Some(serde_json::json!({
        "manifest_sha256": crate::plan::ContentHash::of(&bytes).0,
        "files": files,
    }))
}
