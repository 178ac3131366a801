//! A run's rMSE table from the store, reading only the metric keys the table uses; `dyad table`
//! and the HTTP API both build it here, so they show the same numbers.

use dyad_store::{Store, StoreError};
use dyad_table::{closed_loop_table, st_table, ClosedLoopTable, StTable, CLOSED_LOOP_KEYS, TABLE_KEYS};

pub struct RunTable {
    /// The run's state when its metrics were read.
    pub state: String,
    /// `None` while the run has no `st_rmse` metrics.
    pub table: Option<StTable>,
}

/// `None` when there is no such run.
pub fn run_table(store: &Store, run: i64) -> Result<Option<RunTable>, StoreError> {
    Ok(store
        .run_metrics_with_keys(run, &TABLE_KEYS)?
        .map(|(state, rows)| RunTable {
            state,
            table: st_table(rows.iter().map(|m| (m.key.as_str(), m.value, m.labels.as_str()))),
        }))
}

/// A run's closed-loop table (issue 22): `None` when there is no such run, `Some(None)` while
/// it has no closed-loop metrics.
pub fn run_closed_loop(store: &Store, run: i64) -> Result<Option<Option<ClosedLoopTable>>, StoreError> {
    Ok(store
        .run_metrics_with_keys(run, &CLOSED_LOOP_KEYS)?
        .map(|(_, rows)| {
            closed_loop_table(rows.iter().map(|m| (m.key.as_str(), m.value, m.labels.as_str())))
        }))
}
