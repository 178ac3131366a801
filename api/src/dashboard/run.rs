//! A run's page (`/runs/{id}`): what `GET /api/v1/runs/{id}` says of it (state, timing,
//! provenance, every job with its attempts, time, cache hit and the stderr tail of a failure),
//! its Table I as `dyad table` builds it (all dyads and each leave-one-out fold: position and
//! velocity mean ± std, each joint, the noise-floor ratios; across the folds), and its downloads.

use super::layout::{page as layout, PageError};
use super::runs::{duration, pm, started};
use crate::error::ApiError;
use crate::extract::run_id;
use crate::runs::detail;
use crate::state::AppState;
use crate::table::table_of;
use axum::extract::{Path, State};
use axum::response::Html;
use dyad_runner::{StTable, TableRow};
use maud::{html, Markup};
use serde_json::Value;

pub(crate) async fn page(
    State(s): State<AppState>,
    Path(id): Path<String>,
) -> Result<Html<String>, PageError> {
    let id = run_id(&id)?;
    let run = s.db(move |c| detail(c, id)).await?;
    let table = match table_of(&s, id).await {
        Ok(t) => Ok(t),
        // Why there is none (not yet, cancelled, failed, no [lstm]) is the page's to say.
        Err(e @ ApiError::NotFound { .. }) => Err(e.to_string()),
        Err(e) => return Err(e.into()),
    };
    let content = html! {
        (summary(&run))
        section aria-labelledby="table-i" {
            h2 #table-i { "Table I: the Synthetic Therapist's rMSE" }
            @match &table {
                Ok(t) => (table_i(t)),
                Err(why) => p.empty { (why) },
            }
        }
        (jobs(&run))
        (provenance(&run))
        (downloads(id, table.is_ok()))
    };
    Ok(Html(layout(&format!("Run {id}"), "Runs", content).into_string()))
}

fn text(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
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
    let label = if r.fold == "all" {
        "all dyads".to_string()
    } else {
        format!("fold {}", r.fold)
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
            div.scroll role="region" aria-label="Jobs" tabindex="0" {
                table.jobs {
                    thead {
                        tr {
                            @for h in ["Job", "Stage", "State", "Attempts", "Time", "Cache"] { th scope="col" { (h) } }
                        }
                    }
                    tbody {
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
                    }
                }
            }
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

fn downloads(id: i64, has_table: bool) -> Markup {
    html! {
        section aria-labelledby="downloads" {
            h2 #downloads { "Downloads" }
            ul {
                @if has_table {
                    li { a href=(format!("/api/v1/runs/{id}/table?format=csv")) download { "Table I as CSV" } }
                    li { a href=(format!("/api/v1/runs/{id}/table?format=md")) { "Table I as Markdown" } }
                }
                li { a href=(format!("/api/v1/runs/{id}/artifacts")) { "The run's artifacts (JSON list, each with its download link)" } }
                li { a href=(format!("/api/v1/runs/{id}")) { "The run as JSON" } }
            }
        }
    }
}
