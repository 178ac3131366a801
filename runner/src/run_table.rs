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

/// A run's table in the three formats (markdown, CSV, JSON) as `dyad table` prints them: the
/// rMSE table under a line naming the run, or the closed-loop trials; `None` when the run has
/// none (or does not exist).
pub fn rendered_table(store: &Store, run: i64, closed_loop: bool) -> Result<Option<[String; 3]>, StoreError> {
    if closed_loop {
        let t = run_closed_loop(store, run)?.flatten();
        return Ok(t.map(|t| [t.markdown(), t.csv(), t.json()]));
    }
    Ok(run_table(store, run)?.and_then(|t| t.table).map(|t| {
        let head = format!("Synthetic Therapist rMSE of run {run} (test windows, whole target windows)\n\n");
        [head + &t.markdown(), t.csv(), t.json()]
    }))
}

/// What `dyad table` says when no run, or this run, has the table: what is missing, how to
/// get it, and why one run lacks it.
pub fn missing_table(closed_loop: bool) -> [&'static str; 3] {
    if closed_loop {
        [
            "closed-loop trials",
            "add [closedloop] to the experiment",
            "has no closed-loop trials (the experiment needs [closedloop], after [lstm])",
        ]
    } else {
        [
            "an rMSE table",
            "add [windows] and [lstm] to the experiment",
            "has no rMSE table (no lstm fold finished)",
        ]
    }
}
