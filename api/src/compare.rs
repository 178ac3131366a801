//! `GET /api/v1/compare?a=RUN&b=RUN`: the per-fold rMSE of two runs side by side, b - a, and a
//! Wilcoxon signed-rank test over the folds — what a lab asks after changing one parameter.
//! The test pairs the leave-one-out folds both runs have: each is one held-out dyad, so they
//! are the replicates; the all-dyads model is shown but not a pair of the test. `a_rows` and
//! `b_rows` pick which rows of each run's table: `folds` (the default, the folds' own test
//! windows) or `calibrated:<seconds>:<method>` (the held-out patients after calibration, issue
//! 21), so a run's calibrated rows can be tested against its own folds or another run's.

use crate::error::ApiError;
use crate::extract::{run_id, Query};
use crate::state::AppState;
use crate::table::table_of;
use axum::extract::State;
use axum::Json;
use dyad_runner::signed_rank;
use dyad_runner::{StTable, TableRow};
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompareQuery {
    a: Option<String>,
    b: Option<String>,
    a_rows: Option<String>,
    b_rows: Option<String>,
}

/// The rows of `t` that `pick` names (see the module docs); a name the table lacks is a 400
/// listing the ones it has.
fn rows<'t>(t: &'t dyad_runner::StTable, pick: &str, param: &str) -> Result<&'t [TableRow], ApiError> {
    if pick == "folds" {
        return Ok(&t.rows);
    }
    let found = pick
        .strip_prefix("calibrated:")
        .and_then(|rest| rest.split_once(':'))
        .and_then(|(seconds, method)| {
            t.calibrated
                .iter()
                .find(|c| c.seconds == seconds && c.method == method)
        });
    found.map(|c| c.rows.as_slice()).ok_or_else(|| {
        let has: Vec<String> = std::iter::once("folds".to_string())
            .chain(
                t.calibrated
                    .iter()
                    .map(|c| format!("calibrated:{}:{}", c.seconds, c.method)),
            )
            .collect();
        ApiError::bad(
            "invalid_query",
            format!("`{param}` = {pick:?}: this run's table has {}", has.join(", ")),
        )
    })
}

fn quantity(a: &[&TableRow], b: &[&TableRow], f: fn(&TableRow) -> f64) -> Value {
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .zip(b)
        .filter(|(x, _)| x.fold.starts_with("PT"))
        .map(|(x, y)| (f(x), f(y)))
        .collect();
    let diffs: Vec<f64> = pairs.iter().map(|(x, y)| y - x).collect();
    let mean = |v: &mut dyn Iterator<Item = f64>, n: usize| (n > 0).then(|| v.sum::<f64>() / n as f64);
    let test = signed_rank(&diffs);
    let mut out = json!({
        "folds": pairs.len(),
        "mean_a": mean(&mut pairs.iter().map(|p| p.0), pairs.len()),
        "mean_b": mean(&mut pairs.iter().map(|p| p.1), pairs.len()),
        "mean_difference": mean(&mut diffs.iter().copied(), diffs.len()),
        "wilcoxon": test,
    });
    if test.is_none() {
        out["why_no_test"] = json!(why_no_test(&diffs));
    }
    out
}

/// Why the signed-rank test has nothing to say about `diffs` (it answered `None`).
fn why_no_test(diffs: &[f64]) -> &'static str {
    if diffs.is_empty() {
        "the two runs have no leave-one-out fold in common"
    } else if diffs.iter().any(|d| !d.is_finite()) {
        "a fold's rMSE is not a finite number"
    } else {
        "every difference is zero: the runs agree on every fold, so there is nothing to test"
    }
}

pub async fn get(State(s): State<AppState>, Query(q): Query<CompareQuery>) -> Result<Json<Value>, ApiError> {
    let missing = |p: &str| {
        ApiError::bad(
            "invalid_query",
            format!("`{p}` is missing: call /api/v1/compare?a=RUN&b=RUN"),
        )
    };
    let a = run_id(&q.a.ok_or_else(|| missing("a"))?)?;
    let b = run_id(&q.b.ok_or_else(|| missing("b"))?)?;
    let (ta, tb) = (table_of(&s, a).await?, table_of(&s, b).await?);
    let (pick_a, pick_b) = (
        q.a_rows.as_deref().unwrap_or("folds"),
        q.b_rows.as_deref().unwrap_or("folds"),
    );
    comparison((a, &ta, pick_a), (b, &tb, pick_b)).map(Json)
}

/// Run `a`'s rows `pick_a` of its table against run `b`'s, as `GET /api/v1/compare` answers it
/// (the dashboard's compare page shows this very value).
pub(crate) fn comparison(
    (a, ta, pick_a): (i64, &StTable, &str),
    (b, tb, pick_b): (i64, &StTable, &str),
) -> Result<Value, ApiError> {
    let (rows_a, rows_b) = (rows(ta, pick_a, "a_rows")?, rows(tb, pick_b, "b_rows")?);
    let (mut ra, mut rb) = (Vec::new(), Vec::new());
    let mut folds = Vec::new();
    for x in rows_a {
        let Some(y) = rows_b.iter().find(|y| y.fold == x.fold) else {
            continue;
        };
        folds.push(json!({
            "fold": x.fold,
            "position_deg": {"a": x.position_mean, "b": y.position_mean, "difference": y.position_mean - x.position_mean},
            "velocity_deg_s": {"a": x.velocity_mean, "b": y.velocity_mean, "difference": y.velocity_mean - x.velocity_mean},
        }));
        ra.push(x);
        rb.push(y);
    }
    let only = |t: &[TableRow], other: &[TableRow]| -> Vec<String> {
        t.iter()
            .filter(|r| !other.iter().any(|o| o.fold == r.fold))
            .map(|r| r.fold.clone())
            .collect()
    };
    Ok(json!({
        "a": a,
        "b": b,
        "a_rows": pick_a,
        "b_rows": pick_b,
        "folds": folds,
        "only_in_a": only(rows_a, rows_b),
        "only_in_b": only(rows_b, rows_a),
        "test": {
            "method": "Wilcoxon signed-rank, two-sided, on b - a of the joint-averaged rMSE over the leave-one-out folds both runs have (zero differences dropped; exact p-value for small samples, as scipy.stats.wilcoxon)",
            "position_deg": quantity(&ra, &rb, |r| r.position_mean),
            "velocity_deg_s": quantity(&ra, &rb, |r| r.velocity_mean),
        },
    }))
}
