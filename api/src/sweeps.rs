//! Sweeps over HTTP (issue 25): `POST /api/v1/runs` with a `[sweep]` file queues one
//! ([`queued`]); `GET /api/v1/sweeps` lists them, `GET /api/v1/sweeps/{id}` is the answer
//! (`dyad sweep`'s table, by the runner's own code), `POST /api/v1/sweeps/{id}/cancel` cancels
//! every run of one.

use crate::error::ApiError;
use crate::state::{ApiConfig, AppState};
use crate::table::{format_of, respond, TableQuery};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use dyad_runner::SweepMetric;
use dyad_store::{CancelOutcome, RunRow, SweepRow};
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;

pub fn sweep_id(text: &str) -> Result<i64, ApiError> {
    text.parse::<i64>().ok().filter(|id| *id > 0).ok_or_else(|| {
        ApiError::bad(
            "invalid_sweep_id",
            format!(
                "sweep id {text:?} is not a sweep id: use a positive integer (GET /api/v1/sweeps lists them)"
            ),
        )
    })
}

fn not_found(id: i64) -> ApiError {
    ApiError::not_found(
        "sweep_not_found",
        format!("no sweep {id} (GET /api/v1/sweeps lists them)"),
    )
}

/// How many of `runs` are in each state.
pub(crate) fn state_counts(runs: &[RunRow]) -> BTreeMap<&str, usize> {
    let mut states = BTreeMap::new();
    for r in runs {
        *states.entry(r.state.as_str()).or_default() += 1;
    }
    states
}

/// The `by` query parameter: `position` (the default) or `velocity`.
pub(crate) fn metric_of(by: Option<&str>) -> Result<SweepMetric, ApiError> {
    by.unwrap_or("position")
        .parse()
        .map_err(|e: String| ApiError::bad("invalid_query", format!("by = {e}")))
}

/// A sweep with its runs' ids and how many are in each state.
fn summary(c: &ApiConfig, s: &SweepRow) -> Result<Value, ApiError> {
    let runs = c.store.sweep_runs(s.id)?;
    let states = state_counts(&runs);
    Ok(json!({
        "id": s.id,
        "name": s.name,
        "mode": s.mode,
        "keys": s.keys,
        "created_at": s.created_at,
        "runs": runs.iter().map(|r| r.id).collect::<Vec<_>>(),
        "states": states,
        "links": {
            "self": format!("/api/v1/sweeps/{}", s.id),
            "cancel": format!("/api/v1/sweeps/{}/cancel", s.id),
            "dashboard": format!("/sweeps/{}", s.id),
        },
    }))
}

/// What `POST /api/v1/runs` answers for a sweep it queued.
pub fn queued(c: &ApiConfig, id: i64) -> Result<Value, ApiError> {
    let sweep = c.store.sweep(id)?.ok_or_else(|| not_found(id))?;
    Ok(json!({ "sweep": summary(c, &sweep)? }))
}

pub async fn list(State(s): State<AppState>) -> Result<Json<Value>, ApiError> {
    s.db(|c| {
        let sweeps = c.store.sweeps()?;
        let listed = sweeps
            .iter()
            .map(|sw| summary(c, sw))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Json(json!({ "sweeps": listed })))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepQuery {
    format: Option<String>,
    by: Option<String>,
}

pub async fn get(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<SweepQuery>,
) -> Result<Response, ApiError> {
    let id = sweep_id(&id)?;
    let (format, content_type) = format_of(TableQuery { format: q.format })?;
    let metric = metric_of(q.by.as_deref())?;
    let table = s
        .db(move |c| dyad_runner::sweep_table(&c.store, id, metric)?.ok_or_else(|| not_found(id)))
        .await?;
    Ok(respond(&table, &format, content_type))
}

/// Cancels each run of the sweep: queued ones at once, running ones by a request their runner
/// honours (202 while any is still stopping).
pub async fn cancel(State(s): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = sweep_id(&id)?;
    let outcomes = s
        .db(move |c| c.store.cancel_sweep(id)?.ok_or_else(|| not_found(id)))
        .await?;
    let stopping = outcomes.iter().any(|(_, o)| *o == CancelOutcome::Requested);
    let runs: Vec<Value> = outcomes
        .iter()
        .map(|(run, o)| {
            let (state, cancel_requested) = match o {
                CancelOutcome::Cancelled => ("cancelled".to_string(), false),
                CancelOutcome::Requested => ("running".to_string(), true),
                CancelOutcome::Finished(state) => (state.clone(), false),
                CancelOutcome::NotFound => ("gone".to_string(), false),
            };
            json!({"id": run, "state": state, "cancel_requested": cancel_requested})
        })
        .collect();
    let status = if stopping {
        StatusCode::ACCEPTED
    } else {
        StatusCode::OK
    };
    Ok((status, Json(json!({"id": id, "runs": runs}))).into_response())
}
