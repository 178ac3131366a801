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

pub async fn list(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<MetricQuery>,
) -> Result<Json<Value>, ApiError> {
    let id = run_id(&id)?;
    let p = page(q.limit, q.offset, 1000, 10_000)?;
    let filter = MetricFilter {
        key: q.key,
        fold: q.fold,
        step: q.step,
        job: q.job,
    };
    s.db(move |c| {
        existing(c, id)?;
        let m = c.store.metrics_page(id, &filter, p)?;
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
