//! The read side of MLflow's tracking REST API under `/api/2.0/mlflow/`, enough for the real
//! MLflow client to list experiments, search runs by metric, params and tags, read a run and
//! its metric history.
//!
//! The mapping: an MLflow experiment is a dyad experiment name (every version of its file);
//! a run is a dyad run (id as a string). A metric row's MLflow key is its key with its labels
//! (`st_rmse/fold=all/joint=1/quantity=position/unit=deg`); a run with an rMSE table also has
//! `position_rmse_deg` / `velocity_rmse_deg_s` (the all-dyads model, mean of the four joints)
//! and `loo_position_rmse_deg` / `loo_velocity_rmse_deg_s` (mean over the leave-one-out folds).
//! A job parameter is `<job>.<key>`. Errors use MLflow's codes.

use crate::error::ApiError;
use crate::extract::Query;
use crate::mlflow_filter::{self, RunView};
use crate::state::{ApiConfig, AppState};
use axum::body::Bytes;
use axum::extract::State;
use axum::http::Method;
use axum::Json;
use dyad_store::{ExperimentName, RunFilter, RunRow};
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;

fn invalid(message: impl Into<String>) -> ApiError {
    ApiError::bad("INVALID_PARAMETER_VALUE", message)
}

fn missing(message: impl Into<String>) -> ApiError {
    ApiError::not_found("RESOURCE_DOES_NOT_EXIST", message)
}

/// Milliseconds since the epoch of the store's `YYYY-MM-DDTHH:MM:SS.fffZ` times.
fn millis(t: &str) -> Option<i64> {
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

/// One run as MLflow sees it, with what a filter is checked against.
struct MlflowRun {
    row: RunRow,
    experiment_id: String,
    user: String,
    metrics: BTreeMap<String, (f64, i64)>,
    latest: BTreeMap<String, f64>,
    params: BTreeMap<String, String>,
    tags: BTreeMap<String, String>,
}

fn load_run(c: &ApiConfig, row: RunRow, experiment_id: String) -> Result<MlflowRun, ApiError> {
    let rows = c.store.metrics(row.id)?;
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
    let params = c
        .store
        .params(row.id)?
        .into_iter()
        .map(|(job, key, value)| {
            let value = match serde_json::from_str::<Value>(&value) {
                Ok(Value::String(s)) => s,
                _ => value,
            };
            (format!("{job}.{key}"), value)
        })
        .collect();
    let provenance: Value = c
        .store
        .provenance(row.id)?
        .and_then(|p| serde_json::from_str(&p).ok())
        .unwrap_or(Value::Null);
    let user = provenance["submitted_by"].as_str().unwrap_or("").to_string();
    let tags = BTreeMap::from([
        (
            "mlflow.runName".to_string(),
            format!("{}-{}", row.experiment, row.id),
        ),
        ("mlflow.user".to_string(), user.clone()),
        ("mlflow.source.git.commit".to_string(), row.git_commit.clone()),
        ("dyad.experiment".to_string(), row.experiment.clone()),
        ("dyad.state".to_string(), row.state.clone()),
    ]);
    let latest = metrics.iter().map(|(k, (v, _))| (k.clone(), *v)).collect();
    Ok(MlflowRun {
        row,
        experiment_id,
        user,
        metrics,
        latest,
        params,
        tags,
    })
}

impl MlflowRun {
    fn start(&self) -> i64 {
        millis(&self.row.created_at).unwrap_or(0)
    }

    fn end(&self) -> Option<i64> {
        self.row.finished_at.as_deref().and_then(millis)
    }

    fn json(&self) -> Value {
        let id = self.row.id.to_string();
        let mut info = json!({
            "run_id": id,
            "run_uuid": id,
            "run_name": self.tags["mlflow.runName"],
            "experiment_id": self.experiment_id,
            "user_id": self.user,
            "status": status(&self.row.state),
            "start_time": self.start(),
            "artifact_uri": format!("/api/v1/runs/{id}/artifacts"),
            "lifecycle_stage": "active",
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

    fn matches(&self, clauses: &[mlflow_filter::Clause]) -> bool {
        let text = BTreeMap::from([
            ("status", status(&self.row.state).to_string()),
            ("run_name", self.tags["mlflow.runName"].clone()),
            ("run_id", self.row.id.to_string()),
            ("user_id", self.user.clone()),
        ]);
        let mut numbers = BTreeMap::from([("start_time", self.start() as f64)]);
        if let Some(end) = self.end() {
            numbers.insert("end_time", end as f64);
        }
        mlflow_filter::matches(
            clauses,
            &RunView {
                metrics: &self.latest,
                params: &self.params,
                tags: &self.tags,
                text: &text,
                numbers: &numbers,
            },
        )
    }
}

/// Reads the request as MLflow's client sends it: a JSON body for POST, the query for GET.
fn request<T: serde::de::DeserializeOwned>(
    method: &Method,
    query: &str,
    body: &Bytes,
) -> Result<T, ApiError> {
    if method == Method::POST && !body.is_empty() {
        serde_json::from_slice(body).map_err(|e| invalid(format!("the JSON body: {e}")))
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
        serde_json::from_value(Value::Object(obj)).map_err(|e| invalid(format!("the query: {e}")))
    }
}

const LIST_FIELDS: [&str; 2] = ["experiment_ids", "order_by"];
const NUMBER_FIELDS: [&str; 1] = ["max_results"];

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

fn offset_of(token: Option<&str>) -> Result<usize, ApiError> {
    match token.filter(|t| !t.is_empty()) {
        None => Ok(0),
        Some(t) => t
            .parse()
            .map_err(|_| invalid(format!("page_token {t:?} is not one this server gave out"))),
    }
}

fn max_results(n: Option<i64>, default: i64, max: i64) -> Result<usize, ApiError> {
    let n = n.unwrap_or(default);
    if (1..=max).contains(&n) {
        Ok(n as usize)
    } else {
        Err(invalid(format!("max_results = {n}: use 1..={max}")))
    }
}

fn next_token(offset: usize, returned: usize, total: usize) -> Option<String> {
    (offset + returned < total).then(|| (offset + returned).to_string())
}

#[derive(Deserialize)]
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
    let limit = max_results(q.max_results, 1000, 50_000)?;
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
pub struct ExperimentQuery {
    experiment_id: Option<String>,
    experiment_name: Option<String>,
}

pub async fn get_experiment(
    State(s): State<AppState>,
    Query(q): Query<ExperimentQuery>,
) -> Result<Json<Value>, ApiError> {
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

/// `attributes.start_time DESC`, `metrics.rmse`, `params.x ASC`: one sort key.
fn order_key(r: &MlflowRun, field: &str) -> (Option<f64>, Option<String>) {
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

pub async fn search_runs(
    State(s): State<AppState>,
    method: Method,
    uri: axum::http::Uri,
    body: Bytes,
) -> Result<Json<Value>, ApiError> {
    let q: SearchRuns = request(&method, uri.query().unwrap_or(""), &body)?;
    let clauses = mlflow_filter::parse(q.filter.as_deref().unwrap_or(""))
        .map_err(|e| invalid(format!("filter: {e}")))?;
    let limit = max_results(q.max_results, 1000, 50_000)?;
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
    let deleted_only = q.run_view_type.as_deref() == Some("DELETED_ONLY");
    s.db(move |c| {
        let names = c.store.experiment_names()?;
        let mut runs = Vec::new();
        for id in &q.experiment_ids {
            let Some(e) = names.iter().find(|e| e.id.to_string() == *id) else {
                continue;
            };
            let filter = RunFilter {
                experiment: Some(e.name.clone()),
                state: None,
            };
            let (rows, _) = c.store.runs_page(
                &filter,
                dyad_store::Page {
                    limit: i64::MAX,
                    offset: 0,
                },
            )?;
            for row in rows {
                let run = load_run(c, row, id.clone())?;
                if !deleted_only && run.matches(&clauses) {
                    runs.push(run);
                }
            }
        }
        // MLflow's default order: newest first, then by run id.
        runs.sort_by(|a, b| {
            for (field, desc) in &order {
                let (x, y) = (order_key(a, field), order_key(b, field));
                let o =
                    x.0.partial_cmp(&y.0)
                        .unwrap_or(std::cmp::Ordering::Equal)
                        .then_with(|| x.1.cmp(&y.1));
                if o != std::cmp::Ordering::Equal {
                    return if *desc { o.reverse() } else { o };
                }
            }
            b.start().cmp(&a.start()).then(b.row.id.cmp(&a.row.id))
        });
        let total = runs.len();
        let page: Vec<Value> = runs
            .iter()
            .skip(offset)
            .take(limit)
            .map(MlflowRun::json)
            .collect();
        let mut out = json!({"runs": page});
        if let Some(t) = next_token(offset, page.len(), total) {
            out["next_page_token"] = json!(t);
        }
        Ok(Json(out))
    })
    .await
}

#[derive(Deserialize)]
pub struct RunQuery {
    run_id: Option<String>,
    run_uuid: Option<String>,
}

fn run_of(c: &ApiConfig, run_id: Option<&str>) -> Result<MlflowRun, ApiError> {
    let text = run_id.ok_or_else(|| invalid("give run_id"))?;
    let id: i64 = text
        .parse()
        .map_err(|_| missing(format!("run {text:?} does not exist")))?;
    let row = c
        .store
        .run(id)?
        .ok_or_else(|| missing(format!("run {id} does not exist")))?;
    let experiment_id = c
        .store
        .experiment_names()?
        .iter()
        .find(|e| e.name == row.experiment)
        .map_or_else(String::new, |e| e.id.to_string());
    load_run(c, row, experiment_id)
}

pub async fn get_run(State(s): State<AppState>, Query(q): Query<RunQuery>) -> Result<Json<Value>, ApiError> {
    s.db(move |c| {
        let run = run_of(c, q.run_id.as_deref().or(q.run_uuid.as_deref()))?;
        Ok(Json(json!({"run": run.json()})))
    })
    .await
}

#[derive(Deserialize)]
pub struct HistoryQuery {
    run_id: Option<String>,
    run_uuid: Option<String>,
    metric_key: Option<String>,
    max_results: Option<String>,
    page_token: Option<String>,
}

pub async fn metric_history(
    State(s): State<AppState>,
    Query(q): Query<HistoryQuery>,
) -> Result<Json<Value>, ApiError> {
    let key = q.metric_key.clone().ok_or_else(|| invalid("give metric_key"))?;
    let limit = match q.max_results.as_deref() {
        None => 25_000,
        Some(n) => max_results(
            Some(
                n.parse()
                    .map_err(|_| invalid(format!("max_results = {n:?}: use a number")))?,
            ),
            25_000,
            1_000_000,
        )?,
    };
    let offset = offset_of(q.page_token.as_deref())?;
    s.db(move |c| {
        let run = run_of(c, q.run_id.as_deref().or(q.run_uuid.as_deref()))?;
        let start = run.start();
        let mut points: Vec<Value> = c
            .store
            .metrics(run.row.id)?
            .iter()
            .filter(|m| metric_key(&m.key, &m.labels) == key)
            .map(|m| json!({"key": key, "value": m.value, "timestamp": start, "step": m.step.unwrap_or(0)}))
            .collect();
        if points.is_empty() {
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
