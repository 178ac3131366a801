//! The runs page (`/`): every run, newest first, filtered by experiment and state, 50 a page,
//! with its state, timing, jobs and the Synthetic Therapist's headline rMSE (all dyads and
//! across the leave-one-out folds, position and velocity, as `dyad table` prints them).

use super::layout::{page as layout, PageError};
use crate::error::ApiError;
use crate::extract::{page as page_of, Query};
use crate::runs::{listing, PAGE_SIZE, STATES};
use crate::state::AppState;
use crate::table::tables_of;
use axum::extract::State;
use axum::response::Html;
use dyad_runner::StTable;
use dyad_store::{ExperimentName, Page, RunFilter, RunRow};
use maud::{html, Markup};
use serde::Deserialize;
use std::sync::Arc;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RunsQuery {
    experiment: Option<String>,
    state: Option<String>,
    offset: Option<i64>,
}

/// A form's "any" is an empty value.
fn given(v: Option<String>) -> Option<String> {
    v.filter(|v| !v.is_empty())
}

pub(crate) async fn page(
    State(s): State<AppState>,
    q: Result<Query<RunsQuery>, ApiError>,
) -> Result<Html<String>, PageError> {
    let Query(q) = q?;
    let filter = RunFilter {
        experiment: given(q.experiment),
        state: given(q.state),
    };
    let p = page_of(None, q.offset, PAGE_SIZE)?;
    let f = filter.clone();
    let (rows, total, experiments) = s
        .db(move |c| {
            let (rows, total) = listing(c, &f, p)?;
            Ok((rows, total, c.store.experiment_names()?))
        })
        .await?;
    let ids: Vec<i64> = rows.iter().map(|r| r.id).collect();
    let mut tables = Vec::with_capacity(rows.len());
    for t in tables_of(&s, &ids).await? {
        tables.push(match t {
            Ok(t) => Some(t),
            // No fold has finished (or the run has no LSTM): its cells say so.
            Err(ApiError::NotFound { .. }) => None,
            Err(e) => return Err(e.into()),
        });
    }
    let content = html! {
        (filters(&filter, &experiments))
        (runs_table(&rows, &tables, p, total))
        (pages(&filter, p, rows.len(), total))
    };
    Ok(Html(layout("Runs", "Runs", content).into_string()))
}

fn filters(filter: &RunFilter, experiments: &[ExperimentName]) -> Markup {
    let chosen = |v: &Option<String>, x: &str| v.as_deref() == Some(x);
    html! {
        form.filters method="get" action="/" aria-label="Filter the runs" {
            label for="experiment" { "Experiment" }
            select #experiment name="experiment" {
                option value="" { "any" }
                @for e in experiments {
                    option value=(e.name) selected[chosen(&filter.experiment, &e.name)] {
                        (e.name) " (" (e.runs) ")"
                    }
                }
            }
            label for="state" { "State" }
            select #state name="state" {
                option value="" { "any" }
                @for st in STATES {
                    option value=(st) selected[chosen(&filter.state, st)] { (st) }
                }
            }
            button type="submit" { "Show" }
        }
    }
}

/// The headline columns: (heading, value of a table).
type Column = (&'static str, fn(&StTable) -> Option<(f64, f64)>);

const RMSE: [Column; 4] = [
    ("All dyads, position (deg)", |t| {
        all_dyads(t).map(|r| (r.position_mean, r.position_std))
    }),
    ("All dyads, velocity (deg/s)", |t| {
        all_dyads(t).map(|r| (r.velocity_mean, r.velocity_std))
    }),
    ("Across folds, position (deg)", |t| t.loo_position),
    ("Across folds, velocity (deg/s)", |t| t.loo_velocity),
];

fn all_dyads(t: &StTable) -> Option<&dyad_runner::TableRow> {
    t.rows.iter().find(|r| r.fold == "all")
}

fn runs_table(rows: &[RunRow], tables: &[Option<Arc<StTable>>], p: Page, total: i64) -> Markup {
    if rows.is_empty() {
        return html! { p.empty { "No runs match." } };
    }
    let first = p.offset + 1;
    let last = p.offset + rows.len() as i64;
    html! {
        p.count { "Runs " (first) "–" (last) " of " (total) }
        div.scroll role="region" aria-label="Runs" tabindex="0" {
            table.runs {
                caption {
                    "rMSE of the Synthetic Therapist, mean ± std over the four joints (all dyads: the \
                     model trained on every dyad) or over the leave-one-out folds."
                }
                thead {
                    tr {
                        @for h in ["Run", "State", "Experiment", "Started (UTC)", "Duration", "Jobs executed", "Jobs cached"] {
                            th scope="col" { (h) }
                        }
                        @for (h, _) in RMSE {
                            th scope="col" { (h) }
                        }
                    }
                }
                tbody {
                    @for (r, t) in rows.iter().zip(tables) {
                        (run_row(r, t.as_deref()))
                    }
                }
            }
        }
    }
}

fn run_row(r: &RunRow, table: Option<&StTable>) -> Markup {
    html! {
        tr id=(format!("run-{}", r.id)) data-run=(r.id) data-state=(r.state) {
            td { a href=(format!("/runs/{}", r.id)) aria-label=(format!("Run {}", r.id)) { (r.id) } }
            td.state { span class=(format!("state {}", r.state)) { (r.state) } }
            td { (r.experiment) }
            td { time datetime=(r.created_at) { (started(&r.created_at)) } }
            td.duration { (duration(r.seconds)) }
            td.jobs-executed { (r.jobs_executed) }
            td.jobs-cached { (r.jobs_cached) }
            @for (_, value) in RMSE {
                td.rmse { (table.and_then(value).map_or("–".to_string(), |(m, s)| pm(m, s))) }
            }
        }
    }
}

/// A JSON value of the API as a cell says it: `–` for null, a string without its quotes.
pub(crate) fn text(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "–".into(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// `m ± s` as `dyad table` writes a mean and its std.
pub(crate) fn pm(m: f64, s: f64) -> String {
    format!("{m:.2} ± {s:.2}")
}

/// `2026-12-24T11:02:03.456Z` as `2026-12-24 11:02:03` (the column says UTC).
pub(crate) fn started(at: &str) -> String {
    match at.split_once('T') {
        Some((day, time)) => format!("{day} {}", time.get(..8).unwrap_or(time)),
        None => at.to_string(),
    }
}

/// Seconds as `5 s`, `12 min 3 s` or `2 h 5 min`; `–` before a run has started.
pub(crate) fn duration(seconds: Option<f64>) -> String {
    let Some(s) = seconds.filter(|s| s.is_finite() && *s >= 0.0) else {
        return "–".into();
    };
    let s = s.round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, (s % 3600) / 60),
    }
}

fn pages(filter: &RunFilter, p: Page, shown: usize, total: i64) -> Markup {
    let link = |offset: i64| {
        let mut q = vec![format!("offset={offset}")];
        for (k, v) in [("experiment", &filter.experiment), ("state", &filter.state)] {
            if let Some(v) = v {
                q.push(format!("{k}={}", percent(v)));
            }
        }
        format!("/?{}", q.join("&"))
    };
    let newer = (p.offset > 0).then(|| (p.offset - p.limit).max(0));
    let older = (p.offset + (shown as i64) < total).then(|| p.offset + p.limit);
    html! {
        @if newer.is_some() || older.is_some() {
            nav.pages aria-label="Pages of runs" {
                @if let Some(o) = newer { a rel="prev" href=(link(o)) { "← Newer runs" } }
                @if let Some(o) = older { a rel="next" href=(link(o)) { "Older runs →" } }
            }
        }
    }
}

/// `v` for a query string: unreserved bytes as they are, every other byte `%XX`.
fn percent(v: &str) -> String {
    v.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => (b as char).to_string(),
            _ => format!("%{b:02X}"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_a_person_says_them() {
        assert_eq!(duration(None), "–");
        assert_eq!(duration(Some(4.6)), "5 s");
        assert_eq!(duration(Some(723.0)), "12 min 3 s");
        assert_eq!(duration(Some(7_500.0)), "2 h 5 min");
        assert_eq!(duration(Some(f64::NAN)), "–");
    }

    #[test]
    fn start_times_drop_the_fraction() {
        assert_eq!(started("2026-12-24T11:02:03.456Z"), "2026-12-24 11:02:03");
        assert_eq!(started("yesterday"), "yesterday");
    }

    #[test]
    fn filters_travel_in_page_links_percent_encoded() {
        assert_eq!(percent("quick run/2"), "quick%20run%2F2");
        let f = RunFilter {
            experiment: Some("a&b".into()),
            state: Some("failed".into()),
        };
        let html = pages(
            &f,
            Page {
                limit: 50,
                offset: 50,
            },
            50,
            120,
        )
        .into_string();
        assert!(
            html.contains("/?offset=0&amp;experiment=a%26b&amp;state=failed"),
            "{html}"
        );
        assert!(
            html.contains("/?offset=100&amp;experiment=a%26b&amp;state=failed"),
            "{html}"
        );
    }
}
