//! Runs: queue one (`POST /api/v1/runs`), list them (filter by experiment and state, newest
//! first, paginated), one run with its provenance and jobs, and cancel.

use crate::error::{from_body_rejection, ApiError};
use crate::extract::{next_offset, page, run_id, Query};
use crate::state::{ApiConfig, AppState, Caller};
use crate::submit;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use dyad_runner::ContentHash;
use dyad_store::{CancelOutcome, Page, RunFilter, RunRow};
use serde::Deserialize;
use serde_json::{json, Value};

/// A page of runs: (default, most) rows.
pub const PAGE_SIZE: (i64, i64) = (50, 500);

/// Every state a run can be in, in the order a run goes through them.
pub(crate) const STATES: [&str; 5] = ["queued", "running", "succeeded", "failed", "cancelled"];

pub fn run_summary(r: &RunRow) -> Value {
    json!({
        "id": r.id,
        "experiment": r.experiment,
        "state": r.state,
        "created_at": r.created_at,
        "finished_at": r.finished_at,
        "seconds": r.seconds,
        "git_commit": r.git_commit,
        "resumes": r.resumes,
        "jobs": {"executed": r.jobs_executed, "cached": r.jobs_cached, "failed_or_skipped": r.jobs_failed},
        "url": format!("/api/v1/runs/{}", r.id),
    })
}

pub fn not_found(id: i64) -> ApiError {
    ApiError::not_found(
        "run_not_found",
        format!("run {id} does not exist (GET /api/v1/runs lists the runs)"),
    )
}

/// The run, or 404.
pub fn existing(c: &ApiConfig, id: i64) -> Result<RunRow, ApiError> {
    c.store.run(id)?.ok_or_else(|| not_found(id))
}

/// Run `id` as `GET /api/v1/runs/{id}` answers it (the dashboard's run page shows the same).
pub(crate) fn detail(c: &ApiConfig, id: i64) -> Result<Value, ApiError> {
    let r = existing(c, id)?;
    let provenance = match c.store.origin(id)? {
        Some(o) => {
            let mut p: Value = serde_json::from_str(&o.details).unwrap_or_else(|_| json!({}));
            p["experiment_content"] = json!(o.experiment_content);
            p["experiment_hash"] = json!(o.experiment_hash);
            p["host"] = json!(o.host);
            p["git_commit"] = json!(o.git_commit);
            p
        }
        None => Value::Null,
    };
    let jobs: Vec<Value> = c
        .store
        .jobs(id)?
        .into_iter()
        .map(|j| {
            json!({
                "name": j.name,
                "stage": j.stage,
                "state": j.state,
                "cache_hit": j.state == "cached",
                "cache_key": j.cache_key,
                "attempts": j.attempts,
                "started_at": j.started_at,
                "finished_at": j.finished_at,
                "seconds": j.seconds,
                "stderr_tail": j.stderr_tail,
            })
        })
        .collect();
    let mut v = run_summary(&r);
    v["provenance"] = provenance;
    v["cancel_requested"] = json!(c.store.cancel_requested(id)?);
    v["job_list"] = json!(jobs);
    v["links"] = json!({
        "metrics": format!("/api/v1/runs/{id}/metrics"),
        "table": format!("/api/v1/runs/{id}/table"),
        "artifacts": format!("/api/v1/runs/{id}/artifacts"),
    });
    Ok(v)
}

pub async fn create(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, ApiError> {
    let body = body.map_err(|e| from_body_rejection(e.status(), e.body_text()))?;
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let run = s
        .db(move |c| {
            let sub = submit::parse(&content_type, &body, &c.experiments, &submit::DataRoots::of(c))?;
            let extra = [
                ("submitted_by", json!(caller.0)),
                ("submitted_via", json!("http")),
                ("overrides", json!(sub.overrides)),
            ];
            if let Some(sweep) = &sub.sweep {
                let (id, _) =
                    dyad_runner::queue_sweep(&c.store, &sub.file, &sub.content, sweep, &c.build, &extra)?;
                return Ok((format!("/api/v1/sweeps/{id}"), crate::sweeps::queued(c, id)?));
            }
            let hash = ContentHash::of(sub.content.as_bytes());
            let experiment = c.store.experiment(&sub.experiment.name, &sub.content, &hash.0)?;
            let provenance =
                dyad_runner::provenance(&sub.file, &sub.experiment, &sub.content, &c.build, &extra);
            let id = c.store.queue_run(experiment, &provenance)?;
            Ok((format!("/api/v1/runs/{id}"), detail(c, id)?))
        })
        .await?;
    (s.on_queued)();
    let (location, run) = run;
    Ok((StatusCode::CREATED, [(header::LOCATION, location)], Json(run)).into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    experiment: Option<String>,
    state: Option<String>,
    limit: Option<i64>,
    offset: Option<i64>,
}

/// A page of the runs matching `filter`, newest first, and how many match in all; a state that
/// is not one, or an experiment no run has, is refused naming the known values (the listing's
/// and the dashboard's one check).
pub(crate) fn listing(c: &ApiConfig, filter: &RunFilter, p: Page) -> Result<(Vec<RunRow>, i64), ApiError> {
    if let Some(state) = filter.state.as_deref().filter(|st| !STATES.contains(st)) {
        return Err(ApiError::bad(
            "invalid_query",
            format!("state = {state:?}: use one of {}", STATES.join(", ")),
        ));
    }
    let (rows, total) = c.store.runs_page(filter, p)?;
    if let Some(name) = filter.experiment.as_deref().filter(|_| total == 0) {
        let known: Vec<String> = c.store.experiment_names()?.into_iter().map(|e| e.name).collect();
        if !known.iter().any(|k| k == name) {
            return Err(ApiError::bad(
                "invalid_query",
                format!(
                    "experiment = {name:?}: no experiment of that name; known: {}",
                    list_or_none(&known)
                ),
            ));
        }
    }
    Ok((rows, total))
}

pub async fn list(State(s): State<AppState>, Query(q): Query<ListQuery>) -> Result<Json<Value>, ApiError> {
    let p = page(q.limit, q.offset, PAGE_SIZE)?;
    let filter = RunFilter {
        experiment: q.experiment,
        state: q.state,
    };
    s.db(move |c| {
        let (rows, total) = listing(c, &filter, p)?;
        Ok(Json(json!({
            "runs": rows.iter().map(run_summary).collect::<Vec<_>>(),
            "total": total,
            "limit": p.limit,
            "offset": p.offset,
            "next_offset": next_offset(p, rows.len(), total),
        })))
    })
    .await
}

/// `a, b, c`, or `none yet`.
pub(crate) fn list_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none yet".into()
    } else {
        names.join(", ")
    }
}

pub async fn get(State(s): State<AppState>, Path(id): Path<String>) -> Result<Json<Value>, ApiError> {
    let id = run_id(&id)?;
    s.db(move |c| detail(c, id).map(Json)).await
}

pub async fn cancel(State(s): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = run_id(&id)?;
    let outcome = s.db(move |c| Ok(c.store.request_cancel(id)?)).await?;
    match outcome {
        CancelOutcome::Cancelled => {
            Ok((StatusCode::OK, Json(json!({"id": id, "state": "cancelled"}))).into_response())
        }
        CancelOutcome::Requested => Ok((
            StatusCode::ACCEPTED,
            Json(json!({"id": id, "state": "running", "cancel_requested": true})),
        )
            .into_response()),
        CancelOutcome::Finished(state) => Err(ApiError::conflict(
            "run_finished",
            format!("run {id} already ended ({state}): there is nothing to cancel"),
        )),
        CancelOutcome::NotFound => Err(not_found(id)),
    }
}
