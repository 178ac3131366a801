//! The OpenAPI 3.1 document served at `/api/v1/openapi.json`, built from one table of routes;
//! a test sends a request to every route in it, so the document cannot list a route the
//! router lacks.

use axum::Json;
use serde_json::{json, Map, Value};

pub struct Route {
    pub method: &'static str,
    pub path: &'static str,
    pub summary: &'static str,
    /// Query parameters: (name, schema type, description).
    pub query: &'static [(&'static str, &'static str, &'static str)],
    /// A JSON (or TOML) request body is expected.
    pub body: Option<&'static str>,
}

const PAGE: [(&str, &str, &str); 2] = [
    ("limit", "integer", "rows per page"),
    ("offset", "integer", "first row (the previous page's next_offset)"),
];

pub const ROUTES: &[Route] = &[
    Route { method: "get", path: "/healthz", summary: "Liveness: the server and its database answer", query: &[], body: None },
    Route { method: "get", path: "/api/v1/openapi.json", summary: "This document", query: &[], body: None },
    Route {
        method: "post",
        path: "/api/v1/runs",
        summary: "Queue an experiment: an experiment file's TOML (application/toml), or {\"experiment\": NAME} / {\"toml\": TEXT} with optional {\"overrides\": {\"dotted.key\": value}} (application/json); validated before it is queued",
        query: &[],
        body: Some("experiment"),
    },
    Route {
        method: "get",
        path: "/api/v1/runs",
        summary: "Runs, newest first",
        query: &[("experiment", "string", "experiment name"), ("state", "string", "queued, running, succeeded, failed or cancelled"), PAGE[0], PAGE[1]],
        body: None,
    },
    Route { method: "get", path: "/api/v1/runs/{id}", summary: "One run: state, provenance, jobs with state, timings and cache hits", query: &[], body: None },
    Route { method: "post", path: "/api/v1/runs/{id}/cancel", summary: "Cancel a queued run, or stop a running one", query: &[], body: None },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/metrics",
        summary: "A run's metric rows in recording order",
        query: &[("key", "string", "metric key"), ("fold", "string", "fold label (all, PT1, ...)"), ("step", "integer", "step (epoch)"), ("job", "string", "job name"), PAGE[0], PAGE[1]],
        body: None,
    },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/table",
        summary: "The Table-I-shaped rMSE table of a run (the numbers of `dyad table`)",
        query: &[("format", "string", "json (default), csv or md")],
        body: None,
    },
    Route {
        method: "get",
        path: "/api/v1/runs/{id}/closed-loop",
        summary: "The closed-loop trials of a run: per patient and controller, gait against the human therapist's trial, torque, stability, guard events (the numbers of `dyad table --closed-loop`)",
        query: &[("format", "string", "json (default), csv or md")],
        body: None,
    },
    Route { method: "get", path: "/api/v1/runs/{id}/artifacts", summary: "A run's artifacts and their files, with content types and URLs", query: &[], body: None },
    Route {
        method: "get",
        path: "/api/v1/compare",
        summary: "Per-fold rMSE of two runs, b - a, and a Wilcoxon signed-rank test over the leave-one-out folds",
        query: &[
            ("a", "integer", "run id"),
            ("b", "integer", "run id"),
            ("a_rows", "string", "which rows of a's table: folds (default) or calibrated:<seconds>:<method>, e.g. calibrated:60:offset"),
            ("b_rows", "string", "which rows of b's table, as a_rows"),
        ],
        body: None,
    },
    Route { method: "get", path: "/api/v1/artifacts/{hash}", summary: "An artifact folder as a tar", query: &[], body: None },
    Route { method: "get", path: "/api/v1/artifacts/{hash}/{path}", summary: "One file of an artifact, with its content type", query: &[], body: None },
    Route { method: "get", path: "/api/v1/models", summary: "Registered models", query: &[], body: None },
    Route { method: "post", path: "/api/v1/models", summary: "Register a run's robot bundle under a name: the next version ({\"name\": ..., \"run\": ...}); refused (409 invalid_manifest) when its manifest is not one of the bundle format", query: &[], body: Some("register") },
    Route { method: "get", path: "/api/v1/models/{name}", summary: "A model's versions (with golden-vector checks) and aliases", query: &[], body: None },
    Route { method: "get", path: "/api/v1/models/{name}/deployments", summary: "Every alias change of a model: who, when, from which version to which", query: &[], body: None },
    Route { method: "get", path: "/api/v1/models/{name}/aliases/{alias}", summary: "The version an alias points at", query: &[], body: None },
    Route {
        method: "put",
        path: "/api/v1/models/{name}/aliases/{alias}",
        summary: "Point an alias at a version ({\"version\": N}); refused when the bundle's manifest no longer checks out or its golden vectors do not reproduce",
        query: &[],
        body: Some("alias"),
    },
    Route { method: "get", path: "/api/v1/models/{name}/aliases/{alias}/bundle", summary: "The aliased version's robot package as a tar: bundle/, bin/dyad-node, dyad-node.toml, run-dyad-node.sh, README.md (built when the alias is set; a GET never builds: 409 package_missing says to set the alias again)", query: &[], body: None },
    Route {
        method: "post",
        path: "/api/2.0/mlflow/experiments/search",
        summary: "MLflow: experiments (one per dyad experiment name); GET works too. Unknown fields are refused",
        query: &[("filter", "string", "name and creation_time clauses joined by AND"), ("max_results", "integer", "1..=50000, default 1000"), ("page_token", "string", "the previous page's next_page_token")],
        body: None,
    },
    Route { method: "get", path: "/api/2.0/mlflow/experiments/get", summary: "MLflow: one experiment", query: &[("experiment_id", "string", "")], body: None },
    Route { method: "get", path: "/api/2.0/mlflow/experiments/get-by-name", summary: "MLflow: one experiment by name", query: &[("experiment_name", "string", "")], body: None },
    Route {
        method: "post",
        path: "/api/2.0/mlflow/runs/search",
        summary: "MLflow: runs of experiments matching a filter (metrics., params., tags., attributes. clauses joined by AND; params are the experiment's keys, `lstm.epochs`, and each job's, `lstm_PT1.epochs`); order_by puts runs without the key last; GET works too. Unknown fields are refused",
        query: &[("experiment_ids", "string", "repeat for several"), ("filter", "string", "e.g. metrics.position_rmse_deg < 4 AND params.`lstm.epochs` = '5'"), ("order_by", "string", "e.g. metrics.position_rmse_deg ASC; repeat for several"), ("max_results", "integer", "1..=50000, default 1000"), ("page_token", "string", "the previous page's next_page_token")],
        body: None,
    },
    Route { method: "get", path: "/api/2.0/mlflow/runs/get", summary: "MLflow: one run with its latest metrics, params and tags; its artifact_uri is mlflow-artifacts:/runs/<id>", query: &[("run_id", "string", "")], body: None },
    Route { method: "post", path: "/api/2.0/mlflow/runs/set-tag", summary: "MLflow: set a tag on a run ({\"run_id\", \"key\", \"value\"}; mlflow.note.content is its note); the five tags made from the run are refused", query: &[], body: Some("mlflow_tag") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/delete-tag", summary: "MLflow: remove a tag from a run ({\"run_id\", \"key\"})", query: &[], body: Some("mlflow_tag") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/delete", summary: "MLflow: delete a finished run, softly ({\"run_id\"}): it leaves the default listings and searches (run_view_type DELETED_ONLY or ALL shows it) and stays readable by id", query: &[], body: Some("mlflow_run") },
    Route { method: "post", path: "/api/2.0/mlflow/runs/restore", summary: "MLflow: restore a deleted run ({\"run_id\"})", query: &[], body: Some("mlflow_run") },
    Route {
        method: "get",
        path: "/api/2.0/mlflow/metrics/get-history",
        summary: "MLflow: every value of one metric of a run, each with the time it was recorded",
        query: &[("run_id", "string", ""), ("metric_key", "string", "e.g. st_train_loss/fold=all"), ("max_results", "integer", "1..=1000000, default 25000"), ("page_token", "string", "the previous page's next_page_token")],
        body: None,
    },
    Route { method: "get", path: "/api/2.0/mlflow/registered-models/get", summary: "MLflow registry: a model with its latest version and aliases", query: &[("name", "string", "")], body: None },
    Route { method: "get", path: "/api/2.0/mlflow/registered-models/alias", summary: "MLflow registry: the version an alias points at (e.g. name=st&alias=robot)", query: &[("name", "string", ""), ("alias", "string", "")], body: None },
    Route { method: "get", path: "/api/2.0/mlflow/model-versions/get", summary: "MLflow registry: one version (status READY when its golden vectors reproduce)", query: &[("name", "string", ""), ("version", "string", "")], body: None },
    Route {
        method: "get",
        path: "/api/2.0/mlflow/model-versions/search",
        summary: "MLflow registry: versions matching a filter (name, run_id, source, status, version_number), newest first",
        query: &[("filter", "string", "e.g. name = 'st'"), ("max_results", "integer", "1..=200000, default 10000"), ("page_token", "string", "the previous page's next_page_token")],
        body: None,
    },
    Route { method: "post", path: "/api/2.0/mlflow/logged-models/search", summary: "MLflow 3's logged models: always none (dyad's models are registry versions of a run's bundle); its client asks when it lists a run's artifacts", query: &[], body: None },
    Route { method: "get", path: "/api/2.0/mlflow-artifacts/artifacts", summary: "MLflow artifacts: the entries below a path (runs/<id>, runs/<id>/<job>, ...)", query: &[("path", "string", "runs/<id>[/<job>[/<folder>]]")], body: None },
    Route { method: "get", path: "/api/2.0/mlflow-artifacts/artifacts/{path}", summary: "MLflow artifacts: one file (runs/<id>/<job>/<file>)", query: &[], body: None },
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
        params.extend(r.query.iter().map(|(name, ty, description)| {
            json!({"name": name, "in": "query", "required": false, "description": description, "schema": {"type": ty}})
        }));
        let mut op = json!({
            "summary": r.summary,
            "parameters": params,
            "responses": {
                "200": {"description": "OK"},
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
            "schemas": {"Error": {"type": "object", "required": ["error_code", "message"], "properties": {
                "error_code": {"type": "string"}, "message": {"type": "string"}}}},
        },
    })
}

pub async fn get() -> Json<Value> {
    Json(document())
}
