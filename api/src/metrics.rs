//! `GET /api/v1/runs/{id}/metrics?key=&fold=&step=&job=&limit=&offset=`: a run's metric rows
//! in the order they were recorded, labels as JSON objects.

use crate::error::ApiError;
use crate::extract::{next_offset, page, run_id, Query};
use crate::runs::existing;
use crate::state::AppState;
use axum::extract::{Path, State};
use axum::Json;
use dyad_store::MetricFilter;
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricQuery {
    key: Option<String>,
    fold: Option<String>,
    step: Option<i64>,
    job: Option<String>,
    limit: Option<i64>,
    offset: Option<i64>,
}

/// A page of metric rows: (default, most) rows.
pub const PAGE_SIZE: (i64, i64) = (1000, 10_000);

pub async fn list(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<MetricQuery>,
) -> Result<Json<Value>, ApiError> {
    let id = run_id(&id)?;
    let p = page(q.limit, q.offset, PAGE_SIZE)?;
    let filter = MetricFilter {
        key: q.key,
        fold: q.fold,
        step: q.step,
        job: q.job,
    };
    s.db(move |c| {
        existing(c, id)?;
        let m = c.store.metrics_page(id, &filter, p)?;
        if m.total == 0 {
            unknown_filter(c, id, &filter)?;
        }
        let rows: Vec<Value> = m
            .rows
            .iter()
            .map(|r| {
                json!({
                    "id": r.id,
                    "job": r.job,
                    "key": r.key,
                    "value": r.value,
                    "step": r.step,
                    "labels": serde_json::from_str::<Value>(&r.labels).unwrap_or_else(|_| json!(r.labels)),
                })
            })
            .collect();
        Ok(Json(json!({
            "run": id,
            "metrics": rows,
            "total": m.total,
            "limit": p.limit,
            "offset": p.offset,
            "next_offset": next_offset(p, m.rows.len(), m.total),
        })))
    })
    .await
}

/// A `fold` or `job` filter that names nothing the run has is a 400 listing what it has (an
/// empty page would read as "no metrics yet").
fn unknown_filter(c: &crate::state::ApiConfig, id: i64, filter: &MetricFilter) -> Result<(), ApiError> {
    if filter.fold.is_none() && filter.job.is_none() {
        return Ok(());
    }
    let jobs: Vec<String> = c.store.jobs(id)?.into_iter().map(|j| j.name).collect();
    let folds: Vec<String> = jobs
        .iter()
        .filter_map(|j| j.strip_prefix("lstm_").map(String::from))
        .collect();
    if let Some(fold) = filter.fold.as_deref().filter(|f| !folds.iter().any(|x| x == f)) {
        return Err(ApiError::bad(
            "invalid_query",
            format!(
                "fold = {fold:?}: run {id} has no such fold; its folds: {}",
                crate::runs::list_or_none(&folds)
            ),
        ));
    }
    if let Some(job) = filter.job.as_deref().filter(|j| !jobs.iter().any(|x| x == j)) {
        return Err(ApiError::bad(
            "invalid_query",
            format!(
                "job = {job:?}: run {id} has no such job; its jobs: {}",
                crate::runs::list_or_none(&jobs)
            ),
        ));
    }
    Ok(())
}
