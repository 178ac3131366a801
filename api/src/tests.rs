//! The router driven in-process (`tower::ServiceExt::oneshot`) against a real store in a
//! temporary folder, each test once per backend under test (`dyad_store::testing`): SQLite
//! always, PostgreSQL too when DYAD_TEST_POSTGRES_URL is set.

use super::*;
use axum::body::{Body, Bytes};
use axum::http::{HeaderMap, Request, StatusCode};
use dyad_runner::BuildInfo;
use dyad_store::testing::{Backend, TestStore};
use dyad_store::{ArtifactRow, GoldenCheck, MetricRow, Provenance, Store};
use serde_json::{json, Value};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use tower::ServiceExt;

const TOKEN: &str = "test-token-0123456789abcdef";
const TINY: &str =
    "name = \"tiny\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[ingest]\n[sync]\n";

/// A stand-in for the libtorch tools: a bundle passes when its golden.json says "reproduces";
/// its package is the bundle under `bundle/` plus a README, refused like the real one when the
/// bundle does not pass.
struct MarkerVerifier;

impl BundleTools for MarkerVerifier {
    fn verify(&self, bundle: &Path) -> Result<GoldenCheck, String> {
        let text = std::fs::read_to_string(bundle.join("golden.json")).map_err(|e| e.to_string())?;
        let passed = text.contains("reproduces");
        Ok(GoldenCheck {
            passed,
            max_abs_diff: Some(if passed { 1e-7 } else { 0.5 }),
            message: if passed {
                "ok".into()
            } else {
                "max |diff| 5.0e-1".into()
            },
        })
    }

    fn package(&self, bundle: &Path, out: &Path) -> Result<(), String> {
        if !self.verify(bundle)?.passed {
            return Err("the bundle does not reproduce its golden vectors".into());
        }
        if bundle.join("no-node-binary").exists() {
            return Err(
                "no dyad-node beside the server's dyad: build it (cargo build --release -p dyad-node)".into(),
            );
        }
        std::fs::create_dir_all(out.join("bundle")).map_err(|e| e.to_string())?;
        for entry in std::fs::read_dir(bundle).map_err(|e| e.to_string())? {
            let entry = entry.map_err(|e| e.to_string())?;
            std::fs::copy(entry.path(), out.join("bundle").join(entry.file_name()))
                .map_err(|e| e.to_string())?;
        }
        std::fs::write(out.join("README.md"), "robot package").map_err(|e| e.to_string())
    }
}

struct Fixture {
    app: Router,
    state: AppState,
    dir: tempfile::TempDir,
    queued: Arc<AtomicUsize>,
    /// A succeeded run with fold metrics and a bundle; `run_b` the same with other numbers.
    run_a: i64,
    run_b: i64,
    bundle_hash: String,
    plot_hash: String,
    /// Keeps the store's database (a PostgreSQL one is dropped with it); after `state`, so the
    /// store closes first.
    _db: TestStore,
}

fn provenance() -> Provenance {
    Provenance {
        git_commit: "abc".into(),
        host: "test".into(),
        details: "{}".into(),
        params: vec![],
    }
}

fn st_metrics(base: f64) -> Vec<MetricRow> {
    let mut rows = Vec::new();
    for (i, fold) in ["all", "PT1", "PT2", "PT3"].iter().enumerate() {
        for j in 1..=4 {
            for (q, unit, scale) in [("position", "deg", 1.0), ("velocity", "deg/s", 10.0)] {
                let value = scale * (base + i as f64 * 0.5 + j as f64 * 0.1);
                rows.push(MetricRow {
                    key: "st_rmse".into(),
                    value,
                    step: None,
                    labels: format!(r#"{{"fold":"{fold}","joint":"{j}","quantity":"{q}","unit":"{unit}"}}"#),
                });
                // The held-out patients calibrated on their first 60 s: 1 deg (10 deg/s) better.
                if i > 0 {
                    rows.push(MetricRow {
                        key: "st_calibrated_rmse".into(),
                        value: value - scale,
                        step: None,
                        labels: format!(
                            r#"{{"fold":"{fold}","joint":"{j}","method":"offset","quantity":"{q}","seconds":"60","unit":"{unit}"}}"#
                        ),
                    });
                }
            }
        }
    }
    rows
}

fn seeded_run(s: &Store, dir: &Path, base: f64, tag: &str) -> (i64, String, String) {
    let content = format!("name = \"st\" # {tag}\n[lstm]\nepochs = 3\nschedule = \"cosine\"\n");
    let e = s.experiment("st", &content, tag).unwrap();
    let p = Provenance {
        params: dyad_runner::experiment_params(&content),
        ..provenance()
    };
    let run = s.create_run(e, &p).unwrap();
    let hash = |name: &str| dyad_runner::ContentHash::of(format!("{tag}{name}").as_bytes()).0;
    let (eval_key, bundle_key, plot_key) = (hash("e"), hash("b"), hash("p"));
    let curve: Vec<MetricRow> = (0..3)
        .map(|step| MetricRow {
            key: "train_loss".into(),
            value: 1.0 / (step + 1) as f64,
            step: Some(step),
            labels: r#"{"fold":"PT1"}"#.into(),
        })
        .collect();
    let lstm = s.job(run, "lstm_PT1", "lstm", &hash("l"), &[]).unwrap();
    // Each epoch's loss as the runner records it, the moment the job prints it.
    for point in &curve {
        s.metrics_seen(run, lstm, std::slice::from_ref(point)).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(3));
    }
    s.job_finished(run, lstm, "succeeded", 2.0, None, &curve).unwrap();
    let eval = s.job(run, "evaluate", "evaluate", &eval_key, &[]).unwrap();
    s.job_finished(run, eval, "succeeded", 1.0, None, &st_metrics(base))
        .unwrap();
    for (name, stage, key) in [
        ("package", "package", &bundle_key),
        ("forcefield", "forcefield", &plot_key),
    ] {
        let job = s.job(run, name, stage, key, &[]).unwrap();
        s.job_finished(run, job, "cached", 0.0, None, &[]).unwrap();
        let folder = dir.join("artifacts/objects").join(key);
        std::fs::create_dir_all(&folder).unwrap();
        s.artifact(&ArtifactRow {
            hash: key.clone(),
            path: folder.display().to_string(),
            bytes: 10,
            kind: stage.into(),
        })
        .unwrap();
    }
    let bundle = dir.join("artifacts/objects").join(&bundle_key);
    std::fs::write(bundle.join("model.pt"), b"torchscript").unwrap();
    std::fs::write(bundle.join("golden.json"), r#"{"note": "reproduces"}"#).unwrap();
    dyad_bundle::testing::manifest()
        .write(&bundle.join(dyad_bundle::MANIFEST_FILE))
        .unwrap();
    let plots = dir.join("artifacts/objects").join(&plot_key);
    std::fs::create_dir_all(plots.join("plots")).unwrap();
    std::fs::write(plots.join("plots/field.png"), [0x89, b'P', b'N', b'G']).unwrap();
    std::fs::write(
        plots.join("plots/field.svg"),
        "<svg xmlns=\"http://www.w3.org/2000/svg\"/>",
    )
    .unwrap();
    std::fs::write(dir.join("secret.txt"), "outside").unwrap();
    std::os::unix::fs::symlink(dir.join("secret.txt"), plots.join("escape.txt")).unwrap();
    s.finish_run(run, "succeeded").unwrap();
    (run, bundle_key, plot_key)
}

fn fixture_with(b: &Backend, tokens: Tokens, reads_need_token: bool) -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("experiments")).unwrap();
    std::fs::write(dir.path().join("experiments/tiny.toml"), TINY).unwrap();
    let mut db = b.fresh();
    let store = db.take();
    let (run_a, bundle_hash, plot_hash) = seeded_run(&store, dir.path(), 2.0, "a");
    let (run_b, _, _) = seeded_run(&store, dir.path(), 2.5, "b");
    let queued = Arc::new(AtomicUsize::new(0));
    let counter = queued.clone();
    let config = ApiConfig {
        store,
        artifacts: dir.path().join("artifacts"),
        experiments: dir.path().join("experiments"),
        data_roots: vec![],
        build: BuildInfo {
            git_commit: "abc".into(),
            dyad_version: "0.1.0".into(),
        },
        tokens,
        reads_need_token,
        max_body_bytes: 64 * 1024,
        verifier: Arc::new(MarkerVerifier),
        on_queued: Arc::new(move || {
            counter.fetch_add(1, Ordering::SeqCst);
        }),
        table_cache: TableCache::new(16),
        run_views: RunViews::new(16),
    };
    let state = AppState::new(config);
    Fixture {
        app: router(state.clone()),
        state,
        dir,
        queued,
        run_a,
        run_b,
        bundle_hash,
        plot_hash,
        _db: db,
    }
}

/// Runs a test body on a runtime of its own. The fixture lives outside it: the store owns a
/// runtime of its own, which must not be built or dropped inside an async context.
fn block<F: std::future::Future<Output = ()>>(body: F) {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(body)
}

fn fixture(b: &Backend) -> Fixture {
    fixture_with(b, Tokens::new(vec![("alice".into(), TOKEN.into())]), false)
}

struct Reply {
    status: StatusCode,
    headers: HeaderMap,
    body: Bytes,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    /// The API's error shape, with the expected status.
    fn error(&self, status: StatusCode) -> String {
        assert_eq!(self.status, status, "{}", self.text());
        let v = self.json();
        assert!(v["message"].as_str().is_some_and(|m| !m.is_empty()), "{v}");
        v["error_code"].as_str().unwrap().to_string()
    }
}

async fn call(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: Option<(&str, Vec<u8>)>,
) -> Reply {
    let mut req = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        req = req.header("authorization", format!("Bearer {t}"));
    }
    let body = match body {
        Some((content_type, bytes)) => {
            req = req.header("content-type", content_type);
            Body::from(bytes)
        }
        None => Body::empty(),
    };
    let res = app.clone().oneshot(req.body(body).unwrap()).await.unwrap();
    let status = res.status();
    let headers = res.headers().clone();
    let body = http_body_util::BodyExt::collect(res.into_body())
        .await
        .unwrap()
        .to_bytes();
    Reply {
        status,
        headers,
        body,
    }
}

async fn get(app: &Router, uri: &str) -> Reply {
    call(app, "GET", uri, None, None).await
}

/// Queues the fixture's tiny experiment with the token; its run id.
async fn queue_tiny(app: &Router) -> i64 {
    let queued = call(
        app,
        "POST",
        "/api/v1/runs",
        Some(TOKEN),
        json_body(json!({"experiment": "tiny"})),
    )
    .await;
    assert_eq!(queued.status, StatusCode::CREATED, "{}", queued.text());
    queued.json()["id"].as_i64().unwrap()
}

/// Registers run `run`'s bundle as model `st` and points its `robot` alias at that version,
/// with the token.
async fn register_robot(app: &Router, run: i64) {
    let v = call(
        app,
        "POST",
        "/api/v1/models",
        Some(TOKEN),
        json_body(json!({"name": "st", "run": run})),
    )
    .await;
    assert_eq!(v.status, StatusCode::CREATED, "{}", v.text());
    let version = v.json()["version"].clone();
    let robot = call(
        app,
        "PUT",
        "/api/v1/models/st/aliases/robot",
        Some(TOKEN),
        json_body(json!({"version": version})),
    )
    .await;
    assert_eq!(robot.status, StatusCode::OK, "{}", robot.text());
}

fn json_body(v: Value) -> Option<(&'static str, Vec<u8>)> {
    Some(("application/json", v.to_string().into_bytes()))
}

fn every_documented_route_is_routed(b: &Backend) {
    let f = fixture(b);
    block(async {
        let doc = get(&f.app, "/api/v1/openapi.json").await.json();
        assert_eq!(doc["openapi"], "3.1.0");
        for r in openapi::ROUTES {
            let uri = r
                .path
                .replace("{id}", "1")
                .replace("{hash}", &"0".repeat(64))
                .replace("{path}", "x.png")
                .replace("{name}", "st")
                .replace("{alias}", "robot");
            assert!(
                doc["paths"][r.path][r.method].is_object(),
                "{} {}",
                r.method,
                r.path
            );
            let reply = call(&f.app, &r.method.to_uppercase(), &uri, Some(TOKEN), None).await;
            if !reply.status.is_success() {
                let code = reply.json()["error_code"].as_str().unwrap().to_string();
                assert!(
                    !["route_not_found", "method_not_allowed", "ENDPOINT_NOT_FOUND"].contains(&code.as_str()),
                    "{} {uri}: {code}",
                    r.method
                );
            }
        }
        let health = get(&f.app, "/healthz").await;
        assert_eq!(
            (health.status, health.json()["runs"].as_i64()),
            (StatusCode::OK, Some(2))
        );
        assert_eq!(
            get(&f.app, "/api/v1/nope").await.error(StatusCode::NOT_FOUND),
            "route_not_found"
        );
        let wrong = call(&f.app, "DELETE", "/api/v1/runs", Some(TOKEN), None).await;
        assert_eq!(wrong.error(StatusCode::METHOD_NOT_ALLOWED), "method_not_allowed");
    });
}

fn writes_need_the_token_and_no_token_means_no_writes(b: &Backend) {
    let f = fixture(b);
    let closed = fixture_with(b, Tokens::default(), false);
    let remote = fixture_with(b, Tokens::new(vec![("alice".into(), TOKEN.into())]), true);
    block(async {
        let body = || json_body(json!({"experiment": "tiny"}));
        let none = call(&f.app, "POST", "/api/v1/runs", None, body()).await;
        assert_eq!(none.error(StatusCode::UNAUTHORIZED), "unauthorized");
        assert_eq!(none.headers["www-authenticate"], "Bearer");
        let wrong = call(&f.app, "POST", "/api/v1/runs", Some("not-the-token"), body()).await;
        assert_eq!(wrong.error(StatusCode::UNAUTHORIZED), "unauthorized");
        for (method, uri) in [
            ("POST", format!("/api/v1/runs/{}/cancel", f.run_a)),
            ("POST", "/api/v1/models".to_string()),
            ("PUT", "/api/v1/models/st/aliases/robot".to_string()),
        ] {
            let r = call(&f.app, method, &uri, None, json_body(json!({}))).await;
            assert_eq!(
                r.error(StatusCode::UNAUTHORIZED),
                "unauthorized",
                "{method} {uri}"
            );
        }
        assert_eq!(f.queued.load(Ordering::SeqCst), 0);
        // Reads are open on loopback.
        assert_eq!(get(&f.app, "/api/v1/runs").await.status, StatusCode::OK);

        let r = call(&closed.app, "POST", "/api/v1/runs", Some(TOKEN), body()).await;
        assert_eq!(r.error(StatusCode::FORBIDDEN), "writes_disabled");
        assert!(r.json()["message"].as_str().unwrap().contains("DYAD_API_TOKEN"));

        assert_eq!(
            get(&remote.app, "/api/v1/runs")
                .await
                .error(StatusCode::UNAUTHORIZED),
            "unauthorized"
        );
        let ok = call(&remote.app, "GET", "/api/v1/runs", Some(TOKEN), None).await;
        assert_eq!(ok.status, StatusCode::OK);
        assert_eq!(get(&remote.app, "/healthz").await.status, StatusCode::OK);

        // The dashboard's cookie opens reads (a page, the API) but never a write.
        let with_cookie = |method: &str, uri: &str, cookie: &str, body: Option<(&str, Vec<u8>)>| {
            let mut req = Request::builder()
                .method(method)
                .uri(uri)
                .header("cookie", format!("theme=dark; dyad_token={cookie}"));
            let body = match body {
                Some((ct, bytes)) => {
                    req = req.header("content-type", ct);
                    Body::from(bytes)
                }
                None => Body::empty(),
            };
            remote.app.clone().oneshot(req.body(body).unwrap())
        };
        for uri in ["/api/v1/runs", "/"] {
            let r = with_cookie("GET", uri, TOKEN, None).await.unwrap();
            assert_eq!(r.status(), StatusCode::OK, "{uri}");
        }
        let wrong = with_cookie("GET", "/", "not-the-token", None).await.unwrap();
        assert_eq!(wrong.status(), StatusCode::UNAUTHORIZED);
        let write = with_cookie("POST", "/api/v1/runs", TOKEN, body()).await.unwrap();
        assert_eq!(write.status(), StatusCode::UNAUTHORIZED);
        assert_eq!(remote.queued.load(Ordering::SeqCst), 0);
    });
}

fn queueing_validates_first_and_records_who(b: &Backend) {
    let f = fixture(b);
    block(async {
        let ok = call(
            &f.app,
            "POST",
            "/api/v1/runs",
            Some(TOKEN),
            json_body(json!({"experiment": "tiny", "overrides": {"sync.rate_hz": 250.0}})),
        )
        .await;
        assert_eq!(ok.status, StatusCode::CREATED, "{}", ok.text());
        let run = ok.json();
        assert_eq!(
            (run["state"].as_str(), run["experiment"].as_str()),
            (Some("queued"), Some("tiny"))
        );
        assert_eq!(ok.headers["location"], format!("/api/v1/runs/{}", run["id"]));
        assert_eq!(run["provenance"]["submitted_by"], "alice");
        assert_eq!(run["provenance"]["overrides"]["sync.rate_hz"], 250.0);
        assert_eq!(f.queued.load(Ordering::SeqCst), 1);
        let toml = call(
            &f.app,
            "POST",
            "/api/v1/runs",
            Some(TOKEN),
            Some(("application/toml", TINY.into())),
        )
        .await;
        assert_eq!(toml.status, StatusCode::CREATED, "{}", toml.text());

        let bad = |body: &str| {
            let body = body.to_string();
            let app = f.app.clone();
            async move {
                call(
                    &app,
                    "POST",
                    "/api/v1/runs",
                    Some(TOKEN),
                    Some(("application/toml", body.into_bytes())),
                )
                .await
            }
        };
        let range = bad(&TINY.replace("dyads = 2", "dyads = 0")).await;
        assert_eq!(range.error(StatusCode::BAD_REQUEST), "invalid_experiment");
        assert!(range.json()["message"]
            .as_str()
            .unwrap()
            .contains("dataset.simulate.dyads"));
        assert_eq!(
            bad("name = [").await.error(StatusCode::BAD_REQUEST),
            "invalid_experiment"
        );
        let malformed = call(
            &f.app,
            "POST",
            "/api/v1/runs",
            Some(TOKEN),
            Some(("application/json", b"{\"experiment\":".to_vec())),
        )
        .await;
        assert_eq!(malformed.error(StatusCode::BAD_REQUEST), "invalid_json");
        // Issue 19.9: raw data over HTTP only under --data-root (none here).
        let etc = bad("name = \"etc\"\n[dataset]\nraw = \"/etc\"\n[ingest]\n").await;
        assert_eq!(etc.error(StatusCode::BAD_REQUEST), "raw_path_not_allowed");
        let message = etc.json()["message"].as_str().unwrap().to_string();
        assert!(
            message.contains("dataset.raw") && message.contains("--data-root"),
            "{message}"
        );
        let huge = call(
            &f.app,
            "POST",
            "/api/v1/runs",
            Some(TOKEN),
            Some(("application/toml", vec![b'#'; 65 * 1024])),
        )
        .await;
        assert_eq!(huge.error(StatusCode::PAYLOAD_TOO_LARGE), "body_too_large");
        let media = call(
            &f.app,
            "POST",
            "/api/v1/runs",
            Some(TOKEN),
            Some(("image/png", vec![1])),
        )
        .await;
        assert_eq!(
            media.error(StatusCode::UNSUPPORTED_MEDIA_TYPE),
            "unsupported_media_type"
        );
        // Nothing invalid was queued.
        assert_eq!(f.queued.load(Ordering::SeqCst), 2);
        let queued = get(&f.app, "/api/v1/runs?state=queued").await.json();
        assert_eq!(queued["total"], 2);
    });
}

fn runs_list_filters_and_paginates_and_bad_parameters_are_400(b: &Backend) {
    let f = fixture(b);
    block(async {
        let all = get(&f.app, "/api/v1/runs").await.json();
        assert_eq!(all["total"], 2);
        assert_eq!(all["runs"][0]["id"], f.run_b, "newest first");
        let page = get(&f.app, "/api/v1/runs?limit=1").await.json();
        assert_eq!(
            (
                page["runs"].as_array().unwrap().len(),
                page["next_offset"].as_i64()
            ),
            (1, Some(1))
        );
        let last = get(&f.app, "/api/v1/runs?limit=1&offset=1").await.json();
        assert_eq!(
            (last["runs"][0]["id"].as_i64(), last["next_offset"].as_i64()),
            (Some(f.run_a), None)
        );
        assert_eq!(
            get(&f.app, "/api/v1/runs?experiment=st&state=succeeded")
                .await
                .json()["total"],
            2
        );
        // An experiment the server has never seen is a 400 naming the known ones (issue 26.4).
        assert_eq!(
            get(&f.app, "/api/v1/runs?experiment=nope")
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_query"
        );
        for (uri, code) in [
            ("/api/v1/runs?limit=0", "invalid_pagination"),
            ("/api/v1/runs?limit=100000", "invalid_pagination"),
            ("/api/v1/runs?offset=-1", "invalid_pagination"),
            ("/api/v1/runs?limit=ten", "invalid_query"),
            ("/api/v1/runs?state=done", "invalid_query"),
            ("/api/v1/runs?colour=red", "invalid_query"),
            ("/api/v1/runs/abc", "invalid_run_id"),
            ("/api/v1/runs/-3", "invalid_run_id"),
            ("/api/v1/runs/99999999999999999999999", "invalid_run_id"),
        ] {
            assert_eq!(
                get(&f.app, uri).await.error(StatusCode::BAD_REQUEST),
                code,
                "{uri}"
            );
        }
        assert_eq!(
            get(&f.app, "/api/v1/runs/424242")
                .await
                .error(StatusCode::NOT_FOUND),
            "run_not_found"
        );
        let run = get(&f.app, &format!("/api/v1/runs/{}", f.run_a)).await.json();
        let jobs = run["job_list"].as_array().unwrap();
        assert_eq!(jobs.len(), 4);
        let package = jobs.iter().find(|j| j["name"] == "package").unwrap();
        assert_eq!(
            (package["cache_hit"].as_bool(), package["state"].as_str()),
            (Some(true), Some("cached"))
        );
        assert_eq!(jobs[0]["seconds"], 2.0);
        assert!(jobs[0]["started_at"].is_null() && jobs[0]["finished_at"].is_string());
    });
}

fn metrics_filter_by_key_fold_step_and_job(b: &Backend) {
    let f = fixture(b);
    block(async {
        let uri = |q: &str| format!("/api/v1/runs/{}/metrics{q}", f.run_a);
        let all = get(&f.app, &uri("")).await.json();
        // The loss curve, st_rmse (4 folds × 8) and the calibrated rows (3 folds × 8).
        assert_eq!(all["total"], 3 + 32 + 24);
        let loss = get(&f.app, &uri("?key=train_loss&limit=2")).await.json();
        assert_eq!(
            (loss["total"].as_i64(), loss["next_offset"].as_i64()),
            (Some(3), Some(2))
        );
        assert_eq!(loss["metrics"][1]["step"], 1);
        assert_eq!(loss["metrics"][0]["labels"]["fold"], "PT1");
        let fold = get(&f.app, &uri("?key=st_rmse&fold=PT2")).await.json();
        assert_eq!(fold["total"], 8);
        assert_eq!(get(&f.app, &uri("?step=2&job=lstm_PT1")).await.json()["total"], 1);
        let injected = get(&f.app, &uri("?key=st_rmse%27%20OR%20%271%27%3D%271"))
            .await
            .json();
        assert_eq!(injected["total"], 0);
        assert_eq!(
            get(&f.app, &uri("?step=two"))
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_query"
        );
        assert_eq!(
            get(&f.app, &uri("?limit=20000"))
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_pagination"
        );
        let missing = get(&f.app, "/api/v1/runs/777/metrics").await;
        assert_eq!(missing.error(StatusCode::NOT_FOUND), "run_not_found");
    });
}

fn the_table_has_the_runners_numbers_in_three_formats(b: &Backend) {
    let f = fixture(b);
    block(async {
        let expected = dyad_runner::st_table(
            st_metrics(2.0)
                .iter()
                .map(|m| (m.key.as_str(), m.value, m.labels.as_str())),
        )
        .unwrap();
        let uri = |q: &str| format!("/api/v1/runs/{}/table{q}", f.run_a);
        let json = get(&f.app, &uri("")).await;
        assert_eq!(json.headers["content-type"], "application/json");
        assert_eq!(json.text(), expected.json());
        let csv = get(&f.app, &uri("?format=csv")).await;
        assert_eq!(
            (csv.headers["content-type"].to_str().unwrap(), csv.text()),
            ("text/csv; charset=utf-8", expected.csv())
        );
        let md = get(&f.app, &uri("?format=md")).await;
        assert_eq!(md.text(), expected.markdown());
        assert!(md.text().contains("| all dyads |"));
        assert_eq!(
            get(&f.app, &uri("?format=xml"))
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_query"
        );
        assert_eq!(
            get(&f.app, "/api/v1/runs/555/table")
                .await
                .error(StatusCode::NOT_FOUND),
            "run_not_found"
        );
    });
}

fn compare_pairs_the_folds_and_tests_them(b: &Backend) {
    let f = fixture(b);
    block(async {
        let c = get(&f.app, &format!("/api/v1/compare?a={}&b={}", f.run_a, f.run_b)).await;
        assert_eq!(c.status, StatusCode::OK, "{}", c.text());
        let c = c.json();
        let folds = c["folds"].as_array().unwrap();
        assert_eq!(folds.len(), 4);
        assert_eq!(folds[0]["fold"], "all");
        let d = folds[1]["position_deg"]["difference"].as_f64().unwrap();
        // Not two implementations: values worked out by hand, to f64 rounding.
        assert!((d - 0.5).abs() < 1e-9, "{d}");
        let w = &c["test"]["position_deg"];
        assert_eq!(w["folds"], 3, "the leave-one-out folds only");
        // Three positive differences: W = 0, exact two-sided p = 2 / 2^3.
        assert_eq!(w["wilcoxon"]["statistic"], 0.0);
        // Not two implementations: the exact p-value and the mean, by hand.
        assert!((w["wilcoxon"]["p_value"].as_f64().unwrap() - 0.25).abs() < 1e-12);
        // Not two implementations: as above.
        assert!((w["mean_difference"].as_f64().unwrap() - 0.5).abs() < 1e-9);
        let same = get(&f.app, &format!("/api/v1/compare?a={0}&b={0}", f.run_a))
            .await
            .json();
        assert!(
            same["test"]["position_deg"]["wilcoxon"].is_null(),
            "no non-zero difference, no test"
        );
        // A run's calibrated rows against its own folds (issue 21): the same Wilcoxon test.
        let cal = get(
            &f.app,
            &format!("/api/v1/compare?a={0}&b={0}&b_rows=calibrated:60:offset", f.run_a),
        )
        .await;
        assert_eq!(cal.status, StatusCode::OK, "{}", cal.text());
        let cal = cal.json();
        assert_eq!(
            (cal["a_rows"].as_str(), cal["b_rows"].as_str()),
            (Some("folds"), Some("calibrated:60:offset"))
        );
        let w = &cal["test"]["position_deg"];
        assert_eq!(w["folds"], 3, "{cal}");
        // Not two implementations: every calibrated fold is 1 deg better, by construction.
        assert!(
            (w["mean_difference"].as_f64().unwrap() + 1.0).abs() < 1e-9,
            "{cal}"
        );
        assert_eq!(cal["only_in_a"], json!(["all"]), "{cal}");
        let bad = get(
            &f.app,
            &format!("/api/v1/compare?a={0}&b={0}&b_rows=calibrated:30:offset", f.run_a),
        )
        .await;
        assert_eq!(bad.status, StatusCode::BAD_REQUEST);
        assert!(
            bad.text().contains("b_rows") && bad.text().contains("calibrated:60:offset"),
            "{}",
            bad.text()
        );
        assert_eq!(
            get(&f.app, "/api/v1/compare?a=1")
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_query"
        );
        assert_eq!(
            get(&f.app, "/api/v1/compare?a=1&b=x")
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_run_id"
        );
        assert_eq!(
            get(&f.app, "/api/v1/compare?a=1&b=99")
                .await
                .error(StatusCode::NOT_FOUND),
            "run_not_found"
        );
    });
}

fn artifacts_are_listed_served_with_their_types_and_never_escape(b: &Backend) {
    let f = fixture(b);
    block(async {
        let list = get(&f.app, &format!("/api/v1/runs/{}/artifacts", f.run_a))
            .await
            .json();
        let plots = list["artifacts"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["kind"] == "forcefield")
            .unwrap();
        assert_eq!(
            get(&f.app, "/api/v1/runs/99/artifacts")
                .await
                .error(StatusCode::NOT_FOUND),
            "run_not_found"
        );
        let files: Vec<&str> = plots["files"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x["path"].as_str().unwrap())
            .collect();
        assert_eq!(
            files,
            ["plots/field.png", "plots/field.svg"],
            "the symlink is not listed"
        );
        assert_eq!(plots["files"][1]["content_type"], "image/svg+xml");
        let png = get(
            &f.app,
            &format!("/api/v1/artifacts/{}/plots/field.png", f.plot_hash),
        )
        .await;
        assert_eq!(
            (png.status, png.headers["content-type"].to_str().unwrap()),
            (StatusCode::OK, "image/png")
        );
        assert_eq!(&png.body[..], [0x89, b'P', b'N', b'G']);
        let svg = get(
            &f.app,
            &format!("/api/v1/artifacts/{}/plots/field.svg", f.plot_hash),
        )
        .await;
        assert_eq!(svg.headers["content-type"], "image/svg+xml");
        assert!(svg.headers["content-security-policy"]
            .to_str()
            .unwrap()
            .contains("default-src 'none'"));
        let escape = get(&f.app, &format!("/api/v1/artifacts/{}/escape.txt", f.plot_hash)).await;
        assert_eq!(escape.error(StatusCode::NOT_FOUND), "file_not_found");
        let dotdot = get(
            &f.app,
            &format!("/api/v1/artifacts/{}/plots/%2E%2E/%2E%2E/secret.txt", f.plot_hash),
        )
        .await;
        assert_eq!(dotdot.error(StatusCode::BAD_REQUEST), "invalid_path");
        assert_eq!(
            get(&f.app, "/api/v1/artifacts/xyz")
                .await
                .error(StatusCode::BAD_REQUEST),
            "invalid_hash"
        );
        let unknown = get(&f.app, &format!("/api/v1/artifacts/{}", "f".repeat(64))).await;
        assert_eq!(unknown.error(StatusCode::NOT_FOUND), "artifact_not_found");
        let tar = get(&f.app, &format!("/api/v1/artifacts/{}", f.bundle_hash)).await;
        assert_eq!(tar.headers["content-type"], "application/x-tar");
        let names: Vec<String> = tar::Archive::new(&tar.body[..])
            .entries()
            .unwrap()
            .map(|e| e.unwrap().path().unwrap().display().to_string())
            .collect();
        let h = &f.bundle_hash;
        assert_eq!(
            names,
            [
                format!("{h}/golden.json"),
                format!("{h}/manifest.json"),
                format!("{h}/model.pt")
            ]
        );
    });
}

fn register_promote_download_and_golden_failures_block_promotion(b: &Backend) {
    let f = fixture(b);
    block(async {
        let write = |method: &'static str, uri: String, body: Value| {
            let app = f.app.clone();
            async move { call(&app, method, &uri, Some(TOKEN), json_body(body)).await }
        };
        let v1 = write(
            "POST",
            "/api/v1/models".into(),
            json!({"name": "st", "run": f.run_a}),
        )
        .await;
        assert_eq!(v1.status, StatusCode::CREATED, "{}", v1.text());
        assert_eq!(
            (
                v1.json()["version"].as_i64(),
                v1.json()["golden"]["passed"].as_bool()
            ),
            (Some(1), Some(true))
        );
        let v2 = write(
            "POST",
            "/api/v1/models".into(),
            json!({"name": "st", "run": f.run_a}),
        )
        .await
        .json();
        assert_eq!(v2["registered_by"], "alice");
        let promote = write(
            "PUT",
            "/api/v1/models/st/aliases/robot".into(),
            json!({"version": 1}),
        )
        .await;
        assert_eq!(promote.status, StatusCode::OK, "{}", promote.text());
        assert_eq!(promote.json()["deployment"]["from_version"], Value::Null);
        let again = write(
            "PUT",
            "/api/v1/models/st/aliases/robot".into(),
            json!({"version": 2}),
        )
        .await
        .json();
        assert_eq!(
            (
                again["deployment"]["from_version"].as_i64(),
                again["deployment"]["to_version"].as_i64()
            ),
            (Some(1), Some(2))
        );

        // Issue 19.11: the package is built by the PUT (the token holder), before any GET.
        let packages = f.dir.path().join("artifacts/packages");
        assert!(
            packages.join(&f.bundle_hash).is_dir(),
            "built when the alias was set"
        );
        let bundle = get(&f.app, "/api/v1/models/st/aliases/robot/bundle").await;
        assert_eq!(
            (
                bundle.status,
                bundle.headers["x-dyad-model-version"].to_str().unwrap()
            ),
            (StatusCode::OK, "2")
        );
        let mut archive = tar::Archive::new(&bundle.body[..]);
        let mut model = Vec::new();
        let mut names = Vec::new();
        for e in archive.entries().unwrap() {
            let mut e = e.unwrap();
            names.push(e.path().unwrap().display().to_string());
            if e.path().unwrap().ends_with("model.pt") {
                std::io::Read::read_to_end(&mut e, &mut model).unwrap();
            }
        }
        assert_eq!(model, b"torchscript");
        // The robot package, not the bare bundle.
        for f in ["st-v2/bundle/model.pt", "st-v2/README.md"] {
            assert!(names.iter().any(|n| n == f), "{f} in {names:?}");
        }

        // A GET only serves what exists: with the package gone it says how to rebuild it, and
        // builds nothing.
        std::fs::remove_dir_all(packages.join(&f.bundle_hash)).unwrap();
        let gone = get(&f.app, "/api/v1/models/st/aliases/robot/bundle").await;
        assert_eq!(gone.error(StatusCode::CONFLICT), "package_missing");
        let how = gone.json()["message"].as_str().unwrap().to_string();
        assert!(
            how.contains("PUT /api/v1/models/st/aliases/robot") && how.contains("\"version\": 2"),
            "{how}"
        );
        assert!(!packages.join(&f.bundle_hash).exists(), "the GET built nothing");
        let rebuilt = write(
            "PUT",
            "/api/v1/models/st/aliases/robot".into(),
            json!({"version": 2}),
        )
        .await;
        assert_eq!(rebuilt.status, StatusCode::OK, "{}", rebuilt.text());
        let again = get(&f.app, "/api/v1/models/st/aliases/robot/bundle").await;
        assert_eq!(again.status, StatusCode::OK, "{}", again.text());

        // The bundle's files change on disk: the golden check fails and promotion is refused.
        let golden = f
            .dir
            .path()
            .join("artifacts/objects")
            .join(&f.bundle_hash)
            .join("golden.json");
        std::fs::write(&golden, r#"{"note": "tampered"}"#).unwrap();
        let refused = write(
            "PUT",
            "/api/v1/models/st/aliases/robot".into(),
            json!({"version": 1}),
        )
        .await;
        assert_eq!(refused.error(StatusCode::CONFLICT), "golden_mismatch");
        assert_eq!(
            get(&f.app, "/api/v1/models/st/aliases/robot").await.json()["version"],
            2,
            "alias unchanged"
        );
        let model_view = get(&f.app, "/api/v1/models/st").await.json();
        assert_eq!(
            model_view["versions"][0]["golden"]["passed"], false,
            "the failed check is recorded"
        );
        assert_eq!(model_view["aliases"]["robot"], 2);
        let log = get(&f.app, "/api/v1/models/st/deployments").await.json();
        let actors: Vec<(&str, i64)> = log["deployments"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| (d["actor"].as_str().unwrap(), d["to_version"].as_i64().unwrap()))
            .collect();
        assert_eq!(actors, [("alice", 1), ("alice", 2), ("alice", 2)]);

        let no_bundle = write("POST", "/api/v1/models".into(), json!({"name": "st", "run": 999})).await;
        assert_eq!(no_bundle.error(StatusCode::NOT_FOUND), "run_not_found");
        let bad_name = write(
            "POST",
            "/api/v1/models".into(),
            json!({"name": "../x", "run": f.run_a}),
        )
        .await;
        assert_eq!(bad_name.error(StatusCode::BAD_REQUEST), "invalid_name");
        let missing_field = write("POST", "/api/v1/models".into(), json!({"name": "st"})).await;
        assert_eq!(missing_field.error(StatusCode::BAD_REQUEST), "invalid_json");
        let no_version = write(
            "PUT",
            "/api/v1/models/st/aliases/robot".into(),
            json!({"version": 9}),
        )
        .await;
        assert_eq!(no_version.error(StatusCode::NOT_FOUND), "version_not_found");
        let no_model = write(
            "PUT",
            "/api/v1/models/zz/aliases/robot".into(),
            json!({"version": 1}),
        )
        .await;
        assert_eq!(no_model.error(StatusCode::NOT_FOUND), "model_not_found");
        assert_eq!(
            get(&f.app, "/api/v1/models/st/aliases/lab/bundle")
                .await
                .error(StatusCode::NOT_FOUND),
            "alias_not_found"
        );
    });
}

/// A change to a bundle's manifest.json, as JSON.
type ManifestEdit = fn(&mut serde_json::Map<String, Value>);

fn registration_reads_the_manifest_and_refuses_a_bad_one_naming_the_field(b: &Backend) {
    let f = fixture(b);
    let path = f
        .dir
        .path()
        .join("artifacts/objects")
        .join(&f.bundle_hash)
        .join(dyad_bundle::MANIFEST_FILE);
    let good = std::fs::read(&path).unwrap();
    let edit = |edit: ManifestEdit| {
        let mut v: Value = serde_json::from_slice(&good).unwrap();
        edit(v.as_object_mut().unwrap());
        std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
    };
    block(async {
        let write = |method: &'static str, uri: &'static str, body: Value| {
            let app = f.app.clone();
            async move { call(&app, method, uri, Some(TOKEN), json_body(body)).await }
        };
        let register = || write("POST", "/api/v1/models", json!({"name": "st", "run": f.run_a}));
        let cases: [(ManifestEdit, &str); 3] = [
            (
                |m| {
                    m.insert("format".into(), json!("dyad synthetic-therapist bundle 2"));
                },
                "field `format` is \"dyad synthetic-therapist bundle 2\"",
            ),
            (
                |m| {
                    m.remove("rate_hz");
                },
                "missing field `rate_hz`",
            ),
            (
                |m| {
                    m["horizon"]["choices_samples"] = json!([0, 26]);
                },
                "field `horizon.choices_samples` is [0, 26]",
            ),
        ];
        for (change, want) in cases {
            edit(change);
            let refused = register().await;
            assert_eq!(refused.error(StatusCode::CONFLICT), "invalid_manifest");
            let message = refused.json()["message"].as_str().unwrap().to_string();
            assert!(
                message.contains(want)
                    && message.contains(&f.bundle_hash)
                    && message.contains("manifest.json"),
                "{message}"
            );
        }
        assert_eq!(
            get(&f.app, "/api/v1/models/st")
                .await
                .error(StatusCode::NOT_FOUND),
            "model_not_found",
            "nothing registered"
        );

        std::fs::write(&path, &good).unwrap();
        let v1 = register().await;
        assert_eq!(v1.status, StatusCode::CREATED, "{}", v1.text());
        let m = &v1.json()["manifest"];
        assert_eq!(m["format"], "dyad synthetic-therapist bundle 1");
        assert_eq!(
            (m["fold"].as_str(), m["rate_hz"].as_f64()),
            (Some("all"), Some(333.0))
        );
        assert_eq!(m["horizon"]["output_index_of_newest_input"], 24);
        assert_eq!(m["horizon"]["choices_samples"].as_array().unwrap().len(), 26);
        assert_eq!(
            (m["window"].as_i64(), m["row_modules"].as_i64()),
            (Some(50), Some(0))
        );
        assert_eq!(v1.json()["manifest_error"], Value::Null);

        // The manifest changes on disk after registration: shown, and promotion is refused.
        edit(|m| {
            m.remove("golden");
        });
        let listed = get(&f.app, "/api/v1/models/st").await.json();
        let version = &listed["versions"][0];
        assert_eq!(version["manifest"], Value::Null);
        assert!(
            version["manifest_error"]
                .as_str()
                .unwrap()
                .contains("missing field `golden`"),
            "{version}"
        );
        let promote = write("PUT", "/api/v1/models/st/aliases/robot", json!({"version": 1})).await;
        assert_eq!(promote.error(StatusCode::CONFLICT), "invalid_manifest");
        assert!(promote.json()["message"]
            .as_str()
            .unwrap()
            .contains("cannot become `robot`"));
    });
}

fn cancel_queued_runs_and_refuse_finished_ones(b: &Backend) {
    let f = fixture(b);
    block(async {
        let id = queue_tiny(&f.app).await;
        let cancel = |id: i64| {
            let app = f.app.clone();
            async move {
                call(
                    &app,
                    "POST",
                    &format!("/api/v1/runs/{id}/cancel"),
                    Some(TOKEN),
                    None,
                )
                .await
            }
        };
        let r = cancel(id).await;
        assert_eq!(
            (r.status, r.json()["state"].as_str()),
            (StatusCode::OK, Some("cancelled"))
        );
        assert_eq!(cancel(id).await.error(StatusCode::CONFLICT), "run_finished");
        assert_eq!(cancel(f.run_a).await.error(StatusCode::CONFLICT), "run_finished");
        assert_eq!(cancel(31337).await.error(StatusCode::NOT_FOUND), "run_not_found");
        assert_eq!(
            get(&f.app, &format!("/api/v1/runs/{id}")).await.json()["state"],
            "cancelled"
        );
    });
}

fn mlflow_reads_experiments_runs_and_history(b: &Backend) {
    let f = fixture(b);
    block(async {
        let post = |path: &'static str, body: Value| {
            let app = f.app.clone();
            async move { call(&app, "POST", path, None, json_body(body)).await }
        };
        let exps = post("/api/2.0/mlflow/experiments/search", json!({"max_results": 10})).await;
        assert_eq!(exps.status, StatusCode::OK, "{}", exps.text());
        let exps = exps.json();
        assert_eq!(exps["experiments"].as_array().unwrap().len(), 1);
        let id = exps["experiments"][0]["experiment_id"]
            .as_str()
            .unwrap()
            .to_string();
        assert_eq!(exps["experiments"][0]["name"], "st");
        let named =
            |filter: &'static str| post("/api/2.0/mlflow/experiments/search", json!({"filter": filter}));
        let hit = named("name = 'st' AND creation_time > 0").await.json();
        assert_eq!(hit["experiments"].as_array().unwrap().len(), 1, "{hit}");
        let miss = named("name LIKE 'quick%'").await.json();
        assert!(miss["experiments"].as_array().unwrap().is_empty(), "{miss}");
        let bad = named("name = st").await;
        assert_eq!(bad.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        let search = |filter: &str| {
            post(
                "/api/2.0/mlflow/runs/search",
                json!({"experiment_ids": [id], "filter": filter, "max_results": 100}),
            )
        };
        let all = search("").await.json();
        assert_eq!(all["runs"].as_array().unwrap().len(), 2);
        // Run a's all-dyads position rMSE is 2.25 deg, run b's 2.75.
        let low = search("metrics.position_rmse_deg < 2.5 AND attributes.status = 'FINISHED'")
            .await
            .json();
        let ids: Vec<&str> = low["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["info"]["run_id"].as_str().unwrap())
            .collect();
        assert_eq!(ids, [f.run_a.to_string()]);
        let keyed = search("metrics.`st_rmse/fold=PT1/joint=1/quantity=position/unit=deg` > 3.0")
            .await
            .json();
        assert_eq!(keyed["runs"].as_array().unwrap().len(), 1, "{keyed}");
        let bad = search("metrics.position_rmse_deg < low").await;
        assert_eq!(bad.error(StatusCode::BAD_REQUEST), "INVALID_PARAMETER_VALUE");
        let page = post(
            "/api/2.0/mlflow/runs/search",
            json!({"experiment_ids": [id], "max_results": 1, "order_by": ["metrics.position_rmse_deg DESC"]}),
        )
        .await
        .json();
        assert_eq!(page["runs"][0]["info"]["run_id"], f.run_b.to_string());
        assert_eq!(page["next_page_token"], "1");

        let run = get(&f.app, &format!("/api/2.0/mlflow/runs/get?run_id={}", f.run_a))
            .await
            .json();
        let metrics = run["run"]["data"]["metrics"].as_array().unwrap();
        let loss = metrics
            .iter()
            .find(|m| m["key"] == "train_loss/fold=PT1")
            .unwrap();
        assert_eq!(
            (loss["value"].as_f64(), loss["step"].as_i64()),
            (Some(1.0 / 3.0), Some(2)),
            "the latest step"
        );
        assert_eq!(run["run"]["info"]["status"], "FINISHED");
        let missing = get(&f.app, "/api/2.0/mlflow/runs/get?run_id=999").await;
        assert_eq!(missing.error(StatusCode::NOT_FOUND), "RESOURCE_DOES_NOT_EXIST");
        let history = get(
            &f.app,
            &format!(
                "/api/2.0/mlflow/metrics/get-history?run_id={}&metric_key=train_loss%2Ffold%3DPT1",
                f.run_a
            ),
        )
        .await
        .json();
        let steps: Vec<i64> = history["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["step"].as_i64().unwrap())
            .collect();
        assert_eq!(steps, [0, 1, 2]);
    });
}

/// Issue 19.12: runs/search is SQL now (filters, order, page); every request here gets the
/// same page, token and JSON as the search that read every run and filtered in memory.
fn mlflow_search_in_sql_answers_as_the_search_in_memory(b: &Backend) {
    let f = fixture(b);
    let store = &f.state.store;
    let e = store.experiment("st", "name = \"st\" # c", "c").unwrap();
    let other = store.experiment("other", "name = \"other\"", "o").unwrap();
    let by = |who: &str| Provenance {
        git_commit: "def".into(),
        host: "test".into(),
        details: format!(r#"{{"submitted_by": "{who}"}}"#),
        params: vec![],
    };
    for (i, (state, who, epochs)) in [
        ("succeeded", "bob", Some("5")),
        ("failed", "carol", Some("20")),
        ("running", "bob", None),
        ("queued", "", Some("5")),
        ("succeeded", "dave", Some("\"x\"")),
        ("cancelled", "bob", Some("7")),
    ]
    .into_iter()
    .enumerate()
    {
        let run = if state == "queued" {
            store.queue_run(e, &by(who)).unwrap()
        } else {
            store.create_run(e, &by(who)).unwrap()
        };
        let mut params = vec![("device".to_string(), "\"cpu\"".to_string())];
        if let Some(n) = epochs {
            params.push(("epochs".into(), n.into()));
        }
        let job = store
            .job(run, "lstm_PT1", "lstm", &format!("key{i}"), &params)
            .unwrap();
        store
            .metrics_seen(run, job, &st_metrics(1.0 + i as f64 * 0.3))
            .unwrap();
        if !["running", "queued"].contains(&state) {
            store.finish_run(run, state).unwrap();
        }
    }
    let keys = ["lstm.epochs".to_string()];
    let sweep = dyad_store::NewSweep {
        name: "st",
        content: "name = \"st\"",
        mode: "grid",
        keys: &keys,
    };
    store
        .queue_sweep(&sweep, &[(e, by("erin")), (e, by("erin"))])
        .unwrap();
    let elsewhere = store.create_run(other, &by("bob")).unwrap();
    store.finish_run(elsewhere, "succeeded").unwrap();
    let id = store.experiment_names().unwrap()[0].id.to_string();
    // A page in SQL reads only its own runs: one run's metric rows here, not the experiment's.
    let bytes = Bytes::from(
        json!({"experiment_ids": [id], "filter": "attributes.status = 'FINISHED'", "max_results": 1})
            .to_string(),
    );
    let q = crate::mlflow::parse_search(&axum::http::Method::POST, "", &bytes).unwrap();
    let (page, token) = crate::mlflow::search(&f.state, &q, false).unwrap();
    assert_eq!((page.len(), token.as_deref()), (1, Some("1")));
    assert_eq!(f.state.run_views.len(), 1, "only the page's run was read");
    let filters = [
        "",
        "attributes.status = 'FINISHED'",
        "attributes.status != 'FINISHED'",
        "attributes.status IN ('RUNNING', 'SCHEDULED')",
        "attributes.status NOT IN ('FAILED', 'KILLED')",
        "attributes.run_name LIKE 'st-%'",
        "attributes.run_name ILIKE 'ST-_'",
        "attributes.run_name LIKE 'st-1_'",
        "attributes.user_id = 'bob'",
        "attributes.user_id = ''",
        "attributes.run_id IN ('1', '3', '5')",
        "attributes.start_time > 0 AND attributes.start_time < 99999999999999",
        "attributes.end_time > 0",
        "attributes.end_time <= 0",
        "tags.mlflow.user = 'bob' AND attributes.status = 'FINISHED'",
        "tags.`dyad.state` != 'failed'",
        "tags.`mlflow.source.git.commit` = 'def'",
        "tags.nope = 'x'",
        "tags.nope != 'x'",
        "tags.`dyad.sweep` = '1'",
        "tags.`dyad.sweep` != '1'",
        "tags.`dyad.sweep` LIKE '%'",
        "params.`lstm_PT1.epochs` = '5'",
        "params.`lstm_PT1.epochs` != '5'",
        "params.`lstm_PT1.epochs` LIKE '%0'",
        "params.lstm_PT1.device = 'cpu'",
        "params.`lstm_PT1.epochs` = 'x'",
        "metrics.position_rmse_deg < 2.0",
        "metrics.`st_rmse/fold=PT1/joint=1/quantity=position/unit=deg` > 1.5 AND attributes.status != 'RUNNING'",
        "metrics.position_rmse_deg >= 1.0 AND metrics.velocity_rmse_deg_s != 0 AND params.`lstm_PT1.epochs` != '7'",
        "metrics.nope < 1",
    ];
    let orders: [&[&str]; 11] = [
        &[],
        &["attributes.start_time DESC"],
        &["attributes.end_time"],
        &["end_time DESC"],
        &["params.`lstm_PT1.epochs` DESC"],
        &["params.lstm_PT1.epochs", "attributes.run_name DESC"],
        &["tags.mlflow.user ASC", "attributes.status DESC"],
        &["tags.nope", "attributes.status"],
        &["metrics.position_rmse_deg ASC"],
        &["metrics.velocity_rmse_deg_s DESC", "attributes.run_name"],
        &["metrics.nope DESC", "metrics.position_rmse_deg"],
    ];
    let pages = [
        (1000, None),
        (1, Some("0")),
        (2, Some("1")),
        (3, Some("3")),
        (5, Some("40")),
    ];
    let mut compared = 0;
    for filter in filters {
        for order in orders {
            for (max, token) in pages {
                let mut body = json!({"experiment_ids": [id, "999"], "filter": filter, "order_by": order, "max_results": max});
                if let Some(t) = token {
                    body["page_token"] = json!(t);
                }
                let bytes = Bytes::from(body.to_string());
                let q = crate::mlflow::parse_search(&axum::http::Method::POST, "", &bytes).unwrap();
                let answer = |in_memory| {
                    let (runs, token) = crate::mlflow::search(&f.state, &q, in_memory).unwrap();
                    let runs: Vec<(i64, String)> = runs
                        .iter()
                        .map(|r| {
                            let (id, json) = r.id_and_json();
                            (id, json.to_string())
                        })
                        .collect();
                    (runs, token)
                };
                let (sql, memory) = (answer(false), answer(true));
                let ids = |a: &(Vec<(i64, String)>, Option<String>)| {
                    (a.0.iter().map(|r| r.0).collect::<Vec<_>>(), a.1.clone())
                };
                assert_eq!(ids(&sql), ids(&memory), "{body}");
                assert_eq!(sql, memory, "{body}");
                compared += 1;
            }
        }
    }
    assert_eq!(compared, filters.len() * orders.len() * pages.len());
    // The views of finished runs were kept; the running and queued ones are read each time.
    assert_eq!(f.state.run_views.len(), 2 + 4);
    // Through the router: the SQL page, its token, and the same run JSON as runs/get.
    block(async {
        let page = call(
            &f.app,
            "POST",
            "/api/2.0/mlflow/runs/search",
            None,
            json_body(
                json!({"experiment_ids": [id], "filter": "tags.mlflow.user = 'bob'", "max_results": 2}),
            ),
        )
        .await;
        assert_eq!(page.status, StatusCode::OK, "{}", page.text());
        assert_eq!(page.headers["content-type"], "application/json");
        let v = page.json();
        assert_eq!(v["runs"].as_array().unwrap().len(), 2, "{v}");
        assert_eq!(v["next_page_token"], "2");
        let first = v["runs"][0]["info"]["run_id"].as_str().unwrap().to_string();
        let one = get(&f.app, &format!("/api/2.0/mlflow/runs/get?run_id={first}"))
            .await
            .json();
        assert_eq!(one["run"], v["runs"][0]);
    });
}

fn tables_of_finished_runs_are_cached_and_running_ones_read_fresh(b: &Backend) {
    let f = fixture(b);
    let store = &f.state.store;
    let e = store.experiment("st", "running", "r").unwrap();
    let run = store.create_run(e, &provenance()).unwrap();
    let job = store.job(run, "evaluate", "evaluate", "kr", &[]).unwrap();
    store.metrics_seen(run, job, &st_metrics(1.0)).unwrap();
    let all_position = |app: &Router| {
        let app = app.clone();
        let mut out = 0.0;
        block(async {
            let t = get(&app, &format!("/api/v1/runs/{run}/table")).await.json();
            out = t["rows"][0]["position_mean"].as_f64().unwrap();
        });
        out
    };
    let first = all_position(&f.app);
    // A late fold result of the running run shows at once.
    let late = MetricRow {
        key: "st_rmse".into(),
        value: 41.0,
        step: None,
        labels: r#"{"fold":"all","joint":"1","quantity":"position","unit":"deg"}"#.into(),
    };
    // (From another job: a row of the same job, key and labels is the same metric, kept once.)
    let rerun = store.job(run, "evaluate_again", "evaluate", "kr2", &[]).unwrap();
    store.metrics_seen(run, rerun, &[late]).unwrap();
    let second = all_position(&f.app);
    assert!(second > first + 9.0, "{first} -> {second}");
    store.finish_run(run, "succeeded").unwrap();
    assert_eq!(all_position(&f.app), second);
    assert!(
        f.state.table_cache.get(run).is_some(),
        "the finished run's table is kept"
    );
    assert!(
        f.state.table_cache.get(f.run_a).is_none(),
        "only tables that were read"
    );
}

/// Issue 26.3: a route that does not exist is a 404 with or without a token; the bearer
/// scheme is case-insensitive; a body that is not JSON or TOML is a 415, not parsed as TOML.
fn status_codes_say_what_a_client_got_wrong(b: &Backend) {
    let f = fixture(b);
    block(async {
        for token in [None, Some(TOKEN)] {
            let r = call(
                &f.app,
                "POST",
                "/api/v1/no-such-route",
                token,
                json_body(json!({})),
            )
            .await;
            assert_eq!(
                r.error(StatusCode::NOT_FOUND),
                "route_not_found",
                "token {token:?}"
            );
        }
        for scheme in ["bearer", "BEARER", "Bearer"] {
            let req = Request::builder()
                .method("POST")
                .uri("/api/v1/runs")
                .header("authorization", format!("{scheme} {TOKEN}"))
                .header("content-type", "application/json")
                .body(Body::from(json!({"experiment": "tiny"}).to_string()))
                .unwrap();
            let res = f.app.clone().oneshot(req).await.unwrap();
            assert_eq!(res.status(), StatusCode::CREATED, "scheme {scheme}");
        }
        let text = Some(("text/plain", b"name = \"tiny\"".to_vec()));
        let r = call(&f.app, "POST", "/api/v1/runs", Some(TOKEN), text).await;
        assert_eq!(
            r.error(StatusCode::UNSUPPORTED_MEDIA_TYPE),
            "unsupported_media_type"
        );

        // A robot package the server cannot build is its failure: a 500 with the reason.
        let bundle = f.dir.path().join("artifacts/objects").join(&f.bundle_hash);
        std::fs::write(bundle.join("no-node-binary"), "").unwrap();
        let body = json_body(json!({"name": "st", "run": f.run_a}));
        let v = call(&f.app, "POST", "/api/v1/models", Some(TOKEN), body).await;
        assert_eq!(v.status, StatusCode::CREATED, "{}", v.text());
        let body = json_body(json!({"version": 1}));
        let promote = call(
            &f.app,
            "PUT",
            "/api/v1/models/st/aliases/robot",
            Some(TOKEN),
            body,
        )
        .await;
        assert_eq!(promote.error(StatusCode::INTERNAL_SERVER_ERROR), "package_failed");
        assert!(promote.text().contains("dyad-node"), "{}", promote.text());
    });
}

/// Issue 26.4: an answer without a number says why: a compare with nothing to test, a table
/// that a cancelled run will never have, a filter naming what the server does not have.
fn empty_answers_say_why(b: &Backend) {
    let f = fixture(b);
    block(async {
        let same = get(&f.app, &format!("/api/v1/compare?a={0}&b={0}", f.run_a)).await;
        assert_eq!(same.status, StatusCode::OK, "{}", same.text());
        let test = &same.json()["test"]["position_deg"];
        assert!(test["wilcoxon"].is_null(), "{test}");
        assert!(
            test["why_no_test"]
                .as_str()
                .unwrap()
                .contains("every difference is zero"),
            "{test}"
        );

        let id = queue_tiny(&f.app).await;
        let cancel = call(
            &f.app,
            "POST",
            &format!("/api/v1/runs/{id}/cancel"),
            Some(TOKEN),
            None,
        )
        .await;
        assert_eq!(cancel.status, StatusCode::OK, "{}", cancel.text());
        let table = get(&f.app, &format!("/api/v1/runs/{id}/table")).await;
        assert_eq!(table.error(StatusCode::NOT_FOUND), "no_table");
        let said = table.json()["message"].as_str().unwrap().to_string();
        assert!(said.contains("cancelled") && said.contains("never"), "{said}");
        let with = get(&f.app, &format!("/api/v1/compare?a={}&b={id}", f.run_a)).await;
        assert!(
            with.json()["message"].as_str().unwrap().contains("cancelled"),
            "{}",
            with.text()
        );

        let nosuch = get(&f.app, "/api/v1/runs?experiment=nosuch").await;
        assert_eq!(nosuch.error(StatusCode::BAD_REQUEST), "invalid_query");
        let said = nosuch.json()["message"].as_str().unwrap().to_string();
        assert!(said.contains("nosuch") && said.contains("st"), "{said}");
        // A known experiment with no run in that state is an empty page, not an error.
        let none = get(&f.app, "/api/v1/runs?experiment=st&state=running").await;
        assert_eq!(none.status, StatusCode::OK, "{}", none.text());

        let fold = get(&f.app, &format!("/api/v1/runs/{}/metrics?fold=PT99", f.run_a)).await;
        assert_eq!(fold.error(StatusCode::BAD_REQUEST), "invalid_query");
        assert!(
            fold.json()["message"].as_str().unwrap().contains("PT1"),
            "{}",
            fold.text()
        );
        let job = get(&f.app, &format!("/api/v1/runs/{}/metrics?job=lstm_PT99", f.run_a)).await;
        assert_eq!(job.error(StatusCode::BAD_REQUEST), "invalid_query");
        assert!(
            job.json()["message"].as_str().unwrap().contains("lstm_PT1"),
            "{}",
            job.text()
        );
        let known = get(
            &f.app,
            &format!("/api/v1/runs/{}/metrics?fold=PT1&key=nokey", f.run_a),
        )
        .await;
        assert_eq!(known.status, StatusCode::OK, "{}", known.text());
    });
}

/// Issue 26.2: one wording for what was sent wrong, with no Rust type names: JSON bodies of
/// every route start `the JSON body: `, query strings `the query: `, MLflow filters quote the
/// value as it was written.
fn messages_say_what_was_sent_in_words(b: &Backend) {
    let f = fixture(b);
    let internal = ["i64", "u64", "usize", "f64", "Number(", "Text(", "Failed to"];
    let plain = |m: &str| !internal.iter().any(|w| m.contains(w));
    block(async {
        for (method, uri, body) in [
            ("POST", "/api/v1/runs", r#"{"experiment": 5}"#),
            ("POST", "/api/v1/runs", r#"{"experiment": "tiny""#),
            ("POST", "/api/v1/models", r#"{"name": "st", "run": "one"}"#),
            ("PUT", "/api/v1/models/st/aliases/robot", r#"{"version": "1"}"#),
        ] {
            let r = call(
                &f.app,
                method,
                uri,
                Some(TOKEN),
                Some(("application/json", body.as_bytes().to_vec())),
            )
            .await;
            let m = r.json()["message"].as_str().unwrap_or_default().to_string();
            assert!(
                m.starts_with("the JSON body: ") && plain(&m),
                "{method} {uri} {body}: {m}"
            );
        }
        let q = get(&f.app, "/api/v1/runs?limit=abc").await;
        let m = q.json()["message"].as_str().unwrap().to_string();
        assert!(m.starts_with("the query: ") && plain(&m), "{m}");
        let search = json!({"experiment_ids": ["1"], "filter": "params.lr = 5.0"});
        let r = call(
            &f.app,
            "POST",
            "/api/2.0/mlflow/runs/search",
            None,
            json_body(search),
        )
        .await;
        let m = r.json()["message"].as_str().unwrap().to_string();
        assert!(m.contains("lr = 5:") && plain(&m), "{m}");
    });
}

mod campaign;
use campaign::mutated_json_bodies_never_get_a_500_and_refusals_say_where;
mod openapi_check;
use openapi_check::every_answer_has_its_documented_shape_and_bounds_are_the_handlers;
mod sweeps;
use sweeps::a_sweep_is_queued_ranked_and_cancelled_whole;
mod parity;
use parity::{
    mlflow_clients_read_params_times_artifacts_and_the_registry, mlflow_details_clients_rely_on,
    runs_are_tagged_noted_deleted_and_restored_with_the_token,
    runs_say_where_they_came_from_and_artifacts_name_their_jobs,
};

/// The `#[test]`s: each test above once per backend under test.
macro_rules! on_every_backend {
    ($($name:ident),* $(,)?) => {
        mod on_every_backend {
            $(
                #[test]
                fn $name() {
                    for b in dyad_store::testing::backends() {
                        eprintln!("backend: {}", b.name());
                        super::$name(&b);
                    }
                }
            )*
        }
    };
}

on_every_backend!(
    every_documented_route_is_routed,
    writes_need_the_token_and_no_token_means_no_writes,
    queueing_validates_first_and_records_who,
    runs_list_filters_and_paginates_and_bad_parameters_are_400,
    metrics_filter_by_key_fold_step_and_job,
    the_table_has_the_runners_numbers_in_three_formats,
    compare_pairs_the_folds_and_tests_them,
    artifacts_are_listed_served_with_their_types_and_never_escape,
    register_promote_download_and_golden_failures_block_promotion,
    registration_reads_the_manifest_and_refuses_a_bad_one_naming_the_field,
    cancel_queued_runs_and_refuse_finished_ones,
    mlflow_reads_experiments_runs_and_history,
    mlflow_search_in_sql_answers_as_the_search_in_memory,
    tables_of_finished_runs_are_cached_and_running_ones_read_fresh,
    mutated_json_bodies_never_get_a_500_and_refusals_say_where,
    status_codes_say_what_a_client_got_wrong,
    empty_answers_say_why,
    messages_say_what_was_sent_in_words,
    mlflow_clients_read_params_times_artifacts_and_the_registry,
    mlflow_details_clients_rely_on,
    runs_say_where_they_came_from_and_artifacts_name_their_jobs,
    runs_are_tagged_noted_deleted_and_restored_with_the_token,
    every_answer_has_its_documented_shape_and_bounds_are_the_handlers,
    a_sweep_is_queued_ranked_and_cancelled_whole,
);
