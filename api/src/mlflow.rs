//! The read side of MLflow's tracking REST API under `/api/2.0/mlflow/`, enough for the real
//! MLflow client to list experiments, search runs by metric, params and tags, read a run and
//! its metric history.
//!
//! The mapping: an MLflow experiment is a dyad experiment name (every version of its file);
//! a run is a dyad run (id as a string). A metric row's MLflow key is its key with its labels
//! (`st_rmse/fold=all/joint=1/quantity=position/unit=deg`); a run with an rMSE table also has
//! `position_rmse_deg` / `velocity_rmse_deg_s` (the all-dyads model, mean of the four joints)
//! and `loo_position_rmse_deg` / `loo_velocity_rmse_deg_s` (mean over the leave-one-out folds).
//! A run's parameters are its experiment's keys as written (`lstm.epochs`, overrides applied,
//! from the moment it is queued) and each job's as `<job>.<key>`. Errors use MLflow's codes.
//!
//! runs/search is SQL ([`dyad_store::search`]) for the experiments, the clauses on attributes,
//! tags and parameters, the order and the page; clauses and orders on metrics are decided on the
//! runs' views ([`RunViews`](crate::RunViews) keeps those of finished runs), and the answers are those of the
//! in-memory search it replaced (`tests::mlflow_search_in_sql_answers_as_the_search_in_memory`).

use crate::error::ApiError;
use crate::mlflow_filter::{self, RunView};
use crate::state::{ApiConfig, AppState};
use crate::table_cache::is_final;
use axum::body::Bytes;
use axum::extract::State;
use axum::http::{header, Method};
use axum::response::{IntoResponse, Response};
use axum::Json;
use dyad_store::search::{
    LatestSide, Lifecycle, RunSearch, RunViewData, SearchClause, SearchField, SearchOp, SearchRow,
    SearchValue,
};
use dyad_store::ExperimentName;
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::sync::Arc;

/// MLflow's code for a request whose values are wrong.
pub(crate) fn invalid(message: impl Into<String>) -> ApiError {
    ApiError::bad("INVALID_PARAMETER_VALUE", message)
}

/// MLflow's code for what does not exist.
pub(crate) fn missing(message: impl Into<String>) -> ApiError {
    ApiError::not_found("RESOURCE_DOES_NOT_EXIST", message)
}

/// Milliseconds since the epoch of the store's `YYYY-MM-DDTHH:MM:SS.fffZ` times.
pub(crate) fn millis(t: &str) -> Option<i64> {
    let (date, time) = t.trim_end_matches('Z').split_once('T')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let mut parts = time.split(':');
    let (h, min) = (
        parts.next()?.parse::<i64>().ok()?,
        parts.next()?.parse::<i64>().ok()?,
    );
    let secs: f64 = parts.next()?.parse().ok()?;
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 86_400 + h * 3600 + min * 60) as f64 * 1000.0 + secs * 1000.0).round() as i64)
}

/// The labels of an MLflow metric name (`st_rmse/fold=all/joint=1`) as the runner stores them,
/// each value text (`{"fold":"all","joint":"1"}`, keys sorted); `None` when a part is not
/// `name=value`. Its [`metric_key`] is the name again.
fn labels_text(name: &str) -> Option<String> {
    let labels: Option<BTreeMap<&str, &str>> =
        name.split('/').skip(1).map(|part| part.split_once('=')).collect();
    serde_json::to_string(&labels?).ok()
}

/// A metric row's MLflow key: the key, then each label as `/name=value` in label order.
pub fn metric_key(key: &str, labels: &str) -> String {
    let l: BTreeMap<String, Value> = serde_json::from_str(labels).unwrap_or_default();
    l.iter().fold(key.to_string(), |k, (name, v)| {
        let v = v.as_str().map_or_else(|| v.to_string(), str::to_string);
        format!("{k}/{name}={v}")
    })
}

fn status(state: &str) -> &'static str {
    match state {
        "queued" => "SCHEDULED",
        "running" => "RUNNING",
        "succeeded" => "FINISHED",
        "failed" => "FAILED",
        _ => "KILLED",
    }
}

fn experiment_json(e: &ExperimentName) -> Value {
    let t = millis(&e.created_at).unwrap_or(0);
    json!({
        "experiment_id": e.id.to_string(),
        "name": e.name,
        "artifact_location": "",
        "lifecycle_stage": "active",
        "creation_time": t,
        "last_update_time": t,
        "tags": [{"key": "dyad.runs", "value": e.runs.to_string()}],
    })
}

/// Whether an experiment passes an experiments/search filter (name, times, its `dyad.runs` tag).
fn experiment_matches(e: &ExperimentName, clauses: &[mlflow_filter::Clause]) -> bool {
    let t = millis(&e.created_at).unwrap_or(0) as f64;
    let none = BTreeMap::new();
    let tags = BTreeMap::from([("dyad.runs".to_string(), e.runs.to_string())]);
    let text = BTreeMap::from([("name", e.name.clone())]);
    let numbers = BTreeMap::from([("creation_time", t), ("last_update_time", t)]);
    mlflow_filter::matches(
        clauses,
        &RunView {
            metrics: &BTreeMap::new(),
            params: &none,
            tags: &tags,
            text: &text,
            numbers: &numbers,
        },
    )
}

/// One run as MLflow sees it, with what a filter is checked against, and its JSON (written
/// once: a finished run's view is kept in [`RunViews`](crate::RunViews)).
pub(crate) struct MlflowRun {
    pub(crate) row: SearchRow,
    experiment_id: String,
    user: String,
    metrics: BTreeMap<String, (f64, i64)>,
    /// Each metric's latest value, by MLflow name: what a metric clause or order reads.
    pub(crate) latest: BTreeMap<String, f64>,
    params: BTreeMap<String, String>,
    tags: BTreeMap<String, String>,
    /// The attributes a filter reads, made once with the view (a search checks every
    /// candidate's).
    text: BTreeMap<&'static str, String>,
    numbers: BTreeMap<&'static str, f64>,
    /// Kept as shared bytes: a search's reply sends each page's texts without copying them.
    json: Bytes,
}

/// The view of `row` from its stored metric rows, parameters and provenance.
fn view(row: SearchRow, experiment_id: String, data: RunViewData) -> MlflowRun {
    let rows = data.metrics;
    let mut metrics: BTreeMap<String, (f64, i64)> = BTreeMap::new();
    for m in &rows {
        let step = m.step.unwrap_or(0);
        let entry = metrics
            .entry(metric_key(&m.key, &m.labels))
            .or_insert((m.value, step));
        // MLflow's "latest" value: the highest step, the last recorded among equals.
        if step >= entry.1 {
            *entry = (m.value, step);
        }
    }
    if let Some(t) = dyad_runner::st_table(rows.iter().map(|m| (m.key.as_str(), m.value, m.labels.as_str())))
    {
        if let Some(all) = t.rows.iter().find(|r| r.fold == "all") {
            metrics.insert("position_rmse_deg".into(), (all.position_mean, 0));
            metrics.insert("velocity_rmse_deg_s".into(), (all.velocity_mean, 0));
        }
        if let (Some(p), Some(v)) = (t.loo_position, t.loo_velocity) {
            metrics.insert("loo_position_rmse_deg".into(), (p.0, 0));
            metrics.insert("loo_velocity_rmse_deg_s".into(), (v.0, 0));
        }
    }
    // The run's own parameters (no job) by their keys, a job's as `job.key`; the run's own win
    // a shared name, as in the SQL search (`dyad_store::search`).
    let (own, by_job): (Vec<_>, Vec<_>) = data.params.into_iter().partition(|(job, _, _)| job.is_empty());
    let params = by_job
        .into_iter()
        .chain(own)
        .map(|(job, key, value)| {
            let value = match serde_json::from_str::<Value>(&value) {
                Ok(Value::String(s)) => s,
                _ => value,
            };
            let name = if job.is_empty() {
                key
            } else {
                format!("{job}.{key}")
            };
            (name, value)
        })
        .collect();
    let provenance: Value = data
        .provenance
        .and_then(|p| serde_json::from_str(&p).ok())
        .unwrap_or(Value::Null);
    let user = provenance["submitted_by"].as_str().unwrap_or("").to_string();
    // The tags a lab member set, then the ones every run has (those keys are refused on
    // set-tag, so none is shadowed).
    let mut tags: BTreeMap<String, String> = data.tags.into_iter().collect();
    tags.extend([
        (
            "mlflow.runName".to_string(),
            format!("{}-{}", row.experiment, row.id),
        ),
        ("mlflow.user".to_string(), user.clone()),
        ("mlflow.source.git.commit".to_string(), row.git_commit.clone()),
        ("dyad.experiment".to_string(), row.experiment.clone()),
        ("dyad.state".to_string(), row.state.clone()),
    ]);
    if let Some(sweep) = row.sweep_id {
        tags.insert("dyad.sweep".to_string(), sweep.to_string());
    }
    let latest = metrics.iter().map(|(k, (v, _))| (k.clone(), *v)).collect();
    let mut run = MlflowRun {
        row,
        experiment_id,
        user,
        metrics,
        latest,
        params,
        tags,
        text: BTreeMap::new(),
        numbers: BTreeMap::new(),
        json: Bytes::new(),
    };
    run.text = BTreeMap::from([
        ("status", status(&run.row.state).to_string()),
        ("run_name", run.tags["mlflow.runName"].clone()),
        ("run_id", run.row.id.to_string()),
        ("user_id", run.user.clone()),
    ]);
    run.numbers = BTreeMap::from([("start_time", run.start() as f64)]);
    if let Some(end) = run.end() {
        run.numbers.insert("end_time", end as f64);
    }
    run.json = Bytes::from(run.json_value().to_string());
    run
}

/// The views of `rows` in their order: a finished run's from the cache when its row is the
/// one cached, the others read in one batch (and the finished ones kept).
pub(crate) fn views(
    c: &ApiConfig,
    rows: Vec<SearchRow>,
    experiment_ids: &BTreeMap<String, String>,
) -> Result<Vec<Arc<MlflowRun>>, ApiError> {
    let mut out: Vec<Option<Arc<MlflowRun>>> = c.run_views.get_all(&rows);
    let missing: Vec<i64> = rows
        .iter()
        .zip(&out)
        .filter(|(_, v)| v.is_none())
        .map(|(r, _)| r.id)
        .collect();
    if !missing.is_empty() {
        let mut data: BTreeMap<i64, RunViewData> = c
            .store
            .run_view_data(&missing)?
            .into_iter()
            .map(|d| (d.id, d))
            .collect();
        for (row, slot) in rows.into_iter().zip(out.iter_mut()) {
            if slot.is_some() {
                continue;
            }
            let Some(d) = data.remove(&row.id) else {
                continue;
            };
            let experiment_id = experiment_ids.get(&row.experiment).cloned().unwrap_or_default();
            let v = Arc::new(view(row, experiment_id, d));
            if is_final(&v.row.state) {
                c.run_views.put(v.clone());
            }
            *slot = Some(v);
        }
    }
    Ok(out.into_iter().flatten().collect())
}

impl MlflowRun {
    /// The run's id and its MLflow JSON (for the tests).
    #[cfg(test)]
    pub(crate) fn id_and_json(&self) -> (i64, &str) {
        (
            self.row.id,
            std::str::from_utf8(&self.json).expect("JSON is text"),
        )
    }

    fn start(&self) -> i64 {
        millis(&self.row.created_at).unwrap_or(0)
    }

    fn end(&self) -> Option<i64> {
        self.row.finished_at.as_deref().and_then(millis)
    }

    fn json_value(&self) -> Value {
        let id = self.row.id.to_string();
        let mut info = json!({
            "run_id": id,
            "run_uuid": id,
            "run_name": self.tags["mlflow.runName"],
            "experiment_id": self.experiment_id,
            "user_id": self.user,
            "status": status(&self.row.state),
            "start_time": self.start(),
            "artifact_uri": crate::mlflow_artifacts::artifact_uri(self.row.id),
            "lifecycle_stage": if self.row.deleted_at.is_some() { "deleted" } else { "active" },
        });
        if let Some(end) = self.end() {
            info["end_time"] = json!(end);
        }
        let kv = |m: &BTreeMap<String, String>| -> Vec<Value> {
            m.iter().map(|(k, v)| json!({"key": k, "value": v})).collect()
        };
        let metrics: Vec<Value> = self
            .metrics
            .iter()
            .map(|(k, (v, step))| json!({"key": k, "value": v, "timestamp": self.start(), "step": step}))
            .collect();
        json!({
            "info": info,
            "data": {"metrics": metrics, "params": kv(&self.params), "tags": kv(&self.tags)},
            "inputs": {},
        })
    }

    pub(crate) fn matches(&self, clauses: &[mlflow_filter::Clause]) -> bool {
        mlflow_filter::matches(
            clauses,
            &RunView {
                metrics: &self.latest,
                params: &self.params,
                tags: &self.tags,
                text: &self.text,
                numbers: &self.numbers,
            },
        )
    }
}

/// Reads the request as MLflow's client sends it: a JSON body for POST, the query for GET.
pub(crate) fn request<T: serde::de::DeserializeOwned>(
    method: &Method,
    query: &str,
    body: &Bytes,
) -> Result<T, ApiError> {
    if method == Method::POST && !body.is_empty() {
        serde_json::from_slice(body).map_err(|e| invalid(crate::error::json_wording(&e.to_string())))
    } else {
        // Repeated keys (experiment_ids=1&experiment_ids=2) become a list.
        let mut map: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let decode = |s: &str| percent_decode(&s.replace('+', " "));
            map.entry(decode(k)).or_default().push(decode(v));
        }
        let obj: serde_json::Map<String, Value> = map
            .into_iter()
            .map(|(k, mut v)| {
                let v = if LIST_FIELDS.contains(&k.as_str()) {
                    json!(v)
                } else if NUMBER_FIELDS.contains(&k.as_str()) {
                    let last = v.pop().unwrap_or_default();
                    last.parse::<i64>()
                        .map(Value::from)
                        .unwrap_or(Value::String(last))
                } else {
                    json!(v.pop().unwrap_or_default())
                };
                (k, v)
            })
            .collect();
        serde_json::from_value(Value::Object(obj)).map_err(|e| {
            invalid(format!(
                "the query: {}",
                dyad_runner::plain_wording(&e.to_string())
            ))
        })
    }
}

const LIST_FIELDS: [&str; 2] = ["experiment_ids", "order_by"];
const NUMBER_FIELDS: [&str; 1] = ["max_results"];

/// The `max_results` of each search: (default, most), MLflow's own (the OpenAPI document
/// states them).
pub(crate) const EXPERIMENTS_MAX_RESULTS: (i64, i64) = (1000, 50_000);
pub(crate) const RUNS_MAX_RESULTS: (i64, i64) = (1000, 50_000);
pub(crate) const HISTORY_MAX_RESULTS: (i64, i64) = (25_000, 1_000_000);

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |x: u8| (x as char).to_digit(16);
        match (
            b[i],
            b.get(i + 1).copied().and_then(hex),
            b.get(i + 2).copied().and_then(hex),
        ) {
            (b'%', Some(h), Some(l)) => {
                out.push((h * 16 + l) as u8);
                i += 3;
            }
            (x, _, _) => {
                out.push(x);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

pub(crate) fn offset_of(token: Option<&str>) -> Result<usize, ApiError> {
    match token.filter(|t| !t.is_empty()) {
        None => Ok(0),
        Some(t) => t
            .parse()
            .map_err(|_| invalid(format!("page_token {t:?} is not one this server gave out"))),
    }
}

pub(crate) fn max_results(n: Option<i64>, (default, max): (i64, i64)) -> Result<usize, ApiError> {
    let n = n.unwrap_or(default);
    if (1..=max).contains(&n) {
        Ok(n as usize)
    } else {
        Err(invalid(format!("max_results = {n}: use 1..={max}")))
    }
}

pub(crate) fn next_token(offset: usize, returned: usize, total: usize) -> Option<String> {
    (offset + returned < total).then(|| (offset + returned).to_string())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchExperiments {
    max_results: Option<i64>,
    page_token: Option<String>,
    filter: Option<String>,
    view_type: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    order_by: Vec<String>,
}

pub async fn search_experiments(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: SearchExperiments = request(&method, uri.query().unwrap_or(""), &body)?;
    let clauses = mlflow_filter::parse_for(q.filter.as_deref().unwrap_or(""), &mlflow_filter::EXPERIMENTS)
        .map_err(|e| invalid(format!("filter: {e}")))?;
    let limit = max_results(q.max_results, EXPERIMENTS_MAX_RESULTS)?;
    let offset = offset_of(q.page_token.as_deref())?;
    let deleted_only = q.view_type.as_deref() == Some("DELETED_ONLY");
    s.db(move |c| {
        let all = if deleted_only {
            vec![]
        } else {
            c.store.experiment_names()?
        };
        let all: Vec<ExperimentName> = all
            .into_iter()
            .filter(|e| experiment_matches(e, &clauses))
            .collect();
        let page: Vec<Value> = all.iter().skip(offset).take(limit).map(experiment_json).collect();
        let mut out = json!({"experiments": page});
        if let Some(t) = next_token(offset, page.len(), all.len()) {
            out["next_page_token"] = json!(t);
        }
        Ok(Json(out))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentQuery {
    experiment_id: Option<String>,
    experiment_name: Option<String>,
}

pub async fn get_experiment(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: ExperimentQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    s.db(move |c| {
        let all = c.store.experiment_names()?;
        let found = match (&q.experiment_id, &q.experiment_name) {
            (Some(id), _) => all.iter().find(|e| e.id.to_string() == *id),
            (None, Some(name)) => all.iter().find(|e| e.name == *name),
            (None, None) => return Err(invalid("give experiment_id or experiment_name")),
        };
        let e = found.ok_or_else(|| missing("no such experiment"))?;
        Ok(Json(json!({"experiment": experiment_json(e)})))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SearchRuns {
    #[serde(default)]
    experiment_ids: Vec<String>,
    filter: Option<String>,
    run_view_type: Option<String>,
    max_results: Option<i64>,
    #[serde(default)]
    order_by: Vec<String>,
    page_token: Option<String>,
}

/// A number or a text to sort by, either missing.
type SortKey = (Option<f64>, Option<String>);

/// `attributes.start_time DESC`, `metrics.rmse`, `params.x ASC`: one sort key.
fn order_key(r: &MlflowRun, field: &str) -> SortKey {
    let (entity, key) = field.split_once('.').unwrap_or(("attributes", field));
    let key = key.trim_matches('`').trim_matches('"');
    match entity.to_ascii_lowercase().as_str() {
        "metric" | "metrics" => (r.latest.get(key).copied(), None),
        "param" | "params" => (None, r.params.get(key).cloned()),
        "tag" | "tags" => (None, r.tags.get(key).cloned()),
        _ => match key {
            "end_time" => (r.end().map(|v| v as f64), None),
            "run_name" => (None, Some(r.tags["mlflow.runName"].clone())),
            "status" => (None, Some(status(&r.row.state).to_string())),
            _ => (Some(r.start() as f64), None),
        },
    }
}

/// The tags every run has, made from its row: `runs/set-tag` refuses these keys.
pub(crate) const BUILT_IN_TAGS: [&str; 6] = [
    "mlflow.runName",
    "mlflow.user",
    "mlflow.source.git.commit",
    "dyad.experiment",
    "dyad.state",
    "dyad.sweep",
];

/// The SQL field of a tag: one of those made from the run's row, else one a lab member set.
fn tag_field(key: &str) -> SearchField {
    match key {
        "mlflow.runName" => SearchField::RunName,
        "mlflow.user" => SearchField::User,
        "mlflow.source.git.commit" => SearchField::GitCommit,
        "dyad.experiment" => SearchField::Experiment,
        "dyad.state" => SearchField::State,
        "dyad.sweep" => SearchField::Sweep,
        _ => SearchField::Tag(key.to_string()),
    }
}

/// The SQL sort key of an `order_by` field, as [`order_key`] reads it (a metric's only on the
/// runs whose latest values are made, see [`crate::mlflow_latest`]).
fn sql_order(field: &str) -> Option<SearchField> {
    let (entity, key) = field.split_once('.').unwrap_or(("attributes", field));
    let key = key.trim_matches('`').trim_matches('"');
    Some(match entity.to_ascii_lowercase().as_str() {
        "metric" | "metrics" => SearchField::Metric(key.to_string()),
        "param" | "params" => SearchField::Param(key.to_string()),
        "tag" | "tags" => tag_field(key),
        _ => match key {
            "end_time" => SearchField::EndText,
            "run_name" => SearchField::RunName,
            "status" => SearchField::Status,
            _ => SearchField::StartText,
        },
    })
}

/// A filter clause as SQL, when SQL decides it exactly as [`MlflowRun::matches`] does; `None`
/// for a comparison with a number that is not finite, a metric compared otherwise than with a
/// number, and ILIKE with a pattern beyond ASCII (SQLite folds ASCII case only). A metric's
/// clause holds only on the runs whose latest values are made (see [`crate::mlflow_latest`]).
fn sql_clause(c: &mlflow_filter::Clause) -> Option<SearchClause> {
    use mlflow_filter::{Entity, Value as V};
    let field = match c.entity {
        Entity::Metric => {
            let comparison = matches!(c.op.as_str(), "=" | "!=" | "<" | "<=" | ">" | ">=");
            if !comparison || !matches!(c.value, V::Number(_)) {
                return None;
            }
            SearchField::Metric(c.key.clone())
        }
        Entity::Param => SearchField::Param(c.key.clone()),
        Entity::Tag => tag_field(&c.key),
        Entity::Attribute => match c.key.as_str() {
            "start_time" => SearchField::StartMs,
            "end_time" => SearchField::EndMs,
            "status" => SearchField::Status,
            "run_name" => SearchField::RunName,
            "run_id" => SearchField::RunId,
            "user_id" => SearchField::User,
            _ => return None,
        },
    };
    let op = match c.op.as_str() {
        "=" => SearchOp::Eq,
        "!=" => SearchOp::Ne,
        "<" => SearchOp::Lt,
        "<=" => SearchOp::Le,
        ">" => SearchOp::Gt,
        ">=" => SearchOp::Ge,
        "LIKE" => SearchOp::Like,
        "ILIKE" => SearchOp::ILike,
        "IN" => SearchOp::In,
        "NOT IN" => SearchOp::NotIn,
        _ => return None,
    };
    let value = match &c.value {
        V::Number(n) if n.is_finite() => SearchValue::Number(*n),
        V::Number(_) => return None,
        V::Text(t) if op == SearchOp::ILike && !t.is_ascii() => return None,
        V::Text(t) => SearchValue::Text(t.clone()),
        V::List(l) => SearchValue::List(l.clone()),
    };
    Some(SearchClause { field, op, value })
}

/// A parsed runs/search request.
pub(crate) struct Search {
    experiment_ids: Vec<String>,
    pub(crate) clauses: Vec<mlflow_filter::Clause>,
    /// `order_by` fields, descending or not.
    pub(crate) order: Vec<(String, bool)>,
    pub(crate) limit: usize,
    pub(crate) offset: usize,
    lifecycle: Lifecycle,
}

/// The page of runs and the next page's token. `in_memory` makes it read every run of the
/// experiments and filter, sort and page their views, as the search did before it was SQL
/// (the tests compare the two ways on the same requests).
pub(crate) fn search(
    c: &ApiConfig,
    q: &Search,
    in_memory: bool,
) -> Result<(Vec<Arc<MlflowRun>>, Option<String>), ApiError> {
    let names = c.run_views.experiment_ids(&c.store, &q.experiment_ids)?;
    let mut experiments: Vec<String> = Vec::new();
    for id in &q.experiment_ids {
        if let Some((_, name)) = names.iter().find(|(e, _)| e.to_string() == *id) {
            if !experiments.contains(name) {
                experiments.push(name.clone());
            }
        }
    }
    if experiments.is_empty() {
        return Ok((vec![], None));
    }
    let ids: BTreeMap<String, String> = names
        .iter()
        .map(|(id, name)| (name.clone(), id.to_string()))
        .collect();
    let pushed: Vec<Option<SearchClause>> = if in_memory {
        vec![]
    } else {
        q.clauses.iter().map(sql_clause).collect()
    };
    let sql_order: Vec<Option<(SearchField, bool)>> = q
        .order
        .iter()
        .map(|(f, desc)| sql_order(f).map(|x| (x, *desc)))
        .collect();
    let all_sql = !in_memory && pushed.iter().all(Option::is_some) && sql_order.iter().all(Option::is_some);
    let mut search = RunSearch {
        experiments,
        clauses: pushed.into_iter().flatten().collect(),
        order: vec![],
        page: None,
        latest: LatestSide::All,
        lifecycle: q.lifecycle,
    };
    let on_metric = |f: &SearchField| matches!(f, SearchField::Metric(_));
    let metric = search.clauses.iter().any(|c| on_metric(&c.field))
        || sql_order.iter().flatten().any(|(f, _)| on_metric(f));
    if all_sql && metric {
        search.order = sql_order.into_iter().flatten().collect();
        return crate::mlflow_latest::search(c, q, search, &ids);
    }
    if all_sql {
        // All of it in SQL: one page (and one run more, to know whether another follows).
        let Ok(sql_offset) = i64::try_from(q.offset) else {
            return Ok((vec![], None));
        };
        search.order = sql_order.into_iter().flatten().collect();
        search.page = Some(dyad_store::Page {
            limit: q.limit as i64 + 1,
            offset: sql_offset,
        });
        let mut rows = c.store.search_runs(&search)?;
        let more = rows.len() > q.limit;
        rows.truncate(q.limit);
        let runs = views(c, rows, &ids)?;
        let token = more.then(|| (q.offset + q.limit).to_string());
        return Ok((runs, token));
    }
    let rows = c.store.search_runs(&search)?;
    let runs: Vec<Arc<MlflowRun>> = views(c, rows, &ids)?
        .into_iter()
        .filter(|r| r.matches(&q.clauses))
        .collect();
    let runs = sorted(runs, &q.order);
    let total = runs.len();
    let page: Vec<Arc<MlflowRun>> = runs.into_iter().skip(q.offset).take(q.limit).collect();
    let token = next_token(q.offset, page.len(), total);
    Ok((page, token))
}

/// `runs` in MLflow's order: the keys of `order`, then newest first, then by run id (the sort
/// keys made once per run).
pub(crate) fn sorted(runs: Vec<Arc<MlflowRun>>, order: &[(String, bool)]) -> Vec<Arc<MlflowRun>> {
    let mut keyed: Vec<(Vec<SortKey>, i64, Arc<MlflowRun>)> = runs
        .into_iter()
        .map(|r| {
            let keys = order.iter().map(|(f, _)| order_key(&r, f)).collect();
            (keys, r.start(), r)
        })
        .collect();
    keyed.sort_by(|(ka, sa, a), (kb, sb, b)| {
        for (i, (_, desc)) in order.iter().enumerate() {
            let (x, y) = (&ka[i], &kb[i]);
            // As MLflow: runs without the key last, whichever the direction.
            let missing = |k: &SortKey| k.0.is_none() && k.1.is_none();
            let o = missing(x).cmp(&missing(y));
            if o != std::cmp::Ordering::Equal {
                return o;
            }
            let o =
                x.0.partial_cmp(&y.0)
                    .unwrap_or(std::cmp::Ordering::Equal)
                    .then_with(|| x.1.cmp(&y.1));
            if o != std::cmp::Ordering::Equal {
                return if *desc { o.reverse() } else { o };
            }
        }
        sb.cmp(sa).then(b.row.id.cmp(&a.row.id))
    });
    keyed.into_iter().map(|(_, _, r)| r).collect()
}

/// MLflow's `run_view_type`: which runs a search sees by their deletion.
fn lifecycle_of(view_type: Option<&str>) -> Result<Lifecycle, ApiError> {
    match view_type {
        None | Some("ACTIVE_ONLY") => Ok(Lifecycle::Active),
        Some("DELETED_ONLY") => Ok(Lifecycle::Deleted),
        Some("ALL") => Ok(Lifecycle::All),
        Some(other) => Err(invalid(format!(
            "run_view_type = {other:?}: use ACTIVE_ONLY (the default), DELETED_ONLY or ALL"
        ))),
    }
}

/// A runs/search request as MLflow's client sends it (JSON body for POST, else the query).
pub(crate) fn parse_search(method: &Method, query: &str, body: &Bytes) -> Result<Search, ApiError> {
    let q: SearchRuns = request(method, query, body)?;
    let clauses = mlflow_filter::parse(q.filter.as_deref().unwrap_or(""))
        .map_err(|e| invalid(format!("filter: {e}")))?;
    let limit = max_results(q.max_results, RUNS_MAX_RESULTS)?;
    let offset = offset_of(q.page_token.as_deref())?;
    let mut order = Vec::new();
    for o in &q.order_by {
        let mut words = o.split_whitespace();
        let field = words.next().unwrap_or("").to_string();
        let desc = match words.next().map(str::to_ascii_uppercase).as_deref() {
            None | Some("ASC") => false,
            Some("DESC") => true,
            Some(other) => return Err(invalid(format!("order_by {o:?}: {other} is not ASC or DESC"))),
        };
        order.push((field, desc));
    }
    Ok(Search {
        experiment_ids: q.experiment_ids,
        clauses,
        order,
        limit,
        offset,
        lifecycle: lifecycle_of(q.run_view_type.as_deref())?,
    })
}

/// MLflow's runs/search. The experiments, every clause on attributes, tags and parameters,
/// the order and the page are one SQL query ([`dyad_store::search`]), and only the page's runs
/// are read. A clause or sort key on a metric needs each candidate's latest values: SQL still
/// narrows the runs by everything else, and the values come from the runs' views, kept in
/// memory for finished runs (a run's metric rows are read once, not on every search).
pub async fn search_runs(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Response, ApiError> {
    let q = parse_search(&method, uri.query().unwrap_or(""), &body)?;
    let (page, token) = s.db(move |c| search(c, &q, false)).await?;
    // The runs' JSON was written when their views were made; the reply sends those texts
    // between its own few bytes, without joining them into one (keys in the order serde_json
    // writes them).
    let mut head = String::from("{");
    if let Some(t) = token {
        head.push_str(&format!("\"next_page_token\":{},", json!(t)));
    }
    head.push_str("\"runs\":[");
    let mut parts = Vec::with_capacity(2 * page.len() + 2);
    parts.push(Bytes::from(head));
    for (i, r) in page.iter().enumerate() {
        if i > 0 {
            parts.push(Bytes::from_static(b","));
        }
        parts.push(r.json.clone());
    }
    parts.push(Bytes::from_static(b"]}"));
    let length: usize = parts.iter().map(Bytes::len).sum();
    let body = axum::body::Body::from_stream(futures_util::stream::iter(
        parts.into_iter().map(Ok::<_, std::convert::Infallible>),
    ));
    Ok((
        [
            (header::CONTENT_TYPE, "application/json".to_string()),
            (header::CONTENT_LENGTH, length.to_string()),
        ],
        body,
    )
        .into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunQuery {
    run_id: Option<String>,
    run_uuid: Option<String>,
}

/// The id of a `run_id` as MLflow's client sends it.
fn id_of(run_id: Option<&str>) -> Result<i64, ApiError> {
    let text = run_id.ok_or_else(|| invalid("give run_id"))?;
    text.parse()
        .map_err(|_| missing(format!("run {text:?} does not exist")))
}

fn run_of(c: &ApiConfig, run_id: Option<&str>) -> Result<Arc<MlflowRun>, ApiError> {
    let id = id_of(run_id)?;
    let row = c
        .store
        .run(id)?
        .ok_or_else(|| missing(format!("run {id} does not exist")))?;
    let ids: BTreeMap<String, String> = c
        .store
        .experiment_ids()?
        .into_iter()
        .filter(|(_, name)| *name == row.experiment)
        .map(|(id, name)| (name, id.to_string()))
        .collect();
    views(c, vec![SearchRow::from(row)], &ids)?
        .pop()
        .ok_or_else(|| missing(format!("run {id} does not exist")))
}

pub async fn get_run(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: RunQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    s.db(move |c| {
        let run = run_of(c, q.run_id.as_deref().or(q.run_uuid.as_deref()))?;
        let run: Value = serde_json::from_slice(&run.json)
            .map_err(|e| ApiError::Internal(format!("a run's view: {e}")))?;
        Ok(Json(json!({"run": run})))
    })
    .await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistoryQuery {
    run_id: Option<String>,
    run_uuid: Option<String>,
    metric_key: Option<String>,
    max_results: Option<i64>,
    page_token: Option<String>,
}

pub async fn metric_history(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: HistoryQuery = request(&method, uri.query().unwrap_or(""), &body)?;
    let key = q.metric_key.clone().ok_or_else(|| invalid("give metric_key"))?;
    let limit = max_results(q.max_results, HISTORY_MAX_RESULTS)?;
    let offset = offset_of(q.page_token.as_deref())?;
    s.db(move |c| {
        let run_id = q.run_id.as_deref().or(q.run_uuid.as_deref());
        let id = id_of(run_id)?;
        // A stored key has no '/': what follows the first is the labels.
        let stored_key = key.split('/').next().unwrap_or_default();
        let no_run = || missing(format!("run {id} does not exist"));
        // The labels' text as the runner writes it, so the database picks the rows; where the
        // name holds labels written otherwise (not text), every label set is read and matched.
        let labels = labels_text(&key);
        let mut history = c
            .store
            .metric_history(id, stored_key, labels.as_deref())?
            .ok_or_else(no_run)?;
        if history.points.is_empty() && labels.is_some() {
            history = c.store.metric_history(id, stored_key, None)?.ok_or_else(no_run)?;
        }
        let start = millis(&history.created_at).unwrap_or(0);
        let mut points: Vec<Value> = history
            .points
            .iter()
            .filter(|m| metric_key(stored_key, &m.labels) == key)
            .map(|m| {
                let at = m.recorded_at.as_deref().and_then(millis).unwrap_or(start);
                json!({"key": key, "value": m.value, "timestamp": at, "step": m.step.unwrap_or(0)})
            })
            .collect();
        if points.is_empty() {
            // The run's summary values (`position_rmse_deg`, ...) are in its view only.
            let run = run_of(c, run_id)?;
            if let Some((v, step)) = run.metrics.get(&key) {
                points.push(json!({"key": key, "value": v, "timestamp": start, "step": step}));
            }
        }
        let total = points.len();
        let page: Vec<Value> = points.into_iter().skip(offset).take(limit).collect();
        let mut out = json!({"metrics": page});
        if let Some(t) = next_token(offset, out["metrics"].as_array().map_or(0, Vec::len), total) {
            out["next_page_token"] = json!(t);
        }
        Ok(Json(out))
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_times_and_queries() {
        assert_eq!(
            metric_key("st_rmse", r#"{"fold":"all","joint":"1"}"#),
            "st_rmse/fold=all/joint=1"
        );
        assert_eq!(metric_key("loss", "{}"), "loss");
        for name in ["st_rmse/fold=all/joint=1", "loss"] {
            let stored = name.split('/').next().unwrap();
            assert_eq!(metric_key(stored, &labels_text(name).unwrap()), name);
        }
        assert_eq!(labels_text("loss").as_deref(), Some("{}"));
        assert_eq!(labels_text("x/fold"), None);
        assert_eq!(millis("1970-01-01T00:00:01.500Z"), Some(1500));
        assert_eq!(millis("2026-12-14T02:38:29.631Z"), Some(1_797_215_909_631));
        assert_eq!(millis("garbage"), None);
        let q: SearchRuns = request(
            &Method::GET,
            "experiment_ids=1&experiment_ids=2&filter=metrics.rmse%20%3C%205&max_results=10",
            &Bytes::new(),
        )
        .unwrap();
        assert_eq!(q.experiment_ids, ["1", "2"]);
        assert_eq!(
            (q.filter.as_deref(), q.max_results),
            (Some("metrics.rmse < 5"), Some(10))
        );
        let bad: Result<SearchRuns, _> = request(&Method::POST, "", &Bytes::from_static(b"{"));
        assert_eq!(bad.err().unwrap().code(), "INVALID_PARAMETER_VALUE");
    }
}
