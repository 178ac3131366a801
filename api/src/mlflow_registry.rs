//! The read side of MLflow's model registry under `/api/2.0/mlflow/`, answered from our own
//! registry, so a lab script can fetch what the robot runs with the MLflow client
//! (`get_registered_model`, `get_model_version`, `get_model_version_by_alias("st", "robot")`,
//! `search_model_versions`). A version's `source` is its bundle among the run's MLflow
//! artifacts (`mlflow-artifacts:/runs/<run>/<job>`); its status is `READY` when its golden
//! vectors reproduce, else `FAILED_REGISTRATION` with the check's message. Writes stay on
//! `/api/v1/models` (they check manifests and golden vectors and log deployments).

use crate::error::ApiError;
use crate::mlflow::{invalid, millis, missing, request};
use crate::mlflow_filter::{self, RunView, MODEL_VERSIONS};
use crate::state::{ApiConfig, AppState};
use axum::body::Bytes;
use axum::extract::State;
use axum::http::Method;
use axum::Json;
use dyad_store::ModelVersionRow;
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// (default, most) of model-versions/search's `max_results`, MLflow's own.
pub(crate) const VERSIONS_MAX_RESULTS: (i64, i64) = (10_000, 200_000);

/// A model version as MLflow's client reads it, with the aliases that point at it.
fn version_json(c: &ApiConfig, v: &ModelVersionRow, aliases: &[(String, i64)]) -> Result<Value, ApiError> {
    let job = c
        .store
        .run_artifacts_by_job(v.run_id)?
        .into_iter()
        .find(|a| a.hash == v.artifact_hash)
        .map_or_else(|| "package".to_string(), |a| a.job);
    let created = millis(&v.created_at).unwrap_or(0);
    let checked = millis(&v.golden_checked_at).unwrap_or(created);
    let mut tags = vec![
        json!({"key": "dyad.artifact_hash", "value": v.artifact_hash}),
        json!({"key": "dyad.golden_passed", "value": v.golden_passed.to_string()}),
    ];
    if let Some(d) = v.golden_max_abs_diff {
        tags.push(json!({"key": "dyad.golden_max_abs_diff", "value": d.to_string()}));
    }
    Ok(json!({
        "name": v.model,
        "version": v.version.to_string(),
        "creation_timestamp": created,
        "last_updated_timestamp": checked.max(created),
        "user_id": v.registered_by,
        "current_stage": "None",
        "description": "",
        "source": format!("{}/{job}", crate::mlflow_artifacts::artifact_uri(v.run_id)),
        "run_id": v.run_id.to_string(),
        "status": if v.golden_passed { "READY" } else { "FAILED_REGISTRATION" },
        "status_message": v.golden_message,
        "tags": tags,
        "aliases": aliases.iter().filter(|(_, n)| *n == v.version).map(|(a, _)| a.clone()).collect::<Vec<_>>(),
    }))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelQuery {
    name: Option<String>,
}

fn name_of(name: Option<String>) -> Result<String, ApiError> {
    name.filter(|n| !n.is_empty())
        .ok_or_else(|| invalid("give name (GET /api/v1/models lists the models)"))
}

fn model_missing(name: &str) -> ApiError {
    missing(format!(
        "registered model {name:?} does not exist (GET /api/v1/models lists them)"
    ))
}

pub async fn get_registered_model(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: ModelQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    let name = name_of(q.name)?;
    s.db(move |c| {
        let m = c.store.model(&name)?.ok_or_else(|| model_missing(&name))?;
        let aliases = c.store.aliases(&name)?;
        let versions = c.store.model_versions(&name)?;
        let latest: Vec<Value> = versions
            .last()
            .map(|v| version_json(c, v, &aliases))
            .transpose()?
            .into_iter()
            .collect();
        let created = millis(&m.created_at).unwrap_or(0);
        let updated = versions.iter().filter_map(|v| millis(&v.created_at)).max().unwrap_or(created);
        Ok(Json(json!({"registered_model": {
            "name": m.name,
            "creation_timestamp": created,
            "last_updated_timestamp": updated,
            "description": "",
            "latest_versions": latest,
            "aliases": aliases.iter().map(|(a, v)| json!({"alias": a, "version": v.to_string()})).collect::<Vec<_>>(),
            "tags": [],
        }})))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VersionQuery {
    name: Option<String>,
    version: Option<String>,
}

pub async fn get_model_version(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: VersionQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    let name = name_of(q.name)?;
    let text = q.version.unwrap_or_default();
    let version: i64 = text
        .parse()
        .map_err(|_| invalid(format!("version {text:?}: use a version number (1, 2, ...)")))?;
    s.db(move |c| {
        let v = c
            .store
            .model_version(&name, version)?
            .ok_or_else(|| missing(format!("model {name:?} has no version {version}")))?;
        let aliases = c.store.aliases(&name)?;
        Ok(Json(json!({"model_version": version_json(c, &v, &aliases)?})))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AliasQuery {
    name: Option<String>,
    alias: Option<String>,
}

pub async fn get_model_version_by_alias(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: AliasQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    let name = name_of(q.name)?;
    let alias = q
        .alias
        .filter(|a| !a.is_empty())
        .ok_or_else(|| invalid("give alias"))?;
    s.db(move |c| {
        let v = c
            .store
            .alias_version(&name, &alias)?
            .ok_or_else(|| missing(format!("model {name:?} has no alias {alias:?}")))?;
        let aliases = c.store.aliases(&name)?;
        Ok(Json(json!({"model_version": version_json(c, &v, &aliases)?})))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchVersions {
    filter: Option<String>,
    max_results: Option<i64>,
    #[serde(default)]
    order_by: Vec<String>,
    page_token: Option<String>,
}

/// Whether version `v` (as `json`) passes the clauses on its name, run, source, status and
/// number.
fn version_matches(json: &Value, clauses: &[mlflow_filter::Clause]) -> bool {
    let text_of = |k: &str| json[k].as_str().unwrap_or("").to_string();
    let text = BTreeMap::from([
        ("name", text_of("name")),
        ("run_id", text_of("run_id")),
        ("source", text_of("source")),
        ("status", text_of("status")),
    ]);
    let number = |k: &str| json[k].as_f64().unwrap_or(0.0);
    let numbers = BTreeMap::from([
        ("version_number", text_of("version").parse().unwrap_or(0.0)),
        ("creation_timestamp", number("creation_timestamp")),
        ("last_updated_timestamp", number("last_updated_timestamp")),
    ]);
    let none = BTreeMap::new();
    mlflow_filter::matches(
        clauses,
        &RunView {
            metrics: &BTreeMap::new(),
            params: &none,
            tags: &none,
            text: &text,
            numbers: &numbers,
        },
    )
}

/// Model versions matching a filter (`name = 'st'`, `run_id = '7'`), newest first.
pub async fn search_model_versions(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: SearchVersions = request(&method, uri.query().unwrap_or(""), &body)?;
    let clauses = mlflow_filter::parse_for(q.filter.as_deref().unwrap_or(""), &MODEL_VERSIONS)
        .map_err(|e| invalid(format!("filter: {e}")))?;
    if let Some(o) = q.order_by.first() {
        return Err(invalid(format!(
            "order_by {o:?}: model versions come newest first; leave order_by out"
        )));
    }
    let limit = crate::mlflow::max_results(q.max_results, VERSIONS_MAX_RESULTS)?;
    let offset = crate::mlflow::offset_of(q.page_token.as_deref())?;
    s.db(move |c| {
        let mut all = Vec::new();
        for m in c.store.models()? {
            let aliases = c.store.aliases(&m.name)?;
            for v in c.store.model_versions(&m.name)? {
                let j = version_json(c, &v, &aliases)?;
                if version_matches(&j, &clauses) {
                    all.push((v.created_at.clone(), v.id, j));
                }
            }
        }
        all.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));
        let total = all.len();
        let page: Vec<Value> = all
            .into_iter()
            .skip(offset)
            .take(limit)
            .map(|(_, _, j)| j)
            .collect();
        let mut out = json!({"model_versions": page});
        if let Some(t) = crate::mlflow::next_token(
            offset,
            out["model_versions"].as_array().map_or(0, Vec::len),
            total,
        ) {
            out["next_page_token"] = json!(t);
        }
        Ok(Json(out))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // read to refuse unknown fields; no logged model exists to filter
pub struct SearchLoggedModels {
    #[serde(default)]
    experiment_ids: Vec<String>,
    filter: Option<String>,
    datasets: Option<Value>,
    max_results: Option<i64>,
    #[serde(default)]
    order_by: Vec<Value>,
    page_token: Option<String>,
}

/// MLflow 3's logged models: dyad logs none (a run's robot bundle is an artifact, and the
/// registry's versions point at it), so every search is empty. MLflow's client asks this
/// whenever it lists a run's artifacts, to add a logged model's files of the same name.
pub async fn search_logged_models(
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let _: SearchLoggedModels = request(&method, uri.query().unwrap_or(""), &body)?;
    Ok(Json(json!({"models": []})))
}
