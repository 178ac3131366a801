//! Issue 25 over HTTP: a `[sweep]` file queues a sweep of runs in one go, a bad one is refused
//! naming the key before anything is queued, the answer lists every combination, and cancelling
//! the sweep cancels each of its runs.

use super::*;

async fn post_toml(app: &Router, toml: &str) -> Reply {
    let body = Some(("application/toml", toml.as_bytes().to_vec()));
    call(app, "POST", "/api/v1/runs", Some(TOKEN), body).await
}

pub(super) fn a_sweep_is_queued_ranked_and_cancelled_whole(b: &Backend) {
    let f = fixture(b);
    block(async {
        let runs_before = get(&f.app, "/api/v1/runs").await.json()["total"].clone();
        for (spec, says) in [
            (
                "\"lstm.epoch\" = [1, 2]",
                "`sweep.\"lstm.epoch\"` = 1: epoch is not a key here",
            ),
            (
                "\"lstm.epochs\" = []",
                "`sweep.\"lstm.epochs\"` = []: give one value or more",
            ),
            ("\"lstm.epochs\" = [1, 0]", "`sweep.\"lstm.epochs\"` = 0:"),
            (
                "mode = \"zip\"\n\"lstm.epochs\" = [1, 2]\n\"lstm.seed\" = [1]",
                "mode = \"zip\" pairs",
            ),
            (
                "\"lstm.epochs\" = [1, 2, 3, 4, 5, 6, 7, 8, 9]\n\"lstm.seed\" = [1, 2, 3, 4, 5, 6, 7, 8]",
                "makes 72 runs, over the limit of 64",
            ),
        ] {
            let r = post_toml(&f.app, &format!("{TINY}[windows]\n[lstm]\n[sweep]\n{spec}\n")).await;
            assert_eq!(r.error(StatusCode::BAD_REQUEST), "invalid_sweep", "{spec}");
            let message = r.json()["message"].as_str().unwrap_or_default().to_string();
            assert!(message.contains(says), "{spec}: {message}");
        }
        // An override that breaks the file is the override's fault, not the sweep's.
        let toml = format!("{TINY}[windows]\n[lstm]\n[sweep]\n\"lstm.epochs\" = [1, 2]\n");
        let body = json!({"toml": toml, "overrides": {"lstm.learning_rate": 5}});
        let r = call(&f.app, "POST", "/api/v1/runs", Some(TOKEN), json_body(body)).await;
        assert_eq!(r.error(StatusCode::BAD_REQUEST), "invalid_override");
        let message = r.json()["message"].as_str().unwrap_or_default().to_string();
        assert!(
            message.starts_with("overrides.\"lstm.learning_rate\" = 5:"),
            "{message}"
        );
        let total = get(&f.app, "/api/v1/runs").await.json()["total"].clone();
        assert_eq!(total, runs_before, "a refused sweep queues nothing");
        assert_eq!(f.queued.load(Ordering::SeqCst), 0);

        let r = post_toml(
            &f.app,
            &format!("{TINY}[windows]\n[lstm]\n[sweep]\n\"lstm.epochs\" = [1, 2]\nseed = [3, 4]\n"),
        )
        .await;
        assert_eq!(r.status, StatusCode::CREATED, "{}", r.text());
        let sweep = r.json()["sweep"].clone();
        let id = sweep["id"].as_i64().unwrap();
        assert_eq!(r.headers["location"], format!("/api/v1/sweeps/{id}").as_str());
        assert_eq!(sweep["keys"], json!(["lstm.epochs", "lstm.seed"]));
        assert_eq!(sweep["states"], json!({"queued": 4}));
        let runs: Vec<i64> = serde_json::from_value(sweep["runs"].clone()).unwrap();
        assert_eq!(f.queued.load(Ordering::SeqCst), 1, "the workers are woken once");
        let detail = get(&f.app, &format!("/api/v1/runs/{}", runs[3])).await.json();
        let p = &detail["provenance"];
        assert_eq!(
            p["sweep_values"],
            json!({"lstm.epochs": "2", "lstm.seed": "4"}),
            "{detail}"
        );
        let content = p["experiment_content"].as_str().unwrap();
        assert!(
            content.contains("epochs = 2\nseed = 4") && !content.contains("[sweep]"),
            "{content}"
        );

        let listed = get(&f.app, "/api/v1/sweeps").await.json();
        assert_eq!(listed["sweeps"][0]["id"], json!(id));
        let table = get(&f.app, &format!("/api/v1/sweeps/{id}")).await.json();
        assert_eq!(table["rows"].as_array().unwrap().len(), 4);
        assert_eq!(
            table["rows"][0]["values"],
            json!({"lstm.epochs": "1", "lstm.seed": "3"})
        );
        let md = get(&f.app, &format!("/api/v1/sweeps/{id}?format=md&by=velocity"))
            .await
            .text();
        assert!(
            md.contains("| lstm.epochs | lstm.seed |") && md.contains("velocity rMSE"),
            "{md}"
        );
        let bad = get(&f.app, &format!("/api/v1/sweeps/{id}?by=speed")).await;
        assert_eq!(bad.error(StatusCode::BAD_REQUEST), "invalid_query");
        assert_eq!(
            get(&f.app, "/api/v1/sweeps/999")
                .await
                .error(StatusCode::NOT_FOUND),
            "sweep_not_found"
        );
        assert_eq!(
            get(&f.app, "/api/v1/sweeps/x")
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_sweep_id"
        );

        let cancel = |token: Option<&'static str>| {
            let app = f.app.clone();
            async move { call(&app, "POST", &format!("/api/v1/sweeps/{id}/cancel"), token, None).await }
        };
        assert_eq!(
            cancel(None).await.status,
            StatusCode::UNAUTHORIZED,
            "cancelling needs the token"
        );
        let c = cancel(Some(TOKEN)).await;
        assert_eq!(c.status, StatusCode::OK, "{}", c.text());
        let states: Vec<Value> = c.json()["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["state"].clone())
            .collect();
        assert_eq!(states, vec![json!("cancelled"); 4]);
        for run in runs {
            let state = get(&f.app, &format!("/api/v1/runs/{run}")).await.json()["state"].clone();
            assert_eq!(state, "cancelled");
        }
    });
}
