//! Queueing a sweep (issue 25): each of its runs is an ordinary run — its own experiment row
//! (the file with that combination's values set), parameters and provenance — and the sweep
//! with all its runs goes into the store in one transaction. `dyad queue`, `dyad run` and
//! `POST /api/v1/runs` all queue a sweep here.

use crate::plan::ContentHash;
use crate::provenance::{provenance, BuildInfo};
use crate::sweep::Sweep;
use dyad_store::{NewSweep, Store, StoreError};
use std::collections::BTreeMap;
use std::path::Path;

/// The sweep of the file `content` (read from `file`) and its runs, queued; `extra` goes into
/// each run's provenance beside its swept values (`sweep_values`). Returns the sweep's id and
/// its runs' ids, in the sweep's order.
pub fn queue_sweep(
    store: &Store,
    file: &Path,
    content: &str,
    sweep: &Sweep,
    build: &BuildInfo,
    extra: &[(&str, serde_json::Value)],
) -> Result<(i64, Vec<i64>), StoreError> {
    let mut runs = Vec::with_capacity(sweep.runs.len());
    for run in &sweep.runs {
        let hash = ContentHash::of(run.text.as_bytes());
        let experiment = store.experiment(&run.experiment.name, &run.text, &hash.0)?;
        let values: BTreeMap<&str, String> = run
            .values
            .iter()
            .map(|(k, v)| (k.as_str(), v.to_string()))
            .collect();
        let mut details = extra.to_vec();
        details.push(("sweep_values", serde_json::json!(values)));
        runs.push((
            experiment,
            provenance(file, &run.experiment, &run.text, build, &details),
        ));
    }
    let keys: Vec<String> = sweep.keys.iter().map(|(k, _)| k.clone()).collect();
    let new = NewSweep {
        name: &sweep.name,
        content,
        mode: sweep.mode.name(),
        keys: &keys,
    };
    store.queue_sweep(&new, &runs)
}
