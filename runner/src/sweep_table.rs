//! A sweep's table from the store (issue 25): each run's rMSE table ([`crate::run_table`]) and
//! swept values (read off the file it ran, [`file_value`]), and per stage how many of the
//! sweep's jobs ran or were cache hits; `dyad sweep` and the HTTP API both build it here.

use crate::overrides::file_value;
use crate::run_table::run_table;
use dyad_store::{Store, StoreError, SweepRow};
use dyad_table::{SweepHead, SweepMetric, SweepRunInput, SweepStage, SweepTable};
use std::collections::BTreeMap;

/// `None` when there is no such sweep.
pub fn sweep_table(store: &Store, sweep: i64, metric: SweepMetric) -> Result<Option<SweepTable>, StoreError> {
    let Some(row) = store.sweep(sweep)? else {
        return Ok(None);
    };
    let mut stages: BTreeMap<String, SweepStage> = BTreeMap::new();
    let mut runs = Vec::new();
    for r in store.sweep_runs(sweep)? {
        let mut job_seconds = 0.0;
        for job in store.jobs(r.id)? {
            let s = stages.entry(job.stage.clone()).or_insert_with(|| SweepStage {
                stage: job.stage.clone(),
                ..SweepStage::default()
            });
            match job.state.as_str() {
                "succeeded" => {
                    s.executed += 1;
                    job_seconds += job.seconds.unwrap_or(0.0);
                }
                "cached" => s.cached += 1,
                _ => s.other += 1,
            }
        }
        let content = store
            .origin(r.id)?
            .map(|o| o.experiment_content)
            .unwrap_or_default();
        runs.push(SweepRunInput {
            run: r.id,
            state: r.state.clone(),
            values: swept_values(&row, &content),
            job_seconds,
            table: run_table(store, r.id)?.and_then(|t| t.table),
        });
    }
    let head = SweepHead {
        sweep: row.id,
        name: row.name,
        mode: row.mode,
        keys: row.keys,
    };
    let mut stages: Vec<SweepStage> = stages.into_values().collect();
    // In the plan's order (simulate first); a stage this build does not know, last.
    stages.sort_by_key(|s| {
        crate::plan::Stage::ALL
            .iter()
            .position(|k| k.name() == s.stage)
            .unwrap_or(usize::MAX)
    });
    Ok(Some(SweepTable::new(head, metric, runs, stages)))
}

fn swept_values(sweep: &SweepRow, content: &str) -> BTreeMap<String, String> {
    sweep
        .keys
        .iter()
        .filter_map(|k| file_value(content, k).map(|v| (k.clone(), v)))
        .collect()
}
