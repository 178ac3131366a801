//! The dashboard (issue 24) in a real headless Chromium (Debian's, through chromedriver) against
//! the real `dyad serve` over a store of seeded runs (`bench/api_seed.py`: finished runs shaped
//! like real ones), one finished run set failed and one running: the runs page lists them with
//! the API's numbers, keeps the running one live without a reload, filters, refuses a bad filter
//! with a visible message, has a label on every control and a keyboard path through them, and
//! reads at 200 % zoom. Screenshots go to `target/tmp/dashboard/` (CARGO_TARGET_TMPDIR).

mod common;

use common::server::{serve, Server, TOKEN};
use common::venv_python;
use common::webdriver::{available, Browser};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// `dyad serve` (no workers: nothing may claim the seeded "running" run) over three seeded
/// runs: 1 succeeded, 2 failed, 3 running.
fn seeded(dir: &Path) -> Server {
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

fn shots() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard")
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
    let unnamed = b.eval(
        "return Array.from(document.querySelectorAll('select, input, button, a, [tabindex]'))\
         .filter(e => !(e.labels && e.labels.length) && !e.getAttribute('aria-label') && !e.textContent.trim())\
         .map(e => e.outerHTML)",
        json!([]),
    );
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

#[test]
fn the_runs_page_reads_at_200_percent_zoom() {
    // 1280 × 800 at 200 %: 640 × 400 CSS pixels.
    let Some(o) = opened(640, 400) else {
        return;
    };
    let b = &o.b;
    // The page itself never scrolls sideways; the wide table scrolls in its own region.
    let fits = b.eval(
        "return document.documentElement.scrollWidth <= window.innerWidth",
        json!([]),
    );
    assert_eq!(fits, json!(true));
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
    b.screenshot(&shots().join("run.png"));

    // A run that does not exist: a 404 page that says how to find one.
    b.open(&format!("{url}/runs/99"));
    let error = b.eval("return document.querySelector('.error').textContent", json!([]));
    assert!(
        error.as_str().unwrap().contains("run 99 does not exist"),
        "{error}"
    );
}
