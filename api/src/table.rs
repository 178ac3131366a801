//! `GET /api/v1/runs/{id}/table?format=json|csv|md`: the Synthetic Therapist's Table-I-shaped
//! rMSE table, built by the runner's own table code from the run's metrics
//! (`dyad_runner::run_table`, which `dyad table` uses too), so its numbers are those of
//! `dyad table`.

use crate::error::ApiError;
use crate::extract::{run_id, Query};
use crate::state::AppState;
use crate::table_cache::is_final;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use dyad_runner::StTable;
use serde::Deserialize;
use std::sync::Arc;

/// The table of a run (404 when the run does not exist or has no fold results); tables of
/// finished runs come from the cache after their first read.
pub async fn table_of(s: &AppState, id: i64) -> Result<Arc<StTable>, ApiError> {
    let mut one = tables_of(s, &[id]).await?;
    one.pop().unwrap_or_else(|| Err(crate::runs::not_found(id)))
}

/// The tables of runs `ids`, in order, each as [`table_of`] answers it; the ones not in the
/// cache read in one store call (a dashboard page of 50 runs is one hand-off, not 50).
pub async fn tables_of(s: &AppState, ids: &[i64]) -> Result<Vec<Result<Arc<StTable>, ApiError>>, ApiError> {
    let mut out: Vec<Option<Result<Arc<StTable>, ApiError>>> =
        ids.iter().map(|&id| s.table_cache.get(id).map(Ok)).collect();
    let missing: Vec<i64> = ids
        .iter()
        .zip(&out)
        .filter(|(_, t)| t.is_none())
        .map(|(&id, _)| id)
        .collect();
    if !missing.is_empty() {
        let read = s
            .db(move |c| {
                missing
                    .into_iter()
                    .map(|id| Ok((id, dyad_runner::run_table(&c.store, id).map_err(ApiError::from)?)))
                    .collect::<Result<Vec<_>, ApiError>>()
            })
            .await?;
        let mut read = read.into_iter();
        for slot in out.iter_mut().filter(|t| t.is_none()) {
            let Some((id, t)) = read.next() else { break };
            *slot = Some(settle(s, id, t));
        }
    }
    Ok(out
        .into_iter()
        .map(|t| t.unwrap_or_else(|| Err(ApiError::Internal("a table was not read".into()))))
        .collect())
}

/// A run's table as read (`None`: no such run), kept when the run is finished.
fn settle(s: &AppState, id: i64, t: Option<dyad_runner::RunTable>) -> Result<Arc<StTable>, ApiError> {
    let Some(t) = t else {
        return Err(crate::runs::not_found(id));
    };
    // One query read the state and the metrics together: a run seen finished has all its rows.
    let state = t.state;
    let table = Arc::new(
        t.table
            .ok_or_else(|| ApiError::not_found("no_table", no_table(id, &state)))?,
    );
    if is_final(&state) {
        s.table_cache.put(id, table.clone());
    }
    Ok(table)
}

/// Why run `id` (in `state`) has no rMSE table, and whether it ever will.
fn no_table(id: i64, state: &str) -> String {
    match state {
        "cancelled" => format!(
            "run {id} was cancelled before any lstm fold finished: it has no rMSE table and never will; queue the experiment again"
        ),
        "failed" => format!(
            "run {id} failed before any lstm fold finished, so it has no rMSE table: GET /api/v1/runs/{id} shows the failed job and its stderr"
        ),
        "succeeded" => format!(
            "run {id} finished without an rMSE table: its experiment has no [windows] and [lstm]"
        ),
        _ => format!(
            "run {id} has no rMSE table yet ({state}): no lstm fold has finished (the experiment needs [windows] and [lstm])"
        ),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableQuery {
    pub format: Option<String>,
}

/// `json` (default), `csv` or `md`: the format and its content type.
pub(crate) fn format_of(q: TableQuery) -> Result<(String, &'static str), ApiError> {
    let format = q.format.unwrap_or_else(|| "json".into());
    let content_type = match format.as_str() {
        "json" => "application/json",
        "csv" => "text/csv; charset=utf-8",
        "md" => "text/markdown; charset=utf-8",
        other => {
            return Err(ApiError::bad(
                "invalid_query",
                format!("format = {other:?}: use json, csv or md"),
            ))
        }
    };
    Ok((format, content_type))
}

pub async fn get(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<TableQuery>,
) -> Result<Response, ApiError> {
    let id = run_id(&id)?;
    let (format, content_type) = format_of(q)?;
    let table = table_of(&s, id).await?;
    Ok(respond(&*table, &format, content_type))
}

/// A table the API serves in three formats.
pub(crate) trait Rendered {
    fn json(&self) -> String;
    fn csv(&self) -> String;
    fn markdown(&self) -> String;
}

impl Rendered for StTable {
    fn json(&self) -> String {
        StTable::json(self)
    }
    fn csv(&self) -> String {
        StTable::csv(self)
    }
    fn markdown(&self) -> String {
        StTable::markdown(self)
    }
}

impl Rendered for dyad_runner::SweepTable {
    fn json(&self) -> String {
        dyad_runner::SweepTable::json(self)
    }
    fn csv(&self) -> String {
        dyad_runner::SweepTable::csv(self)
    }
    fn markdown(&self) -> String {
        dyad_runner::SweepTable::markdown(self)
    }
}

impl Rendered for dyad_runner::ClosedLoopTable {
    fn json(&self) -> String {
        dyad_runner::ClosedLoopTable::json(self)
    }
    fn csv(&self) -> String {
        dyad_runner::ClosedLoopTable::csv(self)
    }
    fn markdown(&self) -> String {
        dyad_runner::ClosedLoopTable::markdown(self)
    }
}

pub(crate) fn respond(t: &dyn Rendered, format: &str, content_type: &'static str) -> Response {
    let body = match format {
        "json" => t.json(),
        "csv" => t.csv(),
        _ => t.markdown(),
    };
    ([(header::CONTENT_TYPE, content_type)], body).into_response()
}

/// `GET /api/v1/runs/{id}/closed-loop?format=json|csv|md` (issue 22): the closed-loop trials'
/// table, built by the runner's own code (`dyad table --closed-loop`).
pub async fn closed_loop(
    State(s): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<TableQuery>,
) -> Result<Response, ApiError> {
    let id = run_id(&id)?;
    let (format, content_type) = format_of(q)?;
    let t = s
        .db(move |c| dyad_runner::run_closed_loop(&c.store, id).map_err(ApiError::from))
        .await?
        .ok_or_else(|| crate::runs::not_found(id))?
        .ok_or_else(|| {
            ApiError::not_found(
                "no_closed_loop",
                format!("run {id} has no closed-loop trials yet (the experiment needs [closedloop], and they run after [package])"),
            )
        })?;
    Ok(respond(&t, &format, content_type))
}
