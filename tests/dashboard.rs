//! The dashboard (issue 24) in a real headless Chromium (Debian's, through chromedriver) against
//! the real `dyad serve` over a store of seeded runs (`bench/api_seed.py`: finished runs shaped
//! like real ones), one finished run set failed and one running: the runs page lists them with
//! the API's numbers, keeps the running one live without a reload, filters, refuses a bad filter
//! with a visible message, has a label on every control and a keyboard path through them, and
//! reads at 200 % zoom. Screenshots go to `target/tmp/dashboard/` (CARGO_TARGET_TMPDIR).

mod common;

use common::server::{serve, Server, TOKEN};
use common::venv_python;
use common::webdriver::{available, shots, Browser};
use serde_json::{json, Value};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// `dyad serve` (no workers: nothing may claim the seeded "running" run, nor a queued one) over
/// three seeded runs: 1 succeeded, 2 failed, 3 running; `quick` in its experiments folder.
fn seeded(dir: &Path) -> Server {
    std::fs::create_dir_all(dir.join("experiments")).unwrap();
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick.toml"),
        dir.join("experiments/quick.toml"),
    )
    .unwrap();
    let server = serve(dir, Some(TOKEN), &["--workers", "0"]);
    let db = dir.join("db.sqlite");
    let seed = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/api_seed.py");
    let out = Command::new(venv_python())
        .arg(&seed)
        .arg(&db)
        .arg("3")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    sql(&db, "UPDATE runs SET state = 'failed' WHERE id = 2");
    sql(
        &db,
        "UPDATE runs SET state = 'running', finished_at = NULL WHERE id = 3",
    );
    server
}

/// Runs one statement on the store as another process would (the runner, say).
fn sql(db: &Path, statement: &str) {
    let script = "import sqlite3, sys\nc = sqlite3.connect(sys.argv[1])\nc.execute(sys.argv[2])\nc.commit()";
    let out = Command::new(venv_python())
        .args(["-c", script])
        .arg(db)
        .arg(statement)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

const ROWS: &str = "return Array.from(document.querySelectorAll('tbody tr')).map(tr => ({\
    id: Number(tr.dataset.run), state: tr.dataset.state,\
    cells: Array.from(tr.cells).map(c => c.textContent.trim())}))";

/// A mean ± std as the page (and `dyad table`) writes it.
fn pm(v: &Value) -> String {
    format!(
        "{:.2} ± {:.2}",
        v["mean"].as_f64().unwrap(),
        v["std"].as_f64().unwrap()
    )
}

/// The four rMSE cells the API's table of `run` gives.
fn api_cells(server: &Server, run: i64) -> Vec<String> {
    let t = server.get(&format!("/api/v1/runs/{run}/table")).json();
    let all = t["rows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["fold"] == "all")
        .unwrap();
    let row = |m: &str, s: &str| json!({"mean": all[m], "std": all[s]});
    vec![
        pm(&row("position_mean", "position_std")),
        pm(&row("velocity_mean", "velocity_std")),
        pm(&t["loo_position"]),
        pm(&t["loo_velocity"]),
    ]
}

/// The text of each cell of a row of [`ROWS`].
fn cells(row: &Value) -> Vec<String> {
    row["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect()
}

/// A browser of `width` × `height` CSS pixels on the runs page of a seeded server; `None`
/// (skipped) without Chromium.
struct Opened {
    tmp: tempfile::TempDir,
    server: Server,
    url: String,
    b: Browser,
}

fn opened(width: u32, height: u32) -> Option<Opened> {
    if !available() {
        return None;
    }
    let tmp = tempfile::tempdir().unwrap();
    let server = seeded(tmp.path());
    let url = format!("http://{}", server.addr);
    let b = Browser::start(width, height);
    b.open(&format!("{url}/"));
    Some(Opened { tmp, server, url, b })
}

#[test]
fn the_runs_page_lists_runs_with_the_apis_numbers_and_keeps_running_ones_live() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, b) = (&o.server, &o.b);
    let rows = b.eval(ROWS, json!([]));
    let ids: Vec<i64> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_i64().unwrap())
        .collect();
    assert_eq!(ids, [3, 2, 1], "newest first: {rows}");
    let states: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["running", "failed", "succeeded"]);
    for r in rows.as_array().unwrap().iter().skip(1) {
        let cells = cells(r);
        assert_eq!(
            cells[7..],
            api_cells(server, r["id"].as_i64().unwrap())[..],
            "{r}"
        );
        assert_eq!(cells[2], "bench");
    }
    b.screenshot(&shots().join("runs.png"));

    // The running run finishes in another process: its row follows without a reload.
    b.eval("window.notReloaded = true; return true", json!([]));
    sql(
        &o.tmp.path().join("db.sqlite"),
        "UPDATE runs SET state = 'succeeded', finished_at = created_at WHERE id = 3",
    );
    b.wait_until(
        "const r = document.getElementById('run-3'); return r.dataset.state === 'succeeded' && \
         r.querySelector('td.rmse').textContent.trim() !== '–'",
        Duration::from_secs(20),
    );
    assert_eq!(
        b.eval("return window.notReloaded === true", json!([])),
        json!(true)
    );
    let run3 = cells(&b.eval(ROWS, json!([]))[0]);
    assert_eq!(run3[7..], api_cells(server, 3)[..]);
}

#[test]
fn filters_work_from_the_keyboard_and_a_bad_one_says_why() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, url, b) = (&o.server, &o.url, &o.b);
    // Every control has a name a screen reader says; none is taken out of the tab order.
    let unnamed = b.eval(UNNAMED, json!([]));
    assert_eq!(unnamed, json!([]), "controls without a name");
    assert_eq!(b.eval("return document.querySelectorAll('[tabindex]:not([tabindex=\"0\"]):not([tabindex=\"-1\"])').length", json!([])), json!(0));
    // The first Tab reaches the skip link; then the state filter is set and sent by keys alone.
    b.keys("\u{E004}");
    assert_eq!(
        b.eval("return document.activeElement.className", json!([])),
        json!("skip")
    );
    b.eval("document.getElementById('state').focus(); return true", json!([]));
    b.keys("failed");
    b.keys("\u{E004}\u{E007}");
    b.wait_until(
        "return location.search.includes('state=failed')",
        Duration::from_secs(10),
    );
    let rows = b.eval(ROWS, json!([]));
    assert_eq!(rows.as_array().unwrap().len(), 1, "{rows}");
    assert_eq!(rows[0]["id"], 2);
    assert_eq!(
        b.eval("return document.getElementById('state').value", json!([])),
        json!("failed")
    );

    // A state that is not one: the page says so where it is seen, with the fix.
    b.open(&format!("{url}/?state=finished"));
    let error = b.eval(
        "const e = document.querySelector('.error'); return e ? e.textContent : null",
        json!([]),
    );
    let error = error.as_str().unwrap_or_default();
    assert!(
        error.contains("state = \"finished\"") && error.contains("use one of queued"),
        "{error}"
    );
    let api = server.get("/?state=finished");
    assert_eq!(api.status, 400);
    b.screenshot(&shots().join("runs-bad-filter.png"));
}

/// Controls a screen reader could not name (no label, no aria-label, no text).
const UNNAMED: &str = "return Array.from(document.querySelectorAll('select, input:not([type=hidden]), textarea, button, a, [tabindex]'))\
     .filter(e => !(e.labels && e.labels.length) && !e.getAttribute('aria-label') && !e.textContent.trim())\
     .map(e => e.outerHTML)";

#[test]
fn every_page_reads_at_200_percent_zoom_and_names_its_controls() {
    // 1280 × 800 at 200 %: 640 × 400 CSS pixels.
    let Some(o) = opened(640, 400) else {
        return;
    };
    let (url, b) = (&o.url, &o.b);
    // The runs page's wide table scrolls in its own region, never the page sideways.
    let region = b.eval(
        "const r = document.querySelector('.scroll'); return r.scrollWidth > r.clientWidth",
        json!([]),
    );
    assert_eq!(
        region,
        json!(true),
        "the table scrolls in its region at this width"
    );
    b.screenshot(&shots().join("runs-200-percent.png"));
    sweep_of_the_seeded_runs(&o.tmp.path().join("db.sqlite"));
    for page in [
        "/",
        "/runs/1",
        "/compare?a=1&b=3",
        "/models",
        "/queue",
        "/sweeps",
        "/sweeps/1",
    ] {
        b.open(&format!("{url}{page}"));
        let fits = b.eval(
            "return document.documentElement.scrollWidth <= window.innerWidth",
            json!([]),
        );
        assert_eq!(fits, json!(true), "{page} scrolls sideways at 200 %");
        assert_eq!(
            b.eval(UNNAMED, json!([])),
            json!([]),
            "controls without a name on {page}"
        );
        let positive = b.eval(
            "return document.querySelectorAll('[tabindex]:not([tabindex=\"0\"]):not([tabindex=\"-1\"])').length",
            json!([]),
        );
        assert_eq!(positive, json!(0), "{page}");
    }
}

#[test]
fn a_run_page_shows_the_apis_table_i_jobs_and_provenance() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, url, b) = (&o.server, &o.url, &o.b);
    // From the runs page to the run's page.
    let href = b.eval(
        "return document.querySelector('#run-1 a').getAttribute('href')",
        json!([]),
    );
    assert_eq!(href, json!("/runs/1"));
    b.open(&format!("{url}/runs/1"));
    let rows = b.eval(
        "return Array.from(document.querySelectorAll('.table-i tbody tr')).map(tr => ({\
         fold: tr.dataset.fold, cells: Array.from(tr.cells).map(c => c.textContent.trim())}))",
        json!([]),
    );
    let t = server.get("/api/v1/runs/1/table").json();
    let fixed = |v: &Value| format!("{:.2}", v.as_f64().unwrap());
    let ratio = |v: &Value| v.as_f64().map_or("–".to_string(), |r| format!("{r:.2}×"));
    let api_rows = t["rows"].as_array().unwrap();
    assert_eq!(
        rows.as_array().unwrap().len(),
        api_rows.len() + 1,
        "every fold and the across row: {rows}"
    );
    for (page, api) in rows.as_array().unwrap().iter().zip(api_rows) {
        assert_eq!(page["fold"], api["fold"]);
        let mut want = vec![
            String::new(),
            pm(&json!({"mean": api["position_mean"], "std": api["position_std"]})),
            pm(&json!({"mean": api["velocity_mean"], "std": api["velocity_std"]})),
        ];
        want.extend(api["position_deg"].as_array().unwrap().iter().map(fixed));
        want.extend(api["velocity_deg_s"].as_array().unwrap().iter().map(fixed));
        want.push(ratio(&api["position_floor_ratio"]));
        want.push(ratio(&api["velocity_floor_ratio"]));
        let got = cells(page);
        assert_eq!(got[1..], want[1..], "fold {}", api["fold"]);
    }
    let across = cells(&rows[api_rows.len()]);
    assert_eq!(across[1..3], [pm(&t["loo_position"]), pm(&t["loo_velocity"])]);
    // Every job the API lists, and the provenance it records.
    let run = server.get("/api/v1/runs/1").json();
    let jobs = b.eval(
        "return document.querySelectorAll('tr[data-job]').length",
        json!([]),
    );
    assert_eq!(jobs, json!(run["job_list"].as_array().unwrap().len()));
    let text = b.eval("return document.getElementById('main').textContent", json!([]));
    let text = text.as_str().unwrap();
    assert!(
        text.contains(run["provenance"]["host"].as_str().unwrap()),
        "{text}"
    );
    // Every fold's training and validation loss, one point an epoch (the seed records 34).
    let charts = b.eval(
        "return Array.from(document.querySelectorAll('svg.chart')).map(s => [s.dataset.fold, \
         s.querySelector('.train').dataset.points, s.querySelector('.validation').dataset.points, \
         s.querySelector('.train').getAttribute('points').split(' ').length])",
        json!([]),
    );
    let want: Vec<Value> = std::iter::once("all dyads".to_string())
        .chain((1..=8).map(|k| format!("PT{k}")))
        .map(|f| json!([f, "34", "34", 34]))
        .collect();
    assert_eq!(charts, json!(want));
    b.screenshot(&shots().join("run.png"));

    // A run that does not exist: a 404 page that says how to find one.
    b.open(&format!("{url}/runs/99"));
    let error = b.eval("return document.querySelector('.error').textContent", json!([]));
    assert!(
        error.as_str().unwrap().contains("run 99 does not exist"),
        "{error}"
    );
}

/// Sets run 2's experiment file to another text, as a run of an edited file would have.
fn edit_experiment_of_run_2(db: &Path) {
    sql(
        db,
        "INSERT INTO experiments (name, content_hash, content) VALUES ('bench', 'edited', \
         'name = \"bench\"\n[lstm]\nepochs = 3\n')",
    );
    sql(
        db,
        "UPDATE runs SET experiment_id = (SELECT id FROM experiments WHERE content_hash = 'edited') WHERE id = 2",
    );
}

#[test]
fn compare_shows_the_apis_folds_wilcoxon_p_value_and_what_differs() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, url, b) = (&o.server, &o.url, &o.b);
    edit_experiment_of_run_2(&o.tmp.path().join("db.sqlite"));
    // Picked by keys in the form, as a user does.
    b.open(&format!("{url}/compare"));
    b.eval("document.getElementById('a').focus(); return true", json!([]));
    b.keys("1\u{E004}2\u{E007}");
    b.wait_until("return location.search === '?a=1&b=2'", Duration::from_secs(10));
    let api = server.get("/api/v1/compare?a=1&b=2").json();
    let page = b.eval(
        "return Array.from(document.querySelectorAll('.compare tbody tr')).map(tr => [tr.dataset.fold, \
         ...Array.from(tr.cells).slice(1).map(c => c.textContent.trim())])",
        json!([]),
    );
    let fixed = |v: &Value| format!("{:.2}", v.as_f64().unwrap());
    let signed = |v: &Value| format!("{:+.2}", v.as_f64().unwrap());
    let want: Vec<Value> = api["folds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let (p, v) = (&f["position_deg"], &f["velocity_deg_s"]);
            json!([
                f["fold"],
                fixed(&p["a"]),
                fixed(&p["b"]),
                signed(&p["difference"]),
                fixed(&v["a"]),
                fixed(&v["b"]),
                signed(&v["difference"])
            ])
        })
        .collect();
    assert_eq!(page, json!(want));
    // The p-value is the API's, digit for digit.
    for q in ["position_deg", "velocity_deg_s"] {
        let p = b.eval(
            "return document.querySelector(`tr[data-quantity='${arguments[0]}'] .p-value`).dataset.p",
            json!([q]),
        );
        assert_eq!(p, json!(api["test"][q]["wilcoxon"]["p_value"].to_string()), "{q}");
    }
    let diff = b.eval(
        "return Array.from(document.querySelectorAll('.params tbody tr')).map(tr => \
         Array.from(tr.cells).map(c => c.textContent.trim()))",
        json!([]),
    );
    assert_eq!(diff, json!([["lstm.epochs", "(not set)", "3"]]));
    b.eval(
        "document.getElementById('per-fold').scrollIntoView(); return true",
        json!([]),
    );
    b.screenshot(&shots().join("compare.png"));

    // A run that does not exist: the message beside its field, which is marked invalid.
    b.open(&format!("{url}/compare?a=1&b=99"));
    let beside = b.eval(
        "const e = document.getElementById('b-error'); return e && [e.textContent, \
         document.getElementById('b').getAttribute('aria-invalid'), document.getElementById('b').getAttribute('aria-describedby')]",
        json!([]),
    );
    assert!(
        beside[0].as_str().unwrap().contains("run 99 does not exist"),
        "{beside}"
    );
    assert_eq!((&beside[1], &beside[2]), (&json!("true"), &json!("b-error")));
    assert_eq!(server.get("/compare?a=1&b=99").status, 404);
}

/// Submits form `id` as its button would.
fn submit(b: &Browser, id: &str) {
    b.eval(
        "document.getElementById(arguments[0]).requestSubmit(); return true",
        json!([id]),
    );
}

#[test]
fn the_queue_form_refuses_without_the_token_says_why_beside_the_field_and_queues() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, url, b) = (&o.server, &o.url, &o.b);
    b.open(&format!("{url}/queue"));
    let overrides = |text: &str| {
        b.eval(
            "document.getElementById('queue-overrides').value = arguments[0]; return true",
            json!([text]),
        );
    };
    let error_of = |id: &str| {
        b.eval(
            "const e = document.getElementById(arguments[0]); return e ? e.textContent : null",
            json!([id]),
        )
    };
    // No token yet: the API's refusal, visible, with what to do.
    overrides("lstm.epochs = 2");
    submit(b, "queue");
    let refused = b.form_error("queue");
    assert!(
        refused.contains("Authorization: Bearer") && refused.contains("type the API token"),
        "{refused}"
    );
    assert_eq!(server.get("/api/v1/runs").json()["total"], 3, "nothing queued");

    // The token, typed once in the header's field, is kept for the browser session.
    b.use_token(TOKEN);
    b.open(&format!("{url}/queue"));
    assert_eq!(
        b.eval("return !document.getElementById('token-set').hidden", json!([])),
        json!(true),
        "the token survives a page load"
    );

    // A line that is no override, then a value the stage refuses: each said beside the field.
    overrides("lstm.epochs");
    submit(b, "queue");
    let line = error_of("queue-overrides-error");
    assert!(line.as_str().unwrap_or_default().contains("line 1"), "{line}");
    overrides("lstm.epochs = -4");
    submit(b, "queue");
    b.wait_until(
        "const e = document.getElementById('queue-overrides-error'); return !!e && e.textContent.includes('lstm.epochs')",
        Duration::from_secs(10),
    );
    let api = server.write(
        "POST",
        "/api/v1/runs",
        &json!({"experiment": "quick", "overrides": {"lstm.epochs": -4}}),
    );
    assert_eq!(error_of("queue-overrides-error"), json!(api.json()["message"]));
    b.screenshot(&shots().join("queue-refused.png"));

    // A good one is queued, and its page opens.
    overrides("lstm.epochs = 2\n# a note\nwindows.shift = 20");
    submit(b, "queue");
    b.wait_until("return location.pathname === '/runs/4'", Duration::from_secs(10));
    let run = server.get("/api/v1/runs/4").json();
    assert_eq!(run["state"], "queued");
    assert_eq!(
        run["provenance"]["overrides"],
        json!({"lstm.epochs": 2, "windows.shift": 20})
    );
    b.open(&format!("{url}/queue"));
    b.screenshot(&shots().join("queue.png"));
}

/// The three seeded runs (2 failed, 3 running, set back to succeeded) as sweep 1, over
/// `lstm.epochs` (1, 2, 3: the experiment rows each is given).
fn sweep_of_the_seeded_runs(db: &Path) {
    let db = db.to_path_buf();
    sql(&db, "UPDATE runs SET state = 'succeeded' WHERE id IN (2, 3)");
    sql(
        &db,
        "INSERT INTO sweeps (name, content, mode, keys) VALUES ('bench', 'name = \"bench\"', 'grid', '[\"lstm.epochs\"]')",
    );
    for run in 1..=3 {
        sql(
            &db,
            &format!(
                "INSERT INTO experiments (name, content_hash, content) VALUES ('bench', 'sweep{run}', \
                 'name = \"bench\"\n[lstm]\nepochs = {run}\n')"
            ),
        );
        sql(
            &db,
            &format!(
                "UPDATE runs SET sweep_id = 1, experiment_id = (SELECT id FROM experiments \
                 WHERE content_hash = 'sweep{run}') WHERE id = {run}"
            ),
        );
    }
}

/// Issue 25: a sweep as one page. The seeded runs as a sweep ([`sweep_of_the_seeded_runs`]), listed on
/// the sweeps page and shown ranked with the API's numbers (`GET /api/v1/sweeps/1`), each run
/// linked; cancelling with the token answers for every run.
#[test]
fn a_sweep_is_one_page_ranked_with_the_apis_numbers() {
    let Some(o) = opened(1280, 800) else {
        return;
    };
    let (server, url, b) = (&o.server, &o.url, &o.b);
    sweep_of_the_seeded_runs(&o.tmp.path().join("db.sqlite"));
    b.open(&format!("{url}/sweeps"));
    let listed = b.eval(
        "return Array.from(document.querySelectorAll('.sweeps tbody tr')).map(tr => \
         Array.from(tr.cells).slice(0, 6).map(c => c.textContent.trim()))",
        json!([]),
    );
    assert_eq!(
        listed,
        json!([["1", "bench", "lstm.epochs", "grid", "3", "3 succeeded"]])
    );
    b.eval(
        "document.querySelector('a[aria-label=\"Sweep 1\"]').click(); return true",
        json!([]),
    );
    b.wait_until(
        "return location.pathname === '/sweeps/1'",
        Duration::from_secs(10),
    );
    let api = server.get("/api/v1/sweeps/1").json();
    let page = b.eval(
        "return Array.from(document.querySelectorAll('.sweep tbody tr')).map(tr => \
         Array.from(tr.cells).map(c => c.textContent.trim()))",
        json!([]),
    );
    let p = |v: &Value| v.as_f64().map_or("–".to_string(), |v| format!("{v:.4}"));
    let want: Vec<Value> = api["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let rank = if r["best"] == true {
                format!("{} best", r["rank"])
            } else {
                r["rank"].to_string()
            };
            let w = &r["wilcoxon"];
            json!([
                rank,
                r["run"].to_string(),
                r["values"]["lstm.epochs"],
                "succeeded",
                format!("{:.2}", r["all_position_deg"].as_f64().unwrap()),
                format!("{:.2}", r["all_velocity_deg_s"].as_f64().unwrap()),
                pm(&json!({"mean": r["loo_position_deg"][0], "std": r["loo_position_deg"][1]})),
                pm(&json!({"mean": r["loo_velocity_deg_s"][0], "std": r["loo_velocity_deg_s"][1]})),
                format!("{:.0}", r["job_seconds"].as_f64().unwrap()),
                // As Rust writes the number (16, not JSON's 16.0), the page and `dyad sweep` alike.
                w["statistic"].as_f64().map_or("–".to_string(), |s| s.to_string()),
                p(&w["p_value"]),
                p(&r["p_holm"]),
            ])
        })
        .collect();
    assert_eq!(page, json!(want), "{api}");
    assert_eq!(api["rows"].as_array().unwrap().len(), 3);
    b.screenshot(&shots().join("sweep.png"));

    b.use_token(TOKEN);
    // The script reloads the page once the API said yes: a mark on this document goes with it.
    b.eval(
        "window.beforeCancel = true; document.querySelector('#cancel-sweep button').click(); return true",
        json!([]),
    );
    b.wait_until(
        "return window.beforeCancel === undefined && document.readyState === 'complete'",
        Duration::from_secs(10),
    );
    let states = b.eval(
        "return Array.from(document.querySelectorAll('.sweep tbody td.state')).map(c => c.textContent.trim())",
        json!([]),
    );
    assert_eq!(
        states,
        json!(["succeeded", "succeeded", "succeeded"]),
        "finished runs stay as they ended"
    );
}
