//! The sweeps (`/sweeps`) and one sweep as one page (`/sweeps/{id}`, issue 25): every
//! combination ranked by a metric's mean over the leave-one-out folds, the best marked and
//! tested against each other (signed-rank, Holm) — the very table of `GET /api/v1/sweeps/{id}`
//! and `dyad sweep` — each run linked, the stages' cache hits, downloads, and cancelling.

use super::layout::{page as layout, scroll_table, write_form, PageError};
use super::runs::{pm, started};
use crate::error::ApiError;
use crate::extract::Query;
use crate::state::AppState;
use crate::sweeps::{metric_of, state_counts, sweep_id};
use axum::extract::{Path, State};
use axum::response::Html;
use dyad_runner::{SweepMetric, SweepTable};
use dyad_store::{RunRow, SweepRow};
use maud::{html, Markup};
use serde::Deserialize;

pub(crate) async fn list(State(s): State<AppState>) -> Result<Html<String>, PageError> {
    let sweeps = s
        .db(|c| {
            let sweeps = c.store.sweeps()?;
            sweeps
                .into_iter()
                .map(|sw| Ok((c.store.sweep_runs(sw.id)?, sw)))
                .collect::<Result<Vec<_>, ApiError>>()
        })
        .await?;
    let content = if sweeps.is_empty() {
        html! { p.empty { "No sweeps yet: queue an experiment file with a [sweep] table (dyad queue, or the Queue page)." } }
    } else {
        let rows = html! { @for (runs, sw) in &sweeps { (sweep_row(sw, runs)) } };
        scroll_table(
            "Sweeps",
            "sweeps",
            &[
                "Sweep",
                "Experiment",
                "Swept",
                "Mode",
                "Runs",
                "States",
                "Queued (UTC)",
            ],
            rows,
        )
    };
    Ok(Html(layout("Sweeps", "Sweeps", content).into_string()))
}

fn sweep_row(sw: &SweepRow, runs: &[RunRow]) -> Markup {
    let states: Vec<String> = state_counts(runs)
        .iter()
        .map(|(s, n)| format!("{n} {s}"))
        .collect();
    html! {
        tr {
            td { a href=(format!("/sweeps/{}", sw.id)) aria-label=(format!("Sweep {}", sw.id)) { (sw.id) } }
            td { (sw.name) }
            td { (sw.keys.join(", ")) }
            td { (sw.mode) }
            td { (runs.len()) }
            td { (states.join(", ")) }
            td { time datetime=(sw.created_at) { (started(&sw.created_at)) } }
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct SweepQuery {
    by: Option<String>,
}

pub(crate) async fn sweep(
    State(s): State<AppState>,
    Path(id): Path<String>,
    q: Result<Query<SweepQuery>, ApiError>,
) -> Result<Html<String>, PageError> {
    let Query(q) = q?;
    let id = sweep_id(&id)?;
    let metric = metric_of(q.by.as_deref())?;
    let table = s
        .db(move |c| {
            dyad_runner::sweep_table(&c.store, id, metric)?.ok_or_else(|| {
                ApiError::not_found(
                    "sweep_not_found",
                    format!("no sweep {id} (the Sweeps page lists them)"),
                )
            })
        })
        .await?;
    let title = format!("Sweep {id} of {}", table.name);
    let content = html! {
        p {
            (table.rows.len()) " runs, " (table.mode) " over " (table.keys.join(", "))
            ". Ranked by the " (metric.name()) " rMSE's mean over the leave-one-out folds (lower is better); "
            @match metric {
                SweepMetric::Position => a href=(format!("/sweeps/{id}?by=velocity")) { "rank by velocity" },
                SweepMetric::Velocity => a href=(format!("/sweeps/{id}")) { "rank by position" },
            }
            "."
        }
        (ranked(&table))
        (stages(&table))
        section aria-labelledby="downloads-title" {
            h2 #downloads-title { "Downloads" }
            ul {
                @for (f, what) in [("csv", "CSV"), ("md", "Markdown"), ("json", "JSON")] {
                    li { a href=(format!("/api/v1/sweeps/{id}?format={f}&by={}", metric.name())) { "The table as " (what) } }
                }
            }
        }
        (write_form(
            "cancel-sweep",
            "Cancel the sweep",
            "POST",
            &format!("/api/v1/sweeps/{id}/cancel"),
            html! { p { "Queued runs are cancelled at once; a running one stops its jobs." } },
            "Cancel every run",
        ))
    };
    Ok(Html(layout(&title, "Sweeps", content).into_string()))
}

fn ranked(t: &SweepTable) -> Markup {
    let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
    let p = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.4}"));
    let mut headings: Vec<String> = vec!["Rank".into(), "Run".into()];
    headings.extend(t.keys.iter().cloned());
    headings.extend(
        [
            "State",
            "All dyads, position (deg)",
            "All dyads, velocity (deg/s)",
            "Across folds, position (deg)",
            "Across folds, velocity (deg/s)",
            "Job time (s)",
            "W",
            "p",
            "p (Holm)",
        ]
        .map(String::from),
    );
    let rows = html! {
        @for r in &t.rows {
            tr.best[r.best] id=(format!("sweep-run-{}", r.run)) {
                td { (r.rank) @if r.best { " " strong { "best" } } }
                td { a href=(format!("/runs/{}", r.run)) aria-label=(format!("Run {}", r.run)) { (r.run) } }
                @for k in &t.keys { td { (r.values.get(k).map_or("–", String::as_str)) } }
                td.state { span class=(format!("state {}", r.state)) { (r.state) } }
                td { (opt(r.all_position_deg)) }
                td { (opt(r.all_velocity_deg_s)) }
                td { (r.loo_position_deg.map_or("–".to_string(), |(m, s)| pm(m, s))) }
                td { (r.loo_velocity_deg_s.map_or("–".to_string(), |(m, s)| pm(m, s))) }
                td { (format!("{:.0}", r.job_seconds)) }
                td { (r.wilcoxon.as_ref().map_or("–".to_string(), |w| w.statistic.to_string())) }
                td.p { (p(r.wilcoxon.as_ref().map(|w| w.p_value))) }
                td.p-holm { (p(r.p_holm)) }
            }
        }
    };
    html! {
        (scroll_table("Combinations, ranked", "sweep", &headings, rows))
        p.note {
            "W and p: the Wilcoxon signed-rank test of each combination against the best, paired over the \
             leave-one-out folds both have; p (Holm): corrected over the " (t.comparisons) " comparisons. \
             Job time: the seconds a run's own jobs ran (a cache hit costs none)."
        }
    }
}

fn stages(t: &SweepTable) -> Markup {
    let rows = html! {
        @for s in &t.stages {
            tr { td { (s.stage) } td { (s.executed) } td { (s.cached) } td { (s.other) } }
        }
    };
    html! {
        section aria-labelledby="stages-title" {
            h2 #stages-title { "Jobs by stage" }
            (scroll_table("Jobs by stage", "stages", &["Stage", "Executed", "Cache hits", "Not run"], rows))
        }
    }
}
