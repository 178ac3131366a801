//! Issue 26's MLflow parity and what the API says about a run: the real MLflow client against
//! the router served on a loopback port (params as the experiment names them, metric times,
//! artifacts, the registry), the details MLflow clients rely on, and a run's provenance,
//! artifacts and table as the API gives them.

use super::*;
use std::collections::BTreeMap;

/// Serves the fixture's router on a loopback port until the test's runtime ends; its URL.
async fn serve(app: &Router) -> String {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = app.clone();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    format!("http://{addr}")
}

/// Runs tests/python/SCRIPT with the project's venv; its stdout (panics with its output when
/// it fails).
async fn python(script: &str, args: Vec<String>) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let interpreter = root.join(".venv/bin/python");
    assert!(
        interpreter.exists(),
        "{} is missing: run scripts/setup to create the venv with mlflow",
        interpreter.display()
    );
    let script = root.join("tests/python").join(script);
    let out = tokio::task::spawn_blocking(move || {
        std::process::Command::new(interpreter)
            .arg(script)
            .args(args)
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

pub(super) fn mlflow_clients_read_params_times_artifacts_and_the_registry(b: &Backend) {
    let f = fixture(b);
    block(async {
        register_robot(&f.app, f.run_a).await;
        let url = serve(&f.app).await;
        let golden = f
            .dir
            .path()
            .join("artifacts/objects")
            .join(&f.bundle_hash)
            .join("golden.json");
        let out = python(
            "mlflow_parity.py",
            vec![
                url,
                f.run_a.to_string(),
                f.run_b.to_string(),
                golden.display().to_string(),
                TOKEN.to_string(),
            ],
        )
        .await;
        assert!(out.starts_with("ok"), "{out}");
    });
}

pub(super) fn mlflow_details_clients_rely_on(b: &Backend) {
    let f = fixture(b);
    // order_by: a run without the key comes last in either direction, in SQL and in
    // memory (a metric on a run whose latest values are not yet made).
    let store = &f.state.store;
    let e = store.experiment("st", "name = \"st\" # c", "c").unwrap();
    let c = store
        .create_run(
            e,
            &Provenance {
                params: vec![("only_c".into(), "\"x\"".into())],
                ..provenance()
            },
        )
        .unwrap();
    let job = store.job(c, "evaluate", "evaluate", "k", &[]).unwrap();
    let only_c = MetricRow {
        key: "only_c".into(),
        value: 1.0,
        step: None,
        labels: "{}".into(),
    };
    store
        .job_finished(c, job, "succeeded", 1.0, None, &[only_c])
        .unwrap();
    store.finish_run(c, "succeeded").unwrap();
    block(async {
        // A queued run has its experiment's keys as params from the start.
        let queued = queue_tiny(&f.app).await;
        let run = get(&f.app, &format!("/api/2.0/mlflow/runs/get?run_id={queued}"))
            .await
            .json();
        let params: Vec<(&str, &str)> = run["run"]["data"]["params"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p["key"].as_str().unwrap(), p["value"].as_str().unwrap()))
            .collect();
        assert!(params.contains(&("dataset.simulate.dyads", "2")), "{params:?}");
        assert!(params.contains(&("name", "tiny")), "{params:?}");
        // Unknown routes and fields, MLflow's way.
        for uri in [
            "/api/2.0/mlflow/runs/nope",
            "/api/2.0/mlflow/registered-models/nope",
        ] {
            assert_eq!(
                get(&f.app, uri).await.error(StatusCode::NOT_FOUND),
                "ENDPOINT_NOT_FOUND"
            );
        }
        assert_eq!(
            get(&f.app, "/api/v1/nope").await.error(StatusCode::NOT_FOUND),
            "route_not_found"
        );
        let typo = call(
            &f.app,
            "POST",
            "/api/2.0/mlflow/runs/search",
            None,
            json_body(json!({"experiment_ids": ["1"], "filter_str": "metrics.x < 1"})),
        )
        .await;
        assert_eq!(typo.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        let m = typo.json()["message"].as_str().unwrap().to_string();
        assert!(m.contains("filter_str") && m.contains("filter"), "{m}");
        for uri in [
            "/api/2.0/mlflow/runs/get?run_id=1&runid=1",
            "/api/2.0/mlflow/metrics/get-history?run_id=1&metric_key=x&max_result=5",
            "/api/2.0/mlflow/experiments/get?experiment_id=1&name=st",
        ] {
            let r = get(&f.app, uri).await;
            assert_eq!(
                r.error(StatusCode::BAD_REQUEST),
                "INVALID_PARAMETER_VALUE",
                "{uri}"
            );
        }
        // max_results: MLflow's bounds, refused outside them with the bounds.
        let over = get(
            &f.app,
            "/api/2.0/mlflow/runs/search?experiment_ids=1&max_results=50001",
        )
        .await;
        assert_eq!(over.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        assert!(over.text().contains("1..=50000"), "{}", over.text());
        for field in ["metrics.only_c", "params.only_c"] {
            for dir in ["ASC", "DESC"] {
                let r = call(
                    &f.app,
                    "POST",
                    "/api/2.0/mlflow/runs/search",
                    None,
                    json_body(json!({"experiment_ids": ["1"], "order_by": [format!("{field} {dir}")]})),
                )
                .await;
                let ids: Vec<String> = r.json()["runs"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|r| r["info"]["run_id"].as_str().unwrap().to_string())
                    .collect();
                assert_eq!(ids.first(), Some(&c.to_string()), "{field} {dir}: {ids:?}");
                assert_eq!(ids.len(), 3, "{ids:?}");
            }
        }
    });
}

pub(super) fn runs_say_where_they_came_from_and_artifacts_name_their_jobs(b: &Backend) {
    let f = fixture(b);
    block(async {
        // 11: provenance with the experiment's text and hash, the host and the commit.
        let run = get(&f.app, &format!("/api/v1/runs/{}", f.run_a)).await.json();
        let p = &run["provenance"];
        assert!(
            p["experiment_content"].as_str().unwrap().contains("epochs = 3"),
            "{p}"
        );
        assert_eq!(p["experiment_hash"], "a");
        assert_eq!(
            (p["host"].as_str(), p["git_commit"].as_str()),
            (Some("test"), Some("abc"))
        );
        // 12: each artifact names its job (and the fold where the job has one).
        let listing = get(&f.app, &format!("/api/v1/runs/{}/artifacts", f.run_a))
            .await
            .json();
        let jobs: Vec<(&str, &str)> = listing["artifacts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| (a["job"].as_str().unwrap(), a["kind"].as_str().unwrap()))
            .collect();
        assert_eq!(jobs, [("package", "package"), ("forcefield", "forcefield")]);
        // 13: the table's JSON labels its means and stds; the CSV has the across-folds rows.
        let table = get(&f.app, &format!("/api/v1/runs/{}/table", f.run_a))
            .await
            .json();
        let loo = &table["loo_position"];
        assert!(
            loo["mean"].as_f64().is_some() && loo["std"].as_f64().is_some(),
            "{loo}"
        );
        let csv = get(&f.app, &format!("/api/v1/runs/{}/table?format=csv", f.run_a))
            .await
            .text();
        let across: Vec<&str> = csv
            .lines()
            .filter(|l| l.starts_with("lstm,across_folds,"))
            .collect();
        assert_eq!(across.len(), 1, "{csv}");
        let header_columns = csv.lines().next().unwrap().split(',').count();
        assert!(
            csv.lines().all(|l| l.split(',').count() == header_columns),
            "{csv}"
        );
    });
}

pub(super) fn runs_are_tagged_noted_deleted_and_restored_with_the_token(b: &Backend) {
    let f = fixture(b);
    block(async {
        let post = |uri: &'static str, token: Option<&'static str>, body: Value| {
            let app = f.app.clone();
            async move { call(&app, "POST", uri, token, json_body(body)).await }
        };
        let a = f.run_a.to_string();
        let note = json!({"run_id": a, "key": "mlflow.note.content", "value": "first"});
        assert_eq!(
            post("/api/2.0/mlflow/runs/set-tag", None, note.clone())
                .await
                .status,
            StatusCode::UNAUTHORIZED
        );
        // The view of a finished run is kept; a tag makes it anew.
        let tags_of = |id: String| {
            let app = f.app.clone();
            async move {
                get(&app, &format!("/api/2.0/mlflow/runs/get?run_id={id}"))
                    .await
                    .json()["run"]["data"]["tags"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|t| {
                        (
                            t["key"].as_str().unwrap().to_string(),
                            t["value"].as_str().unwrap().to_string(),
                        )
                    })
                    .collect::<BTreeMap<String, String>>()
            }
        };
        assert!(!tags_of(a.clone()).await.contains_key("mlflow.note.content"));
        let set = post("/api/2.0/mlflow/runs/set-tag", Some(TOKEN), note).await;
        assert_eq!(set.status, StatusCode::OK, "{}", set.text());
        assert_eq!(tags_of(a.clone()).await["mlflow.note.content"], "first");
        let reserved = post(
            "/api/2.0/mlflow/runs/set-tag",
            Some(TOKEN),
            json!({"run_id": a, "key": "dyad.state", "value": "succeeded"}),
        )
        .await;
        assert_eq!(reserved.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        assert!(reserved.text().contains("dyad.state"), "{}", reserved.text());
        let long = post(
            "/api/2.0/mlflow/runs/set-tag",
            Some(TOKEN),
            json!({"run_id": a, "key": "x", "value": "v".repeat(8001)}),
        )
        .await;
        assert_eq!(long.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        let missing = post(
            "/api/2.0/mlflow/runs/delete-tag",
            Some(TOKEN),
            json!({"run_id": a, "key": "never-set"}),
        )
        .await;
        assert_eq!(missing.error(StatusCode::NOT_FOUND), "RESOURCE_DOES_NOT_EXIST");
        // A queued run is not deleted; a finished one leaves the listings and comes back.
        let queued = queue_tiny(&f.app).await.to_string();
        let busy = post(
            "/api/2.0/mlflow/runs/delete",
            Some(TOKEN),
            json!({"run_id": queued}),
        )
        .await;
        assert_eq!(busy.error(StatusCode::BAD_REQUEST), "INVALID_STATE");
        let listed = |app: Router| async move {
            get(&app, "/api/v1/runs").await.json()["runs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r["id"].as_i64().unwrap())
                .collect::<Vec<i64>>()
        };
        let deleted = post("/api/2.0/mlflow/runs/delete", Some(TOKEN), json!({"run_id": a})).await;
        assert_eq!(deleted.status, StatusCode::OK, "{}", deleted.text());
        assert!(!listed(f.app.clone()).await.contains(&f.run_a));
        let run = get(&f.app, &format!("/api/2.0/mlflow/runs/get?run_id={a}"))
            .await
            .json();
        assert_eq!(run["run"]["info"]["lifecycle_stage"], "deleted");
        let search = |view: &'static str| {
            let app = f.app.clone();
            async move {
                let r = call(
                    &app,
                    "POST",
                    "/api/2.0/mlflow/runs/search",
                    None,
                    json_body(json!({"experiment_ids": ["1"], "run_view_type": view})),
                )
                .await;
                r.json()["runs"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|r| r["info"]["run_id"].as_str().unwrap().to_string())
                    .collect::<Vec<String>>()
            }
        };
        assert_eq!(search("DELETED_ONLY").await, std::slice::from_ref(&a));
        assert!(!search("ACTIVE_ONLY").await.contains(&a));
        assert!(search("ALL").await.contains(&a));
        let bad = call(
            &f.app,
            "POST",
            "/api/2.0/mlflow/runs/search",
            None,
            json_body(json!({"experiment_ids": ["1"], "run_view_type": "SOME"})),
        )
        .await;
        assert_eq!(bad.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        let restored = post("/api/2.0/mlflow/runs/restore", Some(TOKEN), json!({"run_id": a})).await;
        assert_eq!(restored.status, StatusCode::OK, "{}", restored.text());
        assert!(listed(f.app.clone()).await.contains(&f.run_a));
        let gone = post(
            "/api/2.0/mlflow/runs/delete",
            Some(TOKEN),
            json!({"run_id": "999"}),
        )
        .await;
        assert_eq!(gone.error(StatusCode::NOT_FOUND), "RESOURCE_DOES_NOT_EXIST");
    });
}
