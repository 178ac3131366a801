//! The OpenAPI 3.1 document served at `/api/v1/openapi.json`, built from one table of routes;
//! a test sends a request to every route in it, so the document cannot list a route the
//! router lacks.

use axum::Json;
use serde_json::{json, Map, Value};

pub struct Route {
    pub method: &'static str,
    pub path: &'static str,
    pub summary: &'static str,
    pub query: &'static [Param],
    /// A JSON (or TOML) request body is expected.
    pub body: Option<&'static str>,
    /// The success response's schema in `components.schemas` (`None`: not JSON — a tar, a file).
    pub response: Option<&'static str>,
}

/// A query parameter; an integer one may have a default and bounds (the handler's own).
pub struct Param {
    pub name: &'static str,
    pub ty: &'static str,
    pub description: &'static str,
    pub default: Option<i64>,
    pub bounds: Option<(i64, i64)>,
}

const fn q(name: &'static str, ty: &'static str, description: &'static str) -> Param {
    Param {
        name,
        ty,
        description,
        default: None,
        bounds: None,
    }
}

/// `limit` of a page: (default, most).
const fn limit((default, max): (i64, i64)) -> Param {
    Param {
        name: "limit",
        ty: "integer",
        description: "rows per page",
        default: Some(default),
        bounds: Some((1, max)),
    }
}

const OFFSET: Param = Param {
    name: "offset",
    ty: "integer",
    description: "first row (the previous page's next_offset)",
    default: Some(0),
    bounds: Some((0, i32::MAX as i64)),
};

/// MLflow's `max_results`: (default, most).
const fn max_results((default, max): (i64, i64)) -> Param {
    Param {
        name: "max_results",
        ty: "integer",
        description: "results per page",
        default: Some(default),
        bounds: Some((1, max)),
    }
}

pub const ROUTES: &[Route] = &[
    Route { method: "get", path: "/healthz", summary: "Liveness: the server and its database answer", query: &[], body: None, response: Some("Health") },
    Route { method: "get", path: "/api/v1/openapi.json", summary: "This document", query: &[], body: None, response: Some("Document") },
    Route {
        method: "post",
        path: "/api/v1/runs",
        summary: "Queue an experiment: an experiment file's TOML (application/toml), or {\"experiment\": NAME} / {\"toml\": TEXT} with optional {\"overrides\": {\"dotted.key\": value}} (application/json); validated before it is queued. A file with [sweep] queues a sweep instead: one run per combination, answered 201 {\"sweep\": Sweep} with Location /api/v1/sweeps/{id}; a bad sweep, or one of more than 64 runs, is refused (400 invalid_sweep) naming the key and the fix",
        query: &[],
        body: Some("experiment"), response: Some("RunDetail"),
    },
    Route {
        method: "get",
        path: "/api/v1/runs",
        summary: "Runs, newest first",
        query: &[q("experiment", "string", "experiment name"), q("state", "string", "queued, running, succeeded, failed or cancelled"), limit(crate::runs::PAGE_SIZE), OFFSET],
        body: None, response: Some("RunPage"),
    },
    Route { method: "get", path: "/api/v1/runs/{id}", summary: "One run: state, provenance, jobs with state, timings and cache hits", query: &[], body: None, response: Some("RunDetail") },
    Route { method: "post", path: "/api/v1/runs/{id}/cancel", summary: "Cancel a queued run, or stop a running one", query: &[], body: None, response: Some("Cancelled") },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/metrics",
        summary: "A run's metric rows in recording order",
        query: &[q("key", "string", "metric key"), q("fold", "string", "fold label (all, PT1, ...)"), q("step", "integer", "step (epoch)"), q("job", "string", "job name"), limit(crate::metrics::PAGE_SIZE), OFFSET],
        body: None, response: Some("MetricPage"),
    },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/table",
        summary: "The Table-I-shaped rMSE table of a run (the numbers of `dyad table`)",
        query: &[q("format", "string", "json (default), csv or md")],
        body: None, response: Some("Table"),
    },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/closed-loop",
        summary: "The closed-loop trials of a run: per patient and controller, gait against the human therapist's trial, torque, stability, guard events (the numbers of `dyad table --closed-loop`)",
        query: &[q("format", "string", "json (default), csv or md")],
        body: None, response: Some("ClosedLoop"),
    },
    Route { method: "get", path: "/api/v1/runs/{id}/artifacts", summary: "A run's artifacts and their files, with content types and URLs", query: &[], body: None, response: Some("ArtifactList") },
    Route {
        method: "get",
        path: "/api/v1/compare",
        summary: "Per-fold rMSE of two runs, b - a, and a Wilcoxon signed-rank test over the leave-one-out folds",
        query: &[
            q("a", "integer", "run id"),
            q("b", "integer", "run id"),
            q("a_rows", "string", "which rows of a's table: folds (default) or calibrated:<seconds>:<method>, e.g. calibrated:60:offset"),
            q("b_rows", "string", "which rows of b's table, as a_rows"),
        ],
        body: None, response: Some("Comparison"),
    },
    Route { method: "get", path: "/api/v1/sweeps", summary: "Sweeps, newest first: each with its swept keys, runs and how many are in each state", query: &[], body: None, response: Some("SweepList") },
    Route {
        method: "get",
        path: "/api/v1/sweeps/{id}",
        summary: "A sweep's answer (dyad sweep): a row per combination (swept values, state, all-dyads and across-folds rMSE, job time) sorted by the metric's mean over the leave-one-out folds, the best marked and tested against each other by the signed-rank test over the folds with Holm's correction; and per stage, jobs executed and cache hits",
        query: &[q("by", "string", "position (default) or velocity"), q("format", "string", "json (default), csv or md")],
        body: None, response: Some("SweepTable"),
    },
    Route { method: "post", path: "/api/v1/sweeps/{id}/cancel", summary: "Cancel every run of a sweep: queued ones at once, running ones stop their jobs (202 while any is stopping)", query: &[], body: None, response: Some("SweepCancelled") },
    Route { method: "get", path: "/api/v1/artifacts/{hash}", summary: "An artifact folder as a tar", query: &[], body: None, response: None },
    Route { method: "get", path: "/api/v1/artifacts/{hash}/{path}", summary: "One file of an artifact, with its content type", query: &[], body: None, response: None },
    Route { method: "get", path: "/api/v1/models", summary: "Registered models", query: &[], body: None, response: Some("ModelList") },
    Route { method: "post", path: "/api/v1/models", summary: "Register a run's robot bundle under a name: the next version ({\"name\": ..., \"run\": ...}); refused (409 invalid_manifest) when its manifest is not one of the bundle format", query: &[], body: Some("register"), response: Some("ModelVersion") },
    Route { method: "get", path: "/api/v1/models/{name}", summary: "A model's versions (with golden-vector checks) and aliases", query: &[], body: None, response: Some("Model") },
    Route { method: "get", path: "/api/v1/models/{name}/deployments", summary: "Every alias change of a model: who, when, from which version to which", query: &[], body: None, response: Some("Deployments") },
    Route { method: "get", path: "/api/v1/models/{name}/aliases/{alias}", summary: "The version an alias points at", query: &[], body: None, response: Some("ModelVersion") },
    Route {
        method: "put",
        path: "/api/v1/models/{name}/aliases/{alias}",
        summary: "Point an alias at a version ({\"version\": N}); refused when the bundle's manifest no longer checks out or its golden vectors do not reproduce",
        query: &[],
        body: Some("alias"), response: Some("AliasSet"),
    },
    Route { method: "get", path: "/api/v1/models/{name}/aliases/{alias}/bundle", summary: "The aliased version's robot package as a tar: bundle/, bin/dyad-node, dyad-node.toml, run-dyad-node.sh, README.md (built when the alias is set; a GET never builds: 409 package_missing says to set the alias again)", query: &[], body: None, response: None },
    Route {
        method: "post",
        path: "/api/2.0/mlflow/experiments/search",
        summary: "MLflow: experiments (one per dyad experiment name); GET works too. Unknown fields are refused",
        query: &[q("filter", "string", "name and creation_time clauses joined by AND"), max_results(crate::mlflow::EXPERIMENTS_MAX_RESULTS), q("page_token", "string", "the previous page's next_page_token")],
        body: None, response: Some("MlflowExperiments"),
    },
    Route { method: "get", path: "/api/2.0/mlflow/experiments/get", summary: "MLflow: one experiment", query: &[q("experiment_id", "string", "")], body: None, response: Some("MlflowExperiment") },
    Route { method: "get", path: "/api/2.0/mlflow/experiments/get-by-name", summary: "MLflow: one experiment by name", query: &[q("experiment_name", "string", "")], body: None, response: Some("MlflowExperiment") },
    Route {
        method: "post",
        path: "/api/2.0/mlflow/runs/search",
        summary: "MLflow: runs of experiments matching a filter (metrics., params., tags., attributes. clauses joined by AND; params are the experiment's keys, `lstm.epochs`, and each job's, `lstm_PT1.epochs`); order_by puts runs without the key last; GET works too. Unknown fields are refused",
        query: &[q("experiment_ids", "string", "repeat for several"), q("filter", "string", "e.g. metrics.position_rmse_deg < 4 AND params.`lstm.epochs` = '5'"), q("order_by", "string", "e.g. metrics.position_rmse_deg ASC; repeat for several"), max_results(crate::mlflow::RUNS_MAX_RESULTS), q("page_token", "string", "the previous page's next_page_token")],
        body: None, response: Some("MlflowRuns"),
    },
    Route { method: "get", path: "/api/2.0/mlflow/runs/get", summary: "MLflow: one run with its latest metrics, params and tags; its artifact_uri is mlflow-artifacts:/runs/<id>", query: &[q("run_id", "string", "")], body: None, response: Some("MlflowRun") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/set-tag", summary: "MLflow: set a tag on a run ({\"run_id\", \"key\", \"value\"}; mlflow.note.content is its note); the tags made from the run (mlflow.runName, mlflow.user, mlflow.source.git.commit, dyad.experiment, dyad.state, dyad.sweep) are refused", query: &[], body: Some("mlflow_tag"), response: Some("MlflowEmpty") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/delete-tag", summary: "MLflow: remove a tag from a run ({\"run_id\", \"key\"})", query: &[], body: Some("mlflow_tag"), response: Some("MlflowEmpty") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/delete", summary: "MLflow: delete a finished run, softly ({\"run_id\"}): it leaves the default listings and searches (run_view_type DELETED_ONLY or ALL shows it) and stays readable by id", query: &[], body: Some("mlflow_run"), response: Some("MlflowEmpty") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/restore", summary: "MLflow: restore a deleted run ({\"run_id\"})", query: &[], body: Some("mlflow_run"), response: Some("MlflowEmpty") },
    Route {
        method: "get",
        path: "/api/2.0/mlflow/metrics/get-history",
        summary: "MLflow: every value of one metric of a run, each with the time it was recorded",
        query: &[q("run_id", "string", ""), q("metric_key", "string", "e.g. st_train_loss/fold=all"), max_results(crate::mlflow::HISTORY_MAX_RESULTS), q("page_token", "string", "the previous page's next_page_token")],
        body: None, response: Some("MlflowHistory"),
    },
    Route { method: "get", path: "/api/2.0/mlflow/registered-models/get", summary: "MLflow registry: a model with its latest version and aliases", query: &[q("name", "string", "")], body: None, response: Some("MlflowRegisteredModel") },
    Route { method: "get", path: "/api/2.0/mlflow/registered-models/alias", summary: "MLflow registry: the version an alias points at (e.g. name=st&alias=robot)", query: &[q("name", "string", ""), q("alias", "string", "")], body: None, response: Some("MlflowModelVersionOne") },
    Route { method: "get", path: "/api/2.0/mlflow/model-versions/get", summary: "MLflow registry: one version (status READY when its golden vectors reproduce)", query: &[q("name", "string", ""), q("version", "string", "")], body: None, response: Some("MlflowModelVersionOne") },
    Route {
        method: "get",
        path: "/api/2.0/mlflow/model-versions/search",
        summary: "MLflow registry: versions matching a filter (name, run_id, source, status, version_number), newest first",
        query: &[q("filter", "string", "e.g. name = 'st'"), max_results(crate::mlflow_registry::VERSIONS_MAX_RESULTS), q("page_token", "string", "the previous page's next_page_token")],
        body: None, response: Some("MlflowModelVersions"),
    },
    Route { method: "post", path: "/api/2.0/mlflow/logged-models/search", summary: "MLflow 3's logged models: always none (dyad's models are registry versions of a run's bundle); its client asks when it lists a run's artifacts", query: &[], body: None, response: Some("MlflowLoggedModels") },
    Route { method: "get", path: "/api/2.0/mlflow-artifacts/artifacts", summary: "MLflow artifacts: the entries below a path (runs/<id>, runs/<id>/<job>, ...)", query: &[q("path", "string", "runs/<id>[/<job>[/<folder>]]")], body: None, response: Some("MlflowArtifacts") },
    Route { method: "get", path: "/api/2.0/mlflow-artifacts/artifacts/{path}", summary: "MLflow artifacts: one file (runs/<id>/<job>/<file>)", query: &[], body: None, response: None },
];

fn body_schema(kind: &str) -> Value {
    match kind {
        "experiment" => json!({
            "required": true,
            "content": {
                "application/toml": {"schema": {"type": "string"}},
                "application/json": {"schema": {"type": "object", "properties": {
                    "experiment": {"type": "string"}, "toml": {"type": "string"}, "overrides": {"type": "object"}}}},
            },
        }),
        "register" => json!({"required": true, "content": {"application/json": {"schema": {"type": "object",
            "required": ["name", "run"], "properties": {"name": {"type": "string"}, "run": {"type": "integer"}}}}}}),
        "mlflow_tag" => {
            json!({"required": true, "content": {"application/json": {"schema": {"type": "object",
            "required": ["run_id", "key"], "additionalProperties": false, "properties": {
                "run_id": {"type": "string"}, "key": {"type": "string", "maxLength": 250},
                "value": {"type": "string", "maxLength": 8000}}}}}})
        }
        "mlflow_run" => {
            json!({"required": true, "content": {"application/json": {"schema": {"type": "object",
            "required": ["run_id"], "additionalProperties": false, "properties": {"run_id": {"type": "string"}}}}}})
        }
        _ => json!({"required": true, "content": {"application/json": {"schema": {"type": "object",
            "required": ["version"], "properties": {"version": {"type": "integer"}}}}}}),
    }
}

pub fn document() -> Value {
    let mut paths = Map::new();
    for r in ROUTES {
        let mut params: Vec<Value> = r
            .path
            .split('/')
            .filter_map(|seg| seg.strip_prefix('{')?.strip_suffix('}'))
            .map(|name| json!({"name": name, "in": "path", "required": true, "schema": {"type": "string"}}))
            .collect();
        params.extend(r.query.iter().map(|p| {
            let mut schema = json!({"type": p.ty});
            if let Some(d) = p.default {
                schema["default"] = json!(d);
            }
            if let Some((min, max)) = p.bounds {
                schema["minimum"] = json!(min);
                schema["maximum"] = json!(max);
            }
            json!({"name": p.name, "in": "query", "required": false, "description": p.description, "schema": schema})
        }));
        let ok = match r.response {
            Some(name) => {
                json!({"description": "OK", "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{name}")}}}})
            }
            None => json!({"description": "OK (a tar or the file itself)"}),
        };
        let status = if r.method == "post" && matches!(r.path, "/api/v1/runs" | "/api/v1/models") {
            "201"
        } else {
            "200"
        };
        let mut op = json!({
            "summary": r.summary,
            "parameters": params,
            "responses": {
                status: ok,
                "4XX": {"description": "Bad input, unknown id, or refused", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}},
            },
        });
        if r.method != "get" && !r.path.ends_with("/search") {
            op["security"] = json!([{"bearer": []}]);
        }
        if let Some(kind) = r.body {
            op["requestBody"] = body_schema(kind);
        }
        let entry = paths.entry(r.path).or_insert_with(|| json!({}));
        entry[r.method] = op;
    }
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "dyad",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Experiments, rMSE tables, artifacts and the robot model registry of the dyad pipeline. Writes need `Authorization: Bearer <token>`.",
        },
        "paths": paths,
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": crate::openapi_schemas::schemas(),
        },
    })
}

pub async fn get() -> Json<Value> {
    Json(document())
}
