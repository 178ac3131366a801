//! MLflow's runs/search with a clause or an order on a metric, in SQL (issue 19.12). A metric's
//! latest value is in SQL only for finished runs whose values were made from their view
//! (`dyad_store::RunLatest`, written here the first time a search meets such a run: a finished
//! run's view never changes). So a search covers two sides: the made runs, searched and ordered
//! by SQL on the `(name, value)` index, and the rest (unfinished runs; a finished run with a
//! value that is not finite), read as views and checked in memory. A page of the union is the
//! same page as over all runs, because SQL orders the made side as [`sorted`] orders views.

use crate::error::ApiError;
use crate::mlflow::{sorted, views, MlflowRun, Search};
use crate::state::ApiConfig;
use crate::table_cache::is_final;
use dyad_store::search::{LatestSide, RunSearch, SearchRow};
use dyad_store::{Page, RunLatest};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// Finished runs whose latest values are written in one transaction: a first search over a
/// large store holds the write lock in short turns.
const RUNS_PER_WRITE: usize = 50;

/// The page of `q`, `search` being its clauses and order as SQL (some on a metric).
pub(crate) fn search(
    c: &ApiConfig,
    q: &Search,
    search: RunSearch,
    experiment_ids: &BTreeMap<String, String>,
) -> Result<(Vec<Arc<MlflowRun>>, Option<String>), ApiError> {
    let rest = rest_made_first(c, &search, experiment_ids)?;
    let rest: Vec<Arc<MlflowRun>> = rest.into_iter().filter(|r| r.matches(&q.clauses)).collect();
    let sql_page = |limit: usize, offset: usize| -> Result<Vec<SearchRow>, ApiError> {
        let (Ok(limit), Ok(offset)) = (i64::try_from(limit), i64::try_from(offset)) else {
            return Ok(vec![]);
        };
        Ok(c.store.search_runs(&RunSearch {
            page: Some(Page { limit, offset }),
            latest: LatestSide::Made,
            ..search.clone()
        })?)
    };
    let end = q.offset.saturating_add(q.limit);
    if rest.is_empty() {
        // All on the made side: the page (and one run more, to know whether another follows).
        let mut rows = sql_page(q.limit.saturating_add(1), q.offset)?;
        let more = rows.len() > q.limit;
        rows.truncate(q.limit);
        return Ok((views(c, rows, experiment_ids)?, more.then(|| end.to_string())));
    }
    // The union's first `end + 1` runs are among the made side's first `end + 1` and the rest.
    let made = views(c, sql_page(end.saturating_add(1), 0)?, experiment_ids)?;
    let made_ids: BTreeSet<i64> = made.iter().map(|r| r.row.id).collect();
    // A run made by another request meanwhile is on both sides: once is enough.
    let rest = rest.into_iter().filter(|r| !made_ids.contains(&r.row.id));
    let all = sorted(made.into_iter().chain(rest).collect(), &q.order);
    let more = all.len() > end;
    let page = all.into_iter().skip(q.offset).take(q.limit).collect();
    Ok((page, more.then(|| end.to_string())))
}

/// The runs of the search's experiments (and lifecycle) whose latest values are not made, after making those of the
/// finished ones: their views, for the caller to check in memory.
fn rest_made_first(
    c: &ApiConfig,
    search: &RunSearch,
    experiment_ids: &BTreeMap<String, String>,
) -> Result<Vec<Arc<MlflowRun>>, ApiError> {
    let rows = c.store.search_runs(&RunSearch {
        experiments: search.experiments.clone(),
        latest: LatestSide::NotMade,
        lifecycle: search.lifecycle,
        ..RunSearch::default()
    })?;
    let (finished, running): (Vec<SearchRow>, Vec<SearchRow>) =
        rows.into_iter().partition(|r| is_final(&r.state));
    let mut rest = Vec::new();
    for chunk in finished.chunks(RUNS_PER_WRITE) {
        let runs = views(c, chunk.to_vec(), experiment_ids)?;
        let latest: Vec<RunLatest> = runs
            .iter()
            .map(|r| RunLatest {
                row: r.row.clone(),
                values: r.latest.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            })
            .collect();
        let made: BTreeSet<i64> = c.store.put_latest(&latest)?.into_iter().collect();
        rest.extend(runs.into_iter().filter(|r| !made.contains(&r.row.id)));
    }
    rest.extend(views(c, running, experiment_ids)?);
    Ok(rest)
}
