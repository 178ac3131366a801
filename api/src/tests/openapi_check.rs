//! Issue 26.14: every JSON answer of every documented route has the shape the OpenAPI document
//! says (its schema in `components.schemas`), checked on real answers of the router; and every
//! documented bound is the handler's own (one past it is refused).

use super::*;
use std::collections::BTreeSet;

/// Why `v` does not fit `schema` (`$ref`, `type`, `required`, `properties`, `items`), if it does
/// not; `at` is the JSON path for the message.
fn misfit(v: &Value, schema: &Value, doc: &Value, at: &str) -> Option<String> {
    if let Some(name) = schema["$ref"].as_str() {
        let name = name.trim_start_matches("#/components/schemas/");
        let target = &doc["components"]["schemas"][name];
        assert!(target.is_object(), "{at}: no schema {name}");
        return misfit(v, target, doc, at);
    }
    let kind = match v {
        Value::Null => "null",
        Value::Bool(_) => "boolean",
        Value::Number(n) if n.is_i64() || n.is_u64() => "integer",
        Value::Number(_) => "number",
        Value::String(_) => "string",
        Value::Array(_) => "array",
        Value::Object(_) => "object",
    };
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    let fits = |t: &&str| *t == kind || (*t == "number" && kind == "integer");
    if !types.is_empty() && !types.iter().any(fits) {
        return Some(format!("{at}: {kind}, the document says {types:?}"));
    }
    if let Value::Object(o) = v {
        for k in schema["required"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
        {
            if !o.contains_key(k) {
                return Some(format!("{at}: no {k:?}"));
            }
        }
        for (k, s) in schema["properties"].as_object().into_iter().flatten() {
            if let Some(x) = o.get(k) {
                if let Some(why) = misfit(x, s, doc, &format!("{at}.{k}")) {
                    return Some(why);
                }
            }
        }
    }
    if let (Value::Array(items), Some(s)) = (v, schema.get("items")) {
        for (i, x) in items.iter().enumerate() {
            if let Some(why) = misfit(x, s, doc, &format!("{at}[{i}]")) {
                return Some(why);
            }
        }
    }
    None
}

/// A closed-loop trial's metric rows, so the closed-loop route has a table to answer with.
fn closed_loop_run(store: &Store) -> i64 {
    let e = store.experiment("cl", "name = \"cl\"", "cl").unwrap();
    let run = store.create_run(e, &provenance()).unwrap();
    let job = store.job(run, "closedloop", "closedloop", "cl", &[]).unwrap();
    let row = |key: &str, value: f64, extra: &str| MetricRow {
        key: key.into(),
        value,
        step: None,
        labels: format!(r#"{{"controller":"st","patient":"PT1"{extra}}}"#),
    };
    let mut rows = vec![
        row("closedloop_step_symmetry", 0.98, ""),
        row("closedloop_bounded", 1.0, ""),
        row("closedloop_settling_s", 1.5, ""),
        row("closedloop_events", 2.0, r#","event":"clamps""#),
        row("closedloop_peak_knee_flexion_deg", 55.0, r#","leg":"left""#),
        row("closedloop_hip_rom_deg", 40.0, r#","leg":"right""#),
    ];
    for j in 1..=4 {
        rows.push(row(
            "closedloop_gait_rmse_deg",
            1.0 + j as f64,
            &format!(r#","joint":"{j}""#),
        ));
        rows.push(row(
            "closedloop_torque_rms_nm",
            2.0,
            &format!(r#","joint":"{j}""#),
        ));
        rows.push(row(
            "closedloop_torque_peak_nm",
            5.0,
            &format!(r#","joint":"{j}""#),
        ));
    }
    store
        .job_finished(run, job, "succeeded", 1.0, None, &rows)
        .unwrap();
    store.finish_run(run, "succeeded").unwrap();
    run
}

/// A sweep of two queued runs of the fixture's experiment.
fn queued_sweep(store: &dyad_store::Store) -> i64 {
    let e = store.experiment("tiny", "name = \"tiny\"", "sweep-tiny").unwrap();
    let p = || dyad_store::Provenance {
        git_commit: "abc".into(),
        host: "test".into(),
        details: "{}".into(),
        params: vec![],
    };
    let keys = ["lstm.epochs".to_string()];
    let sweep = dyad_store::NewSweep {
        name: "tiny",
        content: "name = \"tiny\"",
        mode: "grid",
        keys: &keys,
    };
    store.queue_sweep(&sweep, &[(e, p()), (e, p())]).unwrap().0
}

pub(super) fn every_answer_has_its_documented_shape_and_bounds_are_the_handlers(b: &Backend) {
    let f = fixture(b);
    let cl = closed_loop_run(&f.state.store);
    let sw = queued_sweep(&f.state.store);
    block(async {
        let doc = get(&f.app, "/api/v1/openapi.json").await.json();
        let (a, b_) = (f.run_a, f.run_b);
        // A model with a robot alias, so the registry's reads answer wherever they come.
        register_robot(&f.app, a).await;
        let mut queued = 0;
        let mut checked = BTreeSet::new();
        for r in openapi::ROUTES {
            let Some(schema) = r.response else { continue };
            let body = |v: Value| Some(v);
            // The request that makes the route answer with success, on the fixture's data.
            let (uri, sent): (String, Option<Value>) = match (r.method, r.path) {
                ("post", "/api/v1/runs") => (r.path.into(), body(json!({"experiment": "tiny"}))),
                ("post", "/api/v1/runs/{id}/cancel") => (format!("/api/v1/runs/{queued}/cancel"), None),
                ("get", "/api/v1/runs/{id}/closed-loop") => (format!("/api/v1/runs/{cl}/closed-loop"), None),
                ("get", "/api/v1/compare") => (format!("/api/v1/compare?a={a}&b={b_}"), None),
                ("get", "/api/v1/sweeps/{id}") => (format!("/api/v1/sweeps/{sw}"), None),
                ("post", "/api/v1/sweeps/{id}/cancel") => (format!("/api/v1/sweeps/{sw}/cancel"), None),
                ("post", "/api/v1/models") => (r.path.into(), body(json!({"name": "st", "run": a}))),
                ("put", _) => (
                    r.path.replace("{name}", "st").replace("{alias}", "robot"),
                    body(json!({"version": 1})),
                ),
                ("post", "/api/2.0/mlflow/experiments/search") => (r.path.into(), body(json!({}))),
                ("get", "/api/2.0/mlflow/experiments/get") => (format!("{}?experiment_id=1", r.path), None),
                ("get", "/api/2.0/mlflow/experiments/get-by-name") => {
                    (format!("{}?experiment_name=st", r.path), None)
                }
                ("post", "/api/2.0/mlflow/runs/search") => {
                    (r.path.into(), body(json!({"experiment_ids": ["1"]})))
                }
                ("get", "/api/2.0/mlflow/runs/get") => (format!("{}?run_id={a}", r.path), None),
                ("post", "/api/2.0/mlflow/runs/set-tag") => (
                    r.path.into(),
                    body(json!({"run_id": a.to_string(), "key": "note", "value": "x"})),
                ),
                ("post", "/api/2.0/mlflow/runs/delete-tag") => (
                    r.path.into(),
                    body(json!({"run_id": a.to_string(), "key": "note"})),
                ),
                ("post", "/api/2.0/mlflow/runs/delete" | "/api/2.0/mlflow/runs/restore") => {
                    (r.path.into(), body(json!({"run_id": b_.to_string()})))
                }
                ("get", "/api/2.0/mlflow/metrics/get-history") => (
                    format!("{}?run_id={a}&metric_key=train_loss/fold=PT1", r.path),
                    None,
                ),
                ("get", "/api/2.0/mlflow/registered-models/get") => (format!("{}?name=st", r.path), None),
                ("get", "/api/2.0/mlflow/registered-models/alias") => {
                    (format!("{}?name=st&alias=robot", r.path), None)
                }
                ("get", "/api/2.0/mlflow/model-versions/get") => {
                    (format!("{}?name=st&version=1", r.path), None)
                }
                ("post", "/api/2.0/mlflow/logged-models/search") => (r.path.into(), body(json!({}))),
                ("get", "/api/2.0/mlflow-artifacts/artifacts") => (format!("{}?path=runs/{a}", r.path), None),
                (_, path) => (
                    path.replace("{id}", &a.to_string())
                        .replace("{name}", "st")
                        .replace("{alias}", "robot"),
                    None,
                ),
            };
            let reply = call(
                &f.app,
                &r.method.to_uppercase(),
                &uri,
                Some(TOKEN),
                sent.and_then(json_body),
            )
            .await;
            assert!(
                reply.status.is_success(),
                "{} {uri}: {} {}",
                r.method,
                reply.status,
                reply.text()
            );
            let v = reply.json();
            if let Some(why) = misfit(&v, &json!({"$ref": schema}), &doc, "$") {
                panic!("{} {uri} ({schema}): {why}\n{v}", r.method);
            }
            if r.path == "/api/v1/runs" && r.method == "post" {
                queued = v["id"].as_i64().unwrap();
            }
            checked.insert((r.method, r.path));
        }
        let json_routes = openapi::ROUTES.iter().filter(|r| r.response.is_some()).count();
        assert_eq!(checked.len(), json_routes);
        // Every documented bound is the handler's: its ends answer, one past them is refused.
        let mut bounded = 0;
        for r in openapi::ROUTES.iter().filter(|r| r.method == "get") {
            for p in r.query.iter().filter(|p| p.bounds.is_some()) {
                let (min, max) = p.bounds.unwrap();
                let base = match r.path {
                    "/api/2.0/mlflow/metrics/get-history" => {
                        format!("{}?run_id={a}&metric_key=train_loss/fold=PT1&", r.path)
                    }
                    path => format!("{}?", path.replace("{id}", &a.to_string())),
                };
                for (n, ok) in [(min, true), (max, true), (min - 1, false), (max + 1, false)] {
                    let reply = get(&f.app, &format!("{base}{}={n}", p.name)).await;
                    assert_eq!(
                        reply.status.is_success(),
                        ok,
                        "{} {}={n}: {}",
                        r.path,
                        p.name,
                        reply.text()
                    );
                }
                bounded += 1;
            }
        }
        assert!(bounded >= 6, "{bounded} bounded parameters checked");
        // The documented defaults and bounds are in the document itself.
        let limit = &doc["paths"]["/api/v1/runs"]["get"]["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "limit")
            .unwrap()["schema"];
        assert_eq!(
            (limit["default"].as_i64(), limit["maximum"].as_i64()),
            (Some(50), Some(500))
        );
    });
}

#[test]
fn the_checker_finds_what_does_not_fit() {
    let doc = json!({"components": {"schemas": {"P": {"type": "object", "required": ["x"],
        "properties": {"x": {"type": "integer"}, "y": {"type": ["string", "null"]}}}}}});
    let p = json!({"$ref": "#/components/schemas/P"});
    assert_eq!(misfit(&json!({"x": 1, "y": null}), &p, &doc, "$"), None);
    assert!(misfit(&json!({"y": "a"}), &p, &doc, "$")
        .unwrap()
        .contains("no \"x\""));
    assert!(misfit(&json!({"x": 1.5}), &p, &doc, "$").unwrap().contains("$.x"));
    assert!(misfit(&json!({"x": 1, "y": 3}), &p, &doc, "$").is_some());
    assert!(misfit(
        &json!([{"x": "1"}]),
        &json!({"type": "array", "items": p}),
        &doc,
        "$"
    )
    .is_some());
}
