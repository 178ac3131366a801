//! The writes MLflow's client makes on a run that a lab may want (issue 26.10), each with the
//! token: tag it (`set_tag`; `mlflow.note.content` is MLflow's note on a run), untag it, and
//! delete it softly or restore it (a deleted run leaves runs/search's default view and
//! `/api/v1/runs`, and stays readable by id). Runs, metrics and params are the runner's to write.

use crate::error::ApiError;
use crate::mlflow::{invalid, missing, request, BUILT_IN_TAGS};
use crate::state::AppState;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::Method;
use axum::Json;
use dyad_store::LifecycleChange;
use serde::Deserialize;
use serde_json::{json, Value};

/// MLflow's own limits on a tag.
const MAX_KEY_CHARS: usize = 250;
const MAX_VALUE_CHARS: usize = 8000;

fn no_run(id: i64) -> ApiError {
    missing(format!("run {id} does not exist"))
}

fn id_of(run_id: Option<&str>, run_uuid: Option<&str>) -> Result<i64, ApiError> {
    let text = run_id.or(run_uuid).ok_or_else(|| invalid("give run_id"))?;
    text.parse().map_err(|_| {
        invalid(format!(
            "run_id {text:?}: use a run's id (runs/search lists them)"
        ))
    })
}

fn check_key(key: &str) -> Result<(), ApiError> {
    if key.is_empty() || key.chars().count() > MAX_KEY_CHARS {
        return Err(invalid(format!(
            "key {key:?}: use 1..={MAX_KEY_CHARS} characters"
        )));
    }
    if BUILT_IN_TAGS.contains(&key) {
        return Err(invalid(format!(
            "key {key:?} is made from the run itself and cannot be set: use another key"
        )));
    }
    Ok(())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetTag {
    run_id: Option<String>,
    run_uuid: Option<String>,
    key: String,
    value: String,
}

pub async fn set_tag(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: SetTag = request(&method, uri.query().unwrap_or(""), &body)?;
    let id = id_of(q.run_id.as_deref(), q.run_uuid.as_deref())?;
    check_key(&q.key)?;
    if q.value.chars().count() > MAX_VALUE_CHARS {
        return Err(invalid(format!(
            "value of tag {:?}: {} characters, over {MAX_VALUE_CHARS}",
            q.key,
            q.value.chars().count()
        )));
    }
    s.db(move |c| match c.store.set_run_tag(id, &q.key, &q.value)? {
        true => Ok(Json(json!({}))),
        false => Err(no_run(id)),
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeleteTag {
    run_id: Option<String>,
    run_uuid: Option<String>,
    key: String,
}

pub async fn delete_tag(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: DeleteTag = request(&method, uri.query().unwrap_or(""), &body)?;
    let id = id_of(q.run_id.as_deref(), q.run_uuid.as_deref())?;
    check_key(&q.key)?;
    s.db(move |c| match c.store.delete_run_tag(id, &q.key)? {
        Some(true) => Ok(Json(json!({}))),
        Some(false) => Err(missing(format!("run {id} has no tag {:?}", q.key))),
        None => Err(no_run(id)),
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunOnly {
    run_id: Option<String>,
    run_uuid: Option<String>,
}

async fn lifecycle(
    s: AppState,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
    deleted: bool,
) -> Result<Json<Value>, ApiError> {
    let q: RunOnly = request(&method, uri.query().unwrap_or(""), &body)?;
    let id = id_of(q.run_id.as_deref(), q.run_uuid.as_deref())?;
    s.db(move |c| match c.store.set_run_deleted(id, deleted)? {
        LifecycleChange::Done => Ok(Json(json!({}))),
        LifecycleChange::NoSuchRun => Err(no_run(id)),
        LifecycleChange::NotFinished(state) => Err(ApiError::bad(
            "INVALID_STATE",
            format!("run {id} is {state}: only a finished run is deleted or restored (cancel it first)"),
        )),
    })
    .await
}

pub async fn delete_run(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    lifecycle(s, method, uri, body, true).await
}

pub async fn restore_run(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    lifecycle(s, method, uri, body, false).await
}
