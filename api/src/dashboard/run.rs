//! A run's page (`/runs/{id}`): what `GET /api/v1/runs/{id}` says of it (state, timing,
//! provenance, every job with its attempts, time, cache hit and the stderr tail of a failure),
//! its Table I as `dyad table` builds it (all dyads and each leave-one-out fold: position and
//! velocity mean ± std, each joint, the noise-floor ratios; across the folds) with its baselines
//! and the rMSE by output row, each fold's training and validation loss per epoch (SVG drawn
//! here), the run's plots (force fields, latents, closed-loop trials) inline, and its downloads.

use super::chart::{loss_chart, Series};
use super::layout::{page as layout, scroll_table, PageError};
use super::runs::{duration, pm, started, text};
use crate::artifacts::{run_artifacts, RunArtifact};
use crate::error::ApiError;
use crate::extract::run_id;
use crate::runs::detail;
use crate::state::AppState;
use crate::table::table_of;
use crate::table_cache::is_final;
use axum::extract::{Path, State};
use axum::response::Html;
use dyad_runner::{baseline_label, fold_label, fold_order, StTable, TableRow};
use dyad_store::MetricRow;
use maud::{html, Markup, PreEscaped};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::Arc;

pub(crate) async fn page(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> Result<Html<String>, PageError> {
    let id = run_id(&id)?;
    let kept = s.loss_curves.get(id);
    let (run, losses, plots) = s
        .db(move |c| {
            // `detail` answers 404 for a run that does not exist; the reads after it need not.
            let run = detail(c, id)?;
            let losses = match kept {
                Some(html) => Losses::Drawn(html),
                None => {
                    let (state, rows) = c
                        .store
                        .run_metrics_with_keys(id, &[TRAIN, VALIDATION])?
                        .ok_or_else(|| crate::runs::not_found(id))?;
                    Losses::Read { state, rows }
                }
            };
            let plots = plots_of(&run_artifacts(c, id)?);
            Ok((run, losses, plots))
        })
        .await?;
    // A finished run's curves are drawn once (its metrics never change again).
    let losses = match losses {
        Losses::Drawn(html) => html,
        Losses::Read { state, rows } => {
            let html = Arc::new(loss_curves(&rows).into_string());
            if is_final(&state) {
                s.loss_curves.put(id, html.clone());
            }
            html
        }
    };
    let table = match table_of(&s, id).await {
        Ok(t) => Ok(t),
        // Why there is none (not yet, cancelled, failed, no [lstm]) is the page's to say.
        Err(e @ ApiError::NotFound { .. }) => Err(e.to_string()),
        Err(e) => return Err(e.into()),
    };
    let content = html! {
        (summary(&run))
        form.filters method="get" action="/compare" aria-label="Compare with another run" {
            input type="hidden" name="a" value=(id);
            label for="compare-b" { "Compare with run" }
            input #compare-b name="b" type="number" min="1" step="1" required;
            button type="submit" { "Compare" }
        }
        section aria-labelledby="table-i" {
            h2 #table-i { "Table I: the Synthetic Therapist's rMSE" }
            @match &table {
                Ok(t) => (table_i(t)),
                Err(why) => p.empty { (why) },
            }
        }
        @if let Ok(t) = &table {
            (baselines(t))
            (row_bands(t))
            (calibration(t))
        }
        (PreEscaped(losses.as_str()))
        (plots_section(&plots))
        (jobs(&run))
        (provenance(&run))
        (downloads(id, table.is_ok(), has_job_of(&run, "closedloop")))
    };
    Ok(Html(layout(&format!("Run {id}"), "Runs", content).into_string()))
}

/// Whether the run has a job of `stage` that succeeded.
fn has_job_of(run: &Value, stage: &str) -> bool {
    run["job_list"].as_array().is_some_and(|jobs| {
        jobs.iter()
            .any(|j| j["stage"] == stage && matches!(j["state"].as_str(), Some("succeeded" | "cached")))
    })
}

fn summary(run: &Value) -> Markup {
    let state = text(&run["state"]);
    html! {
        dl.summary {
            dt { "State" } dd { span class=(format!("state {state}")) { (state) } }
            dt { "Experiment" } dd { (text(&run["experiment"])) }
            dt { "Started (UTC)" } dd { time datetime=(text(&run["created_at"])) { (started(&text(&run["created_at"]))) } }
            dt { "Duration" } dd { (duration(run["seconds"].as_f64())) }
            dt { "Jobs" } dd {
                (text(&run["jobs"]["executed"])) " executed, " (text(&run["jobs"]["cached"])) " cached, "
                (text(&run["jobs"]["failed_or_skipped"])) " failed or skipped"
            }
            dt { "Resumes" } dd { (text(&run["resumes"])) }
        }
    }
}

fn ratio(r: Option<f64>) -> String {
    r.map_or("–".into(), |r| format!("{r:.2}×"))
}

/// `value` over the simulator's noise floor (`None` on real data) as a ratio cell.
fn over_floor(value: f64, floor: Option<f64>) -> String {
    ratio(floor.map(|f| value / f))
}

fn table_i(t: &StTable) -> Markup {
    let joints = |v: &[f64]| -> Vec<String> { v.iter().map(|x| format!("{x:.2}")).collect() };
    let width = t.rows.first().map_or(4, |r| r.position_deg.len());
    html! {
        div.scroll role="region" aria-label="Table I" tabindex="0" {
            table.table-i {
                caption {
                    "rMSE on each model's test windows: all dyads (the model trained on every dyad) and \
                     each leave-one-out fold (the patient held out), mean ± std over the joints; "
                    "the noise floor ratio is the rMSE over the simulator's noise (simulated data only)."
                }
                thead {
                    tr {
                        th scope="col" { "Model" }
                        th scope="col" { "Position (deg)" }
                        th scope="col" { "Velocity (deg/s)" }
                        @for j in 1..=width { th scope="col" { "Joint " (j) ", position" } }
                        @for j in 1..=width { th scope="col" { "Joint " (j) ", velocity" } }
                        th scope="col" { "Position / noise floor" }
                        th scope="col" { "Velocity / noise floor" }
                    }
                }
                tbody {
                    @for r in &t.rows {
                        (table_row(r, &joints))
                    }
                    @if let (Some(p), Some(v)) = (t.loo_position, t.loo_velocity) {
                        tr.across data-fold="across" {
                            th scope="row" { "across leave-one-out folds" }
                            td { (pm(p.0, p.1)) }
                            td { (pm(v.0, v.1)) }
                            @for _ in 0..(2 * width + 2) { td {} }
                        }
                    }
                }
            }
        }
    }
}

fn table_row(r: &TableRow, joints: &dyn Fn(&[f64]) -> Vec<String>) -> Markup {
    let label = if r.fold.starts_with("PT") {
        format!("fold {}", r.fold)
    } else {
        fold_label(&r.fold)
    };
    html! {
        tr data-fold=(r.fold) {
            th scope="row" { (label) }
            td { (pm(r.position_mean, r.position_std)) }
            td { (pm(r.velocity_mean, r.velocity_std)) }
            @for x in joints(&r.position_deg) { td { (x) } }
            @for x in joints(&r.velocity_deg_s) { td { (x) } }
            td { (ratio(r.position_floor_ratio)) }
            td { (ratio(r.velocity_floor_ratio)) }
        }
    }
}

fn jobs(run: &Value) -> Markup {
    let list = run["job_list"].as_array().cloned().unwrap_or_default();
    html! {
        section aria-labelledby="jobs" {
            h2 #jobs { "Jobs" }
            (scroll_table("Jobs", "jobs", &["Job", "Stage", "State", "Attempts", "Time", "Cache"], html! {
                @for j in &list {
                    tr data-job=(text(&j["name"])) {
                        th scope="row" { (text(&j["name"])) }
                        td { (text(&j["stage"])) }
                        td { span class=(format!("state {}", text(&j["state"]))) { (text(&j["state"])) } }
                        td { (text(&j["attempts"])) }
                        td { (duration(j["seconds"].as_f64())) }
                        td { @if j["cache_hit"] == true { "hit" } @else { "–" } }
                    }
                    @if let Some(tail) = j["stderr_tail"].as_str().filter(|t| !t.is_empty() && j["state"] == "failed") {
                        tr.stderr {
                            td colspan="6" {
                                details open {
                                    summary { "stderr of " (text(&j["name"])) " (last lines)" }
                                    pre { (tail) }
                                }
                            }
                        }
                    }
                }
            }))
        }
    }
}

fn provenance(run: &Value) -> Markup {
    let p = &run["provenance"];
    html! {
        section aria-labelledby="provenance" {
            h2 #provenance { "Provenance" }
            @if p.is_null() {
                p.empty { "This run has no recorded provenance." }
            } @else {
                dl.summary {
                    dt { "Git commit" } dd { code { (text(&p["git_commit"])) } }
                    dt { "Host" } dd { (text(&p["host"])) }
                    dt { "Seed" } dd { (text(&p["seed"])) }
                    dt { "Experiment file" } dd { (text(&p["experiment_file"])) }
                    dt { "Its hash" } dd { code { (text(&p["experiment_hash"])) } }
                    @if !p["raw_dataset"].is_null() {
                        dt { "Raw data" } dd { (text(&p["raw_dataset"])) }
                    }
                    // The ingested files' hashes (recorded by the ingest job).
                    @if let Some(data) = p["dataset"].as_object() {
                        @for (file, hash) in data {
                            dt { "Data: " (file) } dd { code { (text(hash)) } }
                        }
                    }
                }
                @if let Some(content) = p["experiment_content"].as_str() {
                    details {
                        summary { "The experiment as run" }
                        pre { (content) }
                    }
                }
            }
        }
    }
}

fn downloads(id: i64, has_table: bool, closed_loop: bool) -> Markup {
    html! {
        section aria-labelledby="downloads" {
            h2 #downloads { "Downloads" }
            ul {
                @if has_table {
                    li { a href=(format!("/api/v1/runs/{id}/table?format=csv")) download { "Table I as CSV" } }
                    li { a href=(format!("/api/v1/runs/{id}/table?format=md")) { "Table I as Markdown" } }
                }
                @if closed_loop {
                    li { a href=(format!("/api/v1/runs/{id}/closed-loop?format=csv")) download { "The closed-loop trials as CSV" } }
                    li { a href=(format!("/api/v1/runs/{id}/closed-loop?format=md")) { "The closed-loop trials as Markdown" } }
                }
                li { a href=(format!("/api/v1/runs/{id}/artifacts")) { "The run's artifacts (JSON list, each with its download link)" } }
                li { a href=(format!("/api/v1/runs/{id}")) { "The run as JSON" } }
            }
        }
    }
}

/// The loss curves of a run: drawn already (a finished run's, kept), or its rows as read, with
/// the run's state when they were.
enum Losses {
    Drawn(Arc<String>),
    Read { state: String, rows: Vec<MetricRow> },
}

const TRAIN: &str = "st_train_loss";
const VALIDATION: &str = "st_validation_loss";

/// The baselines on the model's test windows, as `dyad table` lists them: each one's all-dyads
/// row and its mean ± std across the leave-one-out folds.
fn baselines(t: &StTable) -> Markup {
    if t.baselines.is_empty() {
        return html! {};
    }
    html! {
        section aria-labelledby="baselines" {
            h2 #baselines { "Baselines on the same test windows" }
            (scroll_table("Baselines", "baselines", &["Baseline", "Model", "Position (deg)", "Velocity (deg/s)", "Position / noise floor", "Velocity / noise floor"], html! {
                @for b in &t.baselines {
                    @if let Some(r) = b.rows.iter().find(|r| r.fold == "all") {
                        tr data-baseline=(b.baseline) data-fold="all" {
                            th scope="row" { (baseline_label(&b.baseline)) }
                            td { "all dyads" }
                            td { (pm(r.position_mean, r.position_std)) }
                            td { (pm(r.velocity_mean, r.velocity_std)) }
                            td { (ratio(r.position_floor_ratio)) }
                            td { (ratio(r.velocity_floor_ratio)) }
                        }
                    }
                    @if let (Some(p), Some(v)) = (b.loo_position, b.loo_velocity) {
                        tr data-baseline=(b.baseline) data-fold="across" {
                            th scope="row" { (baseline_label(&b.baseline)) }
                            td { "across leave-one-out folds" }
                            td { (pm(p.0, p.1)) }
                            td { (pm(v.0, v.1)) }
                            td { (over_floor(p.0, t.noise_floor_position_deg)) }
                            td { (over_floor(v.0, t.noise_floor_velocity_deg_s)) }
                        }
                    }
                }
            }))
        }
    }
}

/// The rMSE by output row (row r has seen the first r + 1 inputs): a row per fold, a column
/// per band of rows (in the table's order), position and velocity in each cell.
fn row_bands(t: &StTable) -> Markup {
    let mut bands: Vec<(&str, Option<i64>)> = Vec::new();
    let mut folds: Vec<&str> = Vec::new();
    for b in &t.row_bands {
        if !bands.iter().any(|(r, _)| *r == b.rows) {
            bands.push((&b.rows, b.horizon));
        }
        if !folds.contains(&b.fold.as_str()) {
            folds.push(&b.fold);
        }
    }
    if bands.is_empty() {
        return html! {};
    }
    let cell = |fold: &str, rows: &str| {
        t.row_bands
            .iter()
            .find(|b| b.fold == fold && b.rows == rows)
            .map_or("–".to_string(), |b| {
                format!("{:.2} / {:.2}", b.position_deg, b.velocity_deg_s)
            })
    };
    html! {
        section aria-labelledby="row-bands" {
            h2 #row-bands { "rMSE by output row" }
            div.scroll role="region" aria-label="rMSE by output row" tabindex="0" {
                table.row-bands {
                    caption {
                        "Position (deg) / velocity (deg/s), joint averages, over each band of output rows: row r of a \
                         prediction has seen the first r + 1 input samples; the horizon of a single row at or after the \
                         newest input is the node's future_distance."
                    }
                    thead {
                        tr {
                            th scope="col" { "Model" }
                            @for (rows, horizon) in &bands {
                                th scope="col" data-rows=(rows) {
                                    @if rows.contains('-') { "Rows " } @else { "Row " }
                                    (rows)
                                    @if let Some(h) = horizon { " (horizon " (h) ")" }
                                }
                            }
                        }
                    }
                    tbody {
                        @for fold in &folds {
                            tr data-fold=(fold) {
                                th scope="row" { (fold_label(fold)) }
                                @for (rows, _) in &bands { td { (cell(fold, rows)) } }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The per-patient rows of `dyad table`: the held-out patients calibrated on their first seconds
/// (each span and method, and the baselines on the same test windows: mean ± std across the
/// folds and each fold's position), then the known patients (the all-dyads model with each
/// correction).
fn calibration(t: &StTable) -> Markup {
    let Some(first) = t.calibrated.first() else {
        return known_patients(t);
    };
    let folds: Vec<&str> = first.rows.iter().map(|r| r.fold.as_str()).collect();
    let mut headings: Vec<String> = [
        "Span",
        "Method",
        "Position (deg)",
        "Velocity (deg/s)",
        "Position / noise floor",
    ]
    .map(String::from)
    .into();
    headings.extend(folds.iter().map(|f| format!("{f}, position")));
    let pmo = |m: Option<(f64, f64)>| m.map_or("–".to_string(), |(m, s)| pm(m, s));
    let per_fold = |rows: &[TableRow]| -> Vec<String> {
        folds
            .iter()
            .map(|f| {
                rows.iter()
                    .find(|r| r.fold == *f)
                    .map_or("–".into(), |r| format!("{:.2}", r.position_mean))
            })
            .collect()
    };
    let floor =
        |p: Option<(f64, f64)>| p.map_or("–".to_string(), |p| over_floor(p.0, t.noise_floor_position_deg));
    html! {
        section aria-labelledby="calibrated" {
            h2 #calibrated { "Calibrated to the held-out patient" }
            p { "Each fold's model calibrated on the held-out patient's first seconds with the therapist, scored on the windows after the longest span (the same for every span; 0 s is the fold's model as trained)." }
            (scroll_table("Calibrated to the held-out patient", "calibrated", &headings, html! {
                @for c in &t.calibrated {
                    tr data-span=(c.seconds) data-method=(c.method) {
                        th scope="row" { (c.seconds) " s" }
                        td { (c.method) }
                        td { (pmo(c.loo_position)) }
                        td { (pmo(c.loo_velocity)) }
                        td { (floor(c.loo_position)) }
                        @for x in per_fold(&c.rows) { td { (x) } }
                    }
                }
                @for b in &t.calibrated_baselines {
                    tr data-baseline=(b.baseline) {
                        th scope="row" { "–" }
                        td { "baseline: " (baseline_label(&b.baseline)) }
                        td { (pmo(b.loo_position)) }
                        td { (pmo(b.loo_velocity)) }
                        td { (floor(b.loo_position)) }
                        @for x in per_fold(&b.rows) { td { (x) } }
                    }
                }
            }))
        }
        (known_patients(t))
    }
}

fn known_patients(t: &StTable) -> Markup {
    if t.identity.is_empty() {
        return html! {};
    }
    html! {
        section aria-labelledby="known" {
            h2 #known { "Known patients" }
            p { "The all-dyads model (with identity, when trained) and a calibration per patient fitted on that patient's training windows (none: without)." }
            (scroll_table("Known patients", "known", &["Model", "Calibration", "Position (deg)", "Velocity (deg/s)", "Position / noise floor", "Velocity / noise floor"], html! {
                @for r in &t.identity {
                    tr data-fold=(r.row.fold) data-method=(r.method) {
                        th scope="row" { (fold_label(&r.row.fold)) }
                        td { (r.method) }
                        td { (pm(r.row.position_mean, r.row.position_std)) }
                        td { (pm(r.row.velocity_mean, r.row.velocity_std)) }
                        td { (over_floor(r.row.position_mean, t.noise_floor_position_deg)) }
                        td { (over_floor(r.row.velocity_mean, t.noise_floor_velocity_deg_s)) }
                    }
                }
            }))
        }
    }
}

/// Each fold's training and validation loss by epoch (a resumed fold's later value of an epoch
/// wins), folds in the table's order.
fn curves(rows: &[MetricRow]) -> Vec<(String, Series, Series)> {
    let mut by_fold: BTreeMap<String, (Series, Series)> = BTreeMap::new();
    for r in rows {
        let (Some(step), Ok(labels)) = (r.step, serde_json::from_str::<Value>(&r.labels)) else {
            continue;
        };
        let Some(fold) = labels["fold"].as_str() else {
            continue;
        };
        let (train, validation) = by_fold.entry(fold.to_string()).or_default();
        let series = if r.key == TRAIN { train } else { validation };
        series.insert(step, r.value);
    }
    let mut out: Vec<(String, Series, Series)> = by_fold.into_iter().map(|(f, (t, v))| (f, t, v)).collect();
    out.sort_by_key(|(f, _, _)| fold_order(f));
    out
}

fn loss_curves(rows: &[MetricRow]) -> Markup {
    let charts: Vec<Markup> = curves(rows)
        .iter()
        .filter_map(|(fold, t, v)| loss_chart(&fold_label(fold), t, v))
        .collect();
    html! {
        section aria-labelledby="losses" {
            h2 #losses { "Training and validation loss" }
            @if charts.is_empty() {
                p.empty { "No LSTM fold has recorded a loss." }
            } @else {
                div.charts { @for c in charts { (c) } }
            }
        }
    }
}

/// A plot of the run: the job and file it comes from, where it is served.
struct Plot {
    job: String,
    name: String,
    url: String,
}

/// The run's plots, one image each: of a plot written as both PNG and SVG, the smaller file.
fn plots_of(artifacts: &[RunArtifact]) -> Vec<Plot> {
    let mut out = Vec::new();
    for a in artifacts {
        let mut best: BTreeMap<&str, (u64, &str)> = BTreeMap::new();
        for (rel, bytes) in &a.files {
            let Some(stem) = rel.strip_suffix(".png").or_else(|| rel.strip_suffix(".svg")) else {
                continue;
            };
            let e = best.entry(stem).or_insert((*bytes, rel));
            if *bytes < e.0 {
                *e = (*bytes, rel);
            }
        }
        for (stem, (_, rel)) in best {
            out.push(Plot {
                job: a.row.job.clone(),
                name: stem.replace('_', " "),
                url: a.url(rel),
            });
        }
    }
    out
}

fn plots_section(plots: &[Plot]) -> Markup {
    html! {
        section aria-labelledby="plots" {
            h2 #plots { "Plots" }
            @if plots.is_empty() {
                p.empty { "This run has written no plots." }
            } @else {
                div.plots {
                    @for p in plots {
                        figure.plot data-job=(p.job) {
                            a href=(p.url) {
                                img src=(p.url) alt=(format!("{} ({})", p.name, p.job)) decoding="async";
                            }
                            figcaption { (p.name) " · " (p.job) }
                        }
                    }
                }
            }
        }
    }
}
