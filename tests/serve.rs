//! `dyad serve`: the real server on port 0 against a fresh SQLite file, driven over HTTP —
//! queue an experiment, its run completes in the server's own worker, the rMSE table, register
//! the bundle, promote it, download it; the real MLflow client reading it; bad requests;
//! cancelling.

mod common;

use common::http::request;
use common::server::{serve, Server, TOKEN};
use common::webdriver::{available, shots, Browser};
use common::*;
use serde_json::{json, Value};
use std::path::Path;
use std::time::{Duration, Instant};

fn experiments(dir: &Path) {
    std::fs::create_dir_all(dir.join("experiments")).unwrap();
    // The demo's own experiment, as `./scripts/demo` runs it (issue 20.1: the demo ships).
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml"),
        dir.join("experiments/quick.toml"),
    )
    .unwrap();
    std::fs::write(
        dir.join("experiments/slow.toml"),
        "name = \"slow\"\n[dataset.simulate]\ndyads = 8\nsessions = 3\nminutes = 10.0\n[ingest]\n[sync]\n",
    )
    .unwrap();
}

#[test]
fn queue_run_table_register_promote_and_download_over_http() {
    let tmp = tempfile::tempdir().unwrap();
    experiments(tmp.path());
    let server = serve(tmp.path(), Some(TOKEN), &["--workers", "1"]);
    let health = server.get("/healthz");
    assert_eq!((health.status, health.json()["runs"].as_i64()), (200, Some(0)));

    let queued = server.write("POST", "/api/v1/runs", &json!({"experiment": "quick"}));
    assert_eq!(queued.status, 201, "{}", queued.text());
    let run = queued.json()["id"].as_i64().unwrap();
    let done = server.wait_for(run, Duration::from_secs(1500));
    assert_eq!(done["state"], "succeeded", "{done}");
    let jobs = done["job_list"].as_array().unwrap();
    assert!(
        jobs.iter()
            .any(|j| j["name"] == "lstm_PT3" && j["state"] == "succeeded"),
        "{done}"
    );
    assert_eq!(done["provenance"]["submitted_by"], "DYAD_API_TOKEN");

    // The table: byte for byte what `dyad table` prints, in JSON and CSV.
    let db = tmp.path().join("db.sqlite");
    let cli = |format: &str| {
        stdout(&dyad(&[
            "table",
            &run.to_string(),
            "--format",
            format,
            "--db",
            db.to_str().unwrap(),
        ]))
    };
    let table = server.get(&format!("/api/v1/runs/{run}/table"));
    assert_eq!(table.status, 200, "{}", table.text());
    assert_eq!(table.text().trim_end(), cli("json").trim_end());
    assert_eq!(
        server.get(&format!("/api/v1/runs/{run}/table?format=csv")).text(),
        cli("csv")
    );
    let md = server.get(&format!("/api/v1/runs/{run}/table?format=md")).text();
    assert!(
        md.contains("| all dyads |") && md.contains("| across leave-one-out folds |"),
        "{md}"
    );
    // The per-patient rows (issue 21): novel patients per span and method, known patients.
    for want in [
        "| 0 s | none |",
        "| 30 s | offset |",
        "| 30 s | affine |",
        "| 30 s | heads |",
        "Known patients",
        "| offset |",
    ] {
        assert!(md.contains(want), "{want:?} not in {md}");
    }
    // The closed-loop trials (issue 22): every controller for every patient, as the CLI prints.
    let closed = server.get(&format!("/api/v1/runs/{run}/closed-loop?format=md"));
    assert_eq!(closed.status, 200, "{}", closed.text());
    let closed = closed.text();
    for patient in (1..=8).map(|k| format!("PT{k}")).chain(["mean".into()]) {
        for controller in ["human", "oracle", "st_known", "st_novel", "transparent"] {
            let row = format!("| {patient} | {controller} |");
            assert!(closed.contains(&row), "{row:?} not in {closed}");
        }
    }
    assert!(!closed.contains("**no**"), "a trial left its bounds: {closed}");
    let cli_closed = stdout(&dyad(&[
        "table",
        &run.to_string(),
        "--closed-loop",
        "--db",
        db.to_str().unwrap(),
    ]));
    assert_eq!(cli_closed, closed);
    let rmse = server
        .get(&format!("/api/v1/runs/{run}/metrics?key=st_rmse&fold=all"))
        .json();
    assert_eq!(rmse["total"], 8, "4 joints x position, velocity: {rmse}");

    // The real MLflow client (mlflow-skinny) lists the experiment, finds the run by metric and
    // parameter, and reads its loss history.
    let url = format!("http://{}", server.addr);
    let id = run.to_string();
    let mlflow = python_check(
        "mlflow_client.py",
        &[
            Path::new(&url),
            Path::new(&id),
            Path::new("quick"),
            Path::new("5"),
        ],
    );
    assert!(mlflow.starts_with("ok"), "{mlflow}");

    // Artifacts: the bundle's files are listed and served.
    let listing = server.get(&format!("/api/v1/runs/{run}/artifacts")).json();
    let package = listing["artifacts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["kind"] == "package")
        .unwrap_or_else(|| panic!("{listing}"))
        .clone();
    let golden_url = package["files"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["path"] == "golden.json")
        .unwrap()["url"]
        .as_str()
        .unwrap()
        .to_string();
    let golden = server.get(&golden_url);
    assert_eq!(
        (golden.status, golden.header("content-type")),
        (200, Some("application/json"))
    );
    let bundle_dir = tmp
        .path()
        .join("artifacts/objects")
        .join(package["hash"].as_str().unwrap());
    assert_eq!(
        golden.body,
        std::fs::read(bundle_dir.join("golden.json")).unwrap()
    );

    // Register, promote, download: the robot gets the very model.pt the run made.
    let v = server.write("POST", "/api/v1/models", &json!({"name": "st", "run": run}));
    assert_eq!(v.status, 201, "{}", v.text());
    let v = v.json();
    assert_eq!(
        (v["version"].as_i64(), v["golden"]["passed"].as_bool()),
        (Some(1), Some(true)),
        "{v}"
    );
    assert!(
        v["golden"]["max_abs_diff"].as_f64().unwrap() < f64::from(dyad_tolerance::LSTM_OUTPUT),
        "{v}"
    );
    let promoted = server.write("PUT", "/api/v1/models/st/aliases/robot", &json!({"version": 1}));
    assert_eq!(promoted.status, 200, "{}", promoted.text());
    let bundle = server.get("/api/v1/models/st/aliases/robot/bundle");
    assert_eq!(
        (bundle.status, bundle.header("content-type")),
        (200, Some("application/x-tar"))
    );
    let mut names = Vec::new();
    let mut model = Vec::new();
    for entry in tar::Archive::new(bundle.body.as_slice()).entries().unwrap() {
        let mut entry = entry.unwrap();
        let name = entry.path().unwrap().display().to_string();
        if name == "st-v1/bundle/model.pt" {
            std::io::Read::read_to_end(&mut entry, &mut model).unwrap();
        }
        names.push(name);
    }
    // The robot package: the bundle, the lean node binary, its parameters, launcher, README.
    for f in [
        "st-v1/bundle/model.pt",
        "st-v1/bundle/golden.json",
        "st-v1/bundle/manifest.json",
        "st-v1/bundle/lstm.safetensors",
        "st-v1/bundle/rows/row_25.pt",
        "st-v1/bin/dyad-node",
        "st-v1/dyad-node.toml",
        "st-v1/run-dyad-node.sh",
        "st-v1/README.md",
    ] {
        assert!(names.iter().any(|n| n == f), "{f} in {names:?}");
    }
    assert_eq!(model, std::fs::read(bundle_dir.join("model.pt")).unwrap());
    robot_package_checks_itself(&bundle.body);
    the_node_reproduces_the_offline_calibration(&tmp.path().join("artifacts/objects"), &bundle_dir);
    let log = server.get("/api/v1/models/st/deployments").json();
    assert_eq!(log["deployments"].as_array().unwrap().len(), 1, "{log}");
    assert_eq!(log["deployments"][0]["actor"], "DYAD_API_TOKEN");

    // A second version whose golden outputs no longer reproduce cannot be promoted.
    let v2 = server
        .write("POST", "/api/v1/models", &json!({"name": "st", "run": run}))
        .json();
    assert_eq!(v2["version"], 2);
    let path = bundle_dir.join("golden.json");
    let original_golden = std::fs::read(&path).unwrap();
    let mut g: Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let first = &mut g["models"]["model.pt"]["output"][0][0][0];
    *first = json!(first.as_f64().unwrap() + 1.0);
    std::fs::write(&path, g.to_string()).unwrap();
    let refused = server.write("PUT", "/api/v1/models/st/aliases/robot", &json!({"version": 2}));
    assert_eq!(
        refused.error(),
        (409, "golden_mismatch".to_string()),
        "{}",
        refused.text()
    );
    assert_eq!(server.get("/api/v1/models/st/aliases/robot").json()["version"], 1);

    // The golden file put back, version 2 may become `robot`: now from the dashboard.
    std::fs::write(&path, original_golden).unwrap();
    the_dashboard_shows_the_run_and_moves_the_alias(&server, run);
}

/// The dashboard (issue 24) in Debian's headless Chromium over this real run: its plots load
/// with a size, its loss curves are drawn; on the model's page a move of `robot` without the
/// token is refused with the API's message in sight, and with the token typed it moves the
/// alias and the deployments log shows who moved it from which version. Skipped without
/// Chromium (`DYAD_REQUIRE_CHROMIUM=1` makes that a failure).
fn the_dashboard_shows_the_run_and_moves_the_alias(server: &Server, run: i64) {
    if !available() {
        return;
    }
    let url = format!("http://{}", server.addr);
    let b = Browser::start(1280, 800);
    b.open(&format!("{url}/runs/{run}"));
    b.wait_until(
        "return Array.from(document.images).every(i => i.complete)",
        Duration::from_secs(30),
    );
    let plots = b.eval(
        "return Array.from(document.querySelectorAll('figure.plot img')).map(i => \
         [i.getAttribute('src').split('/').pop(), i.naturalWidth, i.naturalHeight])",
        json!([]),
    );
    // Every plot on the page loaded with a size; the force fields and latents among them.
    for p in plots.as_array().unwrap() {
        assert!(
            p[1].as_i64().unwrap() > 0 && p[2].as_i64().unwrap() > 0,
            "{p} did not load"
        );
    }
    for plot in ["force_fields", "latents_hip", "latents_knee"] {
        assert!(
            plots
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p[0].as_str().unwrap().starts_with(&format!("{plot}."))),
            "no {plot} in {plots}"
        );
    }
    // The per-patient calibration rows, as the API's table has them.
    let t = server.get(&format!("/api/v1/runs/{run}/table")).json();
    let shown = b.eval(
        "return Array.from(document.querySelectorAll('.calibrated tbody tr[data-span]')).map(tr => \
         [tr.dataset.span, tr.dataset.method, tr.cells[2].textContent.trim()])",
        json!([]),
    );
    let want: Vec<Value> = t["calibrated"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let p = &c["loo_position"];
            let cell = format!(
                "{:.2} ± {:.2}",
                p["mean"].as_f64().unwrap(),
                p["std"].as_f64().unwrap()
            );
            json!([c["seconds"], c["method"], cell])
        })
        .collect();
    assert!(!want.is_empty(), "the quick experiment calibrates: {t}");
    assert_eq!(shown, json!(want));
    // A loss chart for each fold that recorded a training loss (all dyads, with identity, PT1..).
    let losses = server
        .get(&format!(
            "/api/v1/runs/{run}/metrics?key=st_train_loss&limit=1000"
        ))
        .json();
    let folds: std::collections::BTreeSet<&str> = losses["metrics"]
        .as_array()
        .unwrap_or_else(|| panic!("{losses}"))
        .iter()
        .map(|m| m["labels"]["fold"].as_str().unwrap())
        .collect();
    assert!(folds.len() >= 9, "{folds:?}");
    let charts = b.eval("return document.querySelectorAll('svg.chart').length", json!([]));
    assert_eq!(charts, json!(folds.len()), "a loss chart for each of {folds:?}");
    b.eval(
        "document.getElementById('plots').scrollIntoView(); return true",
        json!([]),
    );
    b.screenshot(&shots().join("run-plots.png"));

    b.open(&format!("{url}/models/st"));
    let robot = || {
        b.eval(
            "const a = document.querySelector('li[data-alias=\"robot\"]'); return a && a.dataset.version",
            json!([]),
        )
    };
    assert_eq!(robot(), json!("1"));
    let choose_v2 = "document.getElementById('promote-version').value = '2'; \
                     document.getElementById('promote').requestSubmit(); return true";
    b.eval(choose_v2, json!([]));
    let refused = b.form_error("promote");
    assert!(refused.contains("Authorization: Bearer"), "{refused}");
    assert_eq!(server.get("/api/v1/models/st/aliases/robot").json()["version"], 1);
    b.screenshot(&shots().join("models-refused.png"));

    b.use_token(TOKEN);
    b.eval(choose_v2, json!([]));
    b.wait_until(
        "const a = document.querySelector('li[data-alias=\"robot\"]'); return !!a && a.dataset.version === '2'",
        Duration::from_secs(60),
    );
    let log = server.get("/api/v1/models/st/deployments").json();
    let last = log["deployments"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(
        (last["from_version"].as_i64(), last["to_version"].as_i64()),
        (Some(1), Some(2)),
        "{log}"
    );
    let shown = b.eval(
        "const r = document.querySelector('.deployments tbody tr'); return [r.dataset.deployment, \
         ...Array.from(r.cells).slice(1).map(c => c.textContent.trim())]",
        json!([]),
    );
    assert_eq!(
        shown,
        json!([last["id"].to_string(), "robot", "1", "2", "DYAD_API_TOKEN"])
    );
    b.screenshot(&shots().join("models.png"));
    b.open(&format!("{url}/models"));
    b.screenshot(&shots().join("models-list.png"));
}

/// The downloaded tarball, untarred into an empty folder, checks itself with its own start
/// script and nothing but what it holds plus libtorch (issue 20.1): the bundle loads, its golden
/// vectors and the native kernel verify, it prints what it would publish; a DYAD_LIBTORCH
/// without libtorch is refused naming the variable.
fn robot_package_checks_itself(tarball: &[u8]) {
    let robot = tempfile::tempdir().unwrap();
    tar::Archive::new(tarball).unpack(robot.path()).unwrap();
    let script = robot.path().join("st-v1/run-dyad-node.sh");
    let libtorch = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/libtorch");
    let check_with = |libtorch: &Path, args: &[&str]| {
        std::process::Command::new(&script)
            .arg("--check")
            .args(args)
            .env_clear()
            .env("PATH", "/usr/bin:/bin")
            .env("DYAD_LIBTORCH", libtorch)
            .current_dir(robot.path())
            .output()
            .unwrap()
    };
    let check = |libtorch: &Path| check_with(libtorch, &[]);
    let ok = check(&libtorch);
    let text = format!("{}{}", stdout(&ok), stderr(&ok));
    assert!(ok.status.success(), "the package's --check failed:\n{text}");
    for want in [
        "golden",
        "the native kernel",
        "reproduces",
        "/synthetic_therapist/joint_states",
        "ok",
    ] {
        assert!(
            text.contains(want),
            "{want:?} not in the package's --check:\n{text}"
        );
    }
    let missing = check(Path::new("/nonexistent/torch"));
    assert_eq!(missing.status.code(), Some(2), "{}", stderr(&missing));
    assert!(stderr(&missing).contains("DYAD_LIBTORCH=/nonexistent/torch has no lib/libtorch_cpu.so"));

    // Issue 21: the bundle carries one calibration per known patient; the node loads the one
    // its `patient` names and refuses an id it does not hold.
    assert!(
        text.contains(
            "8 patient calibrations (PT1, PT2, PT3, PT4, PT5, PT6, PT7, PT8) reproduce their golden vectors"
        ),
        "{text}"
    );
    let pt2 = check_with(&libtorch, &["--patient", "PT2"]);
    assert!(pt2.status.success(), "{}", stderr(&pt2));
    assert!(stderr(&pt2).contains("patient PT2"), "{}", stderr(&pt2));
    let unknown = check_with(&libtorch, &["--patient", "PT9"]);
    assert!(!unknown.status.success());
    assert!(
        stderr(&unknown).contains(
            "`patient` = PT9: this bundle calibrates PT1, PT2, PT3, PT4, PT5, PT6, PT7, PT8; calibrate PT9 with `dyad calibrate"
        ),
        "{}",
        stderr(&unknown)
    );

    // A new patient on the day: `dyad calibrate` on a recording the bundle has never seen (another
    // seed's dyad), added to the robot's bundle; the package's own check accepts it and the node
    // loads it.
    let recording = robot.path().join("new-patient");
    let sim = simulate(
        &recording,
        "--dyads 1 --sessions 1 --minutes 1 --seed 99 --format mcap",
    );
    assert!(sim.status.success(), "{}", stderr(&sim));
    let mcap = std::fs::read_dir(&recording)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    let bundle = robot.path().join("st-v1/bundle");
    let cal = dyad(&[
        "calibrate",
        bundle.to_str().unwrap(),
        "--session",
        mcap.to_str().unwrap(),
        "--seconds",
        "30",
        "--patient",
        "NEW1",
    ]);
    assert!(cal.status.success(), "{}", stderr(&cal));
    let report = stdout(&cal);
    for want in [
        "calibrated NEW1 on the first 30 s",
        "on the",
        "calibration/NEW1.json",
        "9 calibrations reproduce",
    ] {
        assert!(report.contains(want), "{want:?} not in {report}");
    }
    let new = check_with(&libtorch, &["--patient", "NEW1"]);
    assert!(new.status.success(), "{}", stderr(&new));
    assert!(stderr(&new).contains("patient NEW1"), "{}", stderr(&new));
    // A calibration changed after it was added no longer matches the manifest: refused.
    let file = bundle.join("calibration/NEW1.json");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, text.replacen("\"windows\": ", "\"windows\": 1", 1)).unwrap();
    let tampered = check_with(&libtorch, &["--patient", "NEW1"]);
    assert!(!tampered.status.success());
    assert!(
        stderr(&tampered).contains("but the manifest lists"),
        "{}",
        stderr(&tampered)
    );
}

/// The node's own logic (the engine a replay runs) with `patient = PT3` gives, on every window of
/// PT3's recording, the offline model's row for the horizon through PT3's heads from the
/// calibrate stage, to the bound between two LSTM implementations (issue 21).
fn the_node_reproduces_the_offline_calibration(objects: &Path, bundle_dir: &Path) {
    use tch::Tensor;
    let object_with = |file: &str, pick: &dyn Fn(&Value) -> bool| {
        std::fs::read_dir(objects)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| {
                std::fs::read(p.join(file))
                    .ok()
                    .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
                    .is_some_and(|v| pick(&v))
            })
            .unwrap_or_else(|| panic!("no object with {file}"))
    };
    let calibrations = object_with("calibrations.json", &|_| true);
    let entries: Value =
        serde_json::from_slice(&std::fs::read(calibrations.join("calibrations.json")).unwrap()).unwrap();
    // The bundle carries the package's default method, the heads refit per known patient.
    let entry = entries["entries"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["fold"] == "all" && e["patient"] == "PT3" && e["correction"]["method"] == "heads")
        .unwrap()
        .clone();
    let heads: dyad_bundle::Heads = serde_json::from_value(entry["heads"].clone()).unwrap();
    let model =
        dyad_lstm::TrainedLstm::load(&object_with("evaluation.json", &|v| v["fold"] == "all")).unwrap();
    let raw = object_with("truth.json", &|_| true);
    let csv = std::fs::read_dir(&raw)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("Patient3_"))
        .unwrap();

    let mut bundle = dyad_node::Bundle::open(&dyad_node::Source::Bundle(bundle_dir.into())).unwrap();
    bundle.select_patient("PT3").unwrap();
    let layout = bundle.layout.clone();
    let valid = dyad_node::Params::default().validate(&layout).unwrap();
    let rec = dyad_node::replay::read(
        &csv,
        &valid.params.input_topic,
        "/X2_SRA_B/joint_states",
        &layout.joints,
    )
    .unwrap();
    let mut engine = bundle.into_engine(&valid).unwrap();
    let features: Vec<[f32; 8]> = rec
        .input
        .iter()
        .map(|(_, m)| {
            let at = |v: &[f64], j: &str| v[m.name.iter().position(|n| n == j).unwrap()] as f32;
            std::array::from_fn(|f| {
                let j = &layout.joints[f % 4];
                if f < 4 {
                    at(&m.position, j)
                } else {
                    at(&m.velocity, j)
                }
            })
        })
        .collect();
    // The engine skips a sample whose stamp does not move forward (the simulator repeats a few):
    // only windows of 50 samples in a row that it took are the recording's 50 in a row.
    let stamp = |i: usize| {
        (
            rec.input[i].1.header.stamp.sec,
            rec.input[i].1.header.stamp.nanosec,
        )
    };
    let taken: Vec<bool> = (0..rec.input.len())
        .map(|i| i == 0 || stamp(i) > stamp(i - 1))
        .collect();
    let t0 = rec.input[0].0;
    let mut node = Vec::new();
    for (i, (t, m)) in rec.input.iter().enumerate().take(1500) {
        let step = engine.on_message(Duration::from_secs_f64(t - t0), m);
        if let Some(raw) = step.raw.filter(|_| taken[i + 1 - 50..=i].iter().all(|t| *t)) {
            node.push((i, raw));
        }
    }
    assert!(node.len() > 1000, "{} predictions", node.len());
    let windows: Vec<f32> = node
        .iter()
        .flat_map(|(i, _)| features[i + 1 - 50..=*i].iter().flatten().copied())
        .collect();
    // Offline: the trained model's hidden states through PT3's heads, and through its own.
    let x = Tensor::from_slice(&windows).view([node.len() as i64, 50, 8]);
    let h: Vec<f32> = Vec::try_from(model.hidden_raw(&x).flatten(0, -1)).unwrap();
    let y: Vec<f32> = Vec::try_from(model.predict_raw(&x).flatten(0, -1)).unwrap();
    let row = layout.row(valid.params.future_distance);
    let (mut worst, mut moved) = (0.0f64, 0.0f64);
    for (b, (_, raw)) in node.iter().enumerate() {
        let mut offline = [0f64; 8];
        heads.predict(&h[(b * 50 + row) * 400..(b * 50 + row + 1) * 400], &mut offline);
        for f in 0..8 {
            worst = worst.max((offline[f] - raw[f]).abs());
            moved = moved.max((f64::from(y[(b * 50 + row) * 8 + f]) - raw[f]).abs());
        }
    }
    assert!(
        worst <= f64::from(dyad_tolerance::LSTM_OUTPUT),
        "max |node - offline| {worst:e}"
    );
    // And the calibration is not nothing: the model's own heads would give other numbers.
    assert!(
        moved > f64::from(dyad_tolerance::LSTM_OUTPUT) * 100.0,
        "the heads move the outputs by at most {moved:e}"
    );
}

#[test]
fn bad_requests_are_clear_4xx_and_the_server_keeps_serving() {
    let tmp = tempfile::tempdir().unwrap();
    experiments(tmp.path());
    let closed = serve(tmp.path(), None, &["--workers", "0"]);
    let refused = closed.write("POST", "/api/v1/runs", &json!({"experiment": "quick"}));
    assert_eq!(refused.error(), (403, "writes_disabled".to_string()));
    drop(closed);

    let server = serve(
        tmp.path(),
        Some(TOKEN),
        &["--workers", "0", "--max-body-kib", "64"],
    );
    let a = &server.addr;
    let auth = format!("Bearer {TOKEN}");
    let json_headers = [
        ("Authorization", auth.as_str()),
        ("Content-Type", "application/json"),
    ];
    let no_auth = request(
        a,
        "POST",
        "/api/v1/runs",
        &[("Content-Type", "application/json")],
        b"{}",
    );
    assert_eq!(no_auth.error(), (401, "unauthorized".to_string()));
    let malformed = request(a, "POST", "/api/v1/runs", &json_headers, b"{\"experiment\": ");
    assert_eq!(malformed.error(), (400, "invalid_json".to_string()));
    let toml = request(
        a,
        "POST",
        "/api/v1/runs",
        &[
            ("Authorization", auth.as_str()),
            ("Content-Type", "application/toml"),
        ],
        b"name = \"x\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n[sync]\nrate_hz = 1.0\n",
    );
    assert_eq!(toml.error(), (400, "invalid_experiment".to_string()));
    assert!(
        toml.json()["message"].as_str().unwrap().contains("sync.rate_hz"),
        "{}",
        toml.text()
    );
    // A body declared over the limit is refused before it is sent.
    let huge = request(
        a,
        "POST",
        "/api/v1/runs",
        &[
            ("Authorization", auth.as_str()),
            ("Content-Type", "application/toml"),
            ("Content-Length", "10000000"),
            ("Expect", "100-continue"),
        ],
        b"",
    );
    assert_eq!(huge.error(), (413, "body_too_large".to_string()));
    for (path, expected) in [
        ("/api/v1/runs/12345", (404, "run_not_found")),
        ("/api/v1/runs/twelve", (400, "invalid_run_id")),
        ("/api/v1/runs?limit=0", (400, "invalid_pagination")),
        ("/api/v1/runs?offset=-5", (400, "invalid_pagination")),
        ("/api/v1/runs/1/metrics?limit=x", (400, "invalid_query")),
        ("/api/v1/runs/1/table?format=pdf", (400, "invalid_query")),
        ("/api/v1/compare?a=1&b=2", (404, "run_not_found")),
        ("/api/v1/artifacts/..%2F..%2Fetc", (400, "invalid_hash")),
        ("/api/v1/models/st/aliases/robot/bundle", (404, "model_not_found")),
        ("/api/v1/nothing", (404, "route_not_found")),
    ] {
        let r = server.get(path);
        assert_eq!(
            r.error(),
            (expected.0, expected.1.to_string()),
            "{path}: {}",
            r.text()
        );
    }
    let openapi = server.get("/api/v1/openapi.json").json();
    assert!(openapi["paths"]["/api/v1/runs/{id}/table"]["get"].is_object());

    // With no worker, a queued run stays queued until cancelled.
    let run = request(
        a,
        "POST",
        "/api/v1/runs",
        &json_headers,
        br#"{"experiment": "quick"}"#,
    )
    .json()["id"]
        .as_i64()
        .unwrap();
    let cancel = request(
        a,
        "POST",
        &format!("/api/v1/runs/{run}/cancel"),
        &json_headers,
        b"",
    );
    assert_eq!(
        (cancel.status, cancel.json()["state"].as_str()),
        (200, Some("cancelled"))
    );
    let again = request(
        a,
        "POST",
        &format!("/api/v1/runs/{run}/cancel"),
        &json_headers,
        b"",
    );
    assert_eq!(again.error(), (409, "run_finished".to_string()));
    assert_eq!(server.get("/healthz").status, 200, "still serving");
}

#[test]
fn a_running_run_is_stopped_by_cancel() {
    let tmp = tempfile::tempdir().unwrap();
    experiments(tmp.path());
    let server = serve(tmp.path(), Some(TOKEN), &["--workers", "1"]);
    let run = server
        .write("POST", "/api/v1/runs", &json!({"experiment": "slow"}))
        .json()["id"]
        .as_i64()
        .unwrap();
    let started = Instant::now();
    loop {
        let r = server.get(&format!("/api/v1/runs/{run}")).json();
        if r["job_list"]
            .as_array()
            .unwrap()
            .iter()
            .any(|j| j["state"] == "running")
        {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "no job started: {r}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let cancel = server.write("POST", &format!("/api/v1/runs/{run}/cancel"), &json!({}));
    assert_eq!(cancel.status, 202, "{}", cancel.text());
    let asked = Instant::now();
    let done = server.wait_for(run, Duration::from_secs(30));
    assert_eq!(done["state"], "cancelled", "{done}");
    assert!(
        asked.elapsed() < Duration::from_secs(10),
        "stopped promptly: {:?}",
        asked.elapsed()
    );
    let jobs = done["job_list"].as_array().unwrap();
    assert!(
        jobs.iter()
            .any(|j| j["stderr_tail"].as_str().is_some_and(|t| t.contains("cancelled"))),
        "{done}"
    );
    assert!(
        jobs.iter()
            .all(|j| j["state"] != "running" && j["state"] != "pending"),
        "{done}"
    );
    // The worker goes on with the next run.
    let next = server.write(
        "POST",
        "/api/v1/runs",
        &json!({"toml": "name = \"tiny\"\n[dataset.simulate]\ndyads = 2\nsessions = 1\nminutes = 1.0\n"}),
    );
    let next = next.json()["id"].as_i64().unwrap();
    assert_eq!(
        server.wait_for(next, Duration::from_secs(120))["state"],
        "succeeded"
    );
}
