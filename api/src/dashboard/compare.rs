//! The compare page (`/compare?a=RUN&b=RUN`): two runs' per-fold rMSE side by side with b - a,
//! the Wilcoxon signed-rank test over their leave-one-out folds — the very JSON of
//! `GET /api/v1/compare` — and what differs between their experiment files, key by key.

use super::layout::{page as layout, scroll_table, PageError};
use crate::compare::comparison;
use crate::error::ApiError;
use crate::extract::{run_id, Query};
use crate::state::AppState;
use crate::table::table_of;
use axum::extract::State;
use axum::response::{Html, IntoResponse, Response};
use dyad_runner::fold_label;
use maud::{html, Markup};
use serde::Deserialize;
use serde_json::Value;
use std::collections::BTreeMap;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    a: Option<String>,
    b: Option<String>,
}

/// What is wrong with one of the two fields, to show beside it.
struct FieldError {
    field: &'static str,
    error: ApiError,
}

pub(crate) async fn page(
    State(s): State<AppState>,
    q: Result<Query<PageQuery>, ApiError>,
) -> Result<Response, PageError> {
    let Query(q) = q?;
    let given = |v: &Option<String>| v.clone().filter(|v| !v.is_empty());
    let (a, b) = (given(&q.a), given(&q.b));
    let title = "Compare two runs";
    let Some((a, b)) = a.clone().zip(b.clone()) else {
        let content = html! { (form(a.as_deref(), b.as_deref(), None)) };
        return Ok(Html(layout(title, "Compare", content).into_string()).into_response());
    };
    match compared(&s, &a, &b).await {
        Ok((v, diff)) => {
            let content = html! {
                (form(Some(&a), Some(&b), None))
                (result(&v))
                (params(&v, &diff))
            };
            Ok(Html(layout(title, "Compare", content).into_string()).into_response())
        }
        Err(e) => {
            let status = e.error.status();
            let content = html! { (form(Some(&a), Some(&b), Some(&e))) };
            Ok((status, Html(layout(title, "Compare", content).into_string())).into_response())
        }
    }
}

/// The API's comparison of runs `a` and `b` and their experiment files' differences; an error
/// names the field it belongs to.
async fn compared(s: &AppState, a: &str, b: &str) -> Result<(Value, Vec<Difference>), FieldError> {
    let on = |field: &'static str| move |error: ApiError| FieldError { field, error };
    let ia = run_id(a).map_err(on("a"))?;
    let ib = run_id(b).map_err(on("b"))?;
    let ta = table_of(s, ia).await.map_err(on("a"))?;
    let tb = table_of(s, ib).await.map_err(on("b"))?;
    let v = comparison((ia, &ta, "folds"), (ib, &tb, "folds")).map_err(on("a"))?;
    // Both runs exist (each has a table): their files, as run.
    let texts = s
        .db(move |c| {
            let text = |id: i64| -> Result<String, ApiError> {
                Ok(c.store
                    .origin(id)?
                    .map(|o| o.experiment_content)
                    .unwrap_or_default())
            };
            Ok((text(ia)?, text(ib)?))
        })
        .await
        .map_err(on("a"))?;
    Ok((v, differences(&texts.0, &texts.1)))
}

fn form(a: Option<&str>, b: Option<&str>, error: Option<&FieldError>) -> Markup {
    let field = |name: &'static str, label: &str, value: Option<&str>| {
        let e = error.filter(|e| e.field == name);
        let id = format!("{name}-error");
        html! {
            div.field {
                label for=(name) { (label) }
                input #(name) name=(name) type="number" min="1" step="1" inputmode="numeric" required
                    value=[value] aria-invalid=[e.map(|_| "true")] aria-describedby=[e.map(|_| id.clone())];
                @if let Some(e) = e {
                    p.error.field-error id=(id) role="alert" { (e.error.to_string()) }
                }
            }
        }
    };
    html! {
        form.filters.compare method="get" action="/compare" aria-label="Pick two runs" {
            (field("a", "Run A", a))
            (field("b", "Run B", b))
            button type="submit" { "Compare" }
        }
        p.count { "b − a of each leave-one-out fold's rMSE, and the paired Wilcoxon signed-rank test over the folds both runs have." }
    }
}

fn num(v: &Value) -> String {
    v.as_f64().map_or("–".into(), |x| format!("{x:.2}"))
}

fn signed(v: &Value) -> String {
    v.as_f64().map_or("–".into(), |x| format!("{x:+.2}"))
}

fn result(v: &Value) -> Markup {
    let folds = v["folds"].as_array().cloned().unwrap_or_default();
    let (a, b) = (v["a"].to_string(), v["b"].to_string());
    html! {
        section aria-labelledby="per-fold" {
            h2 #per-fold { "Per fold: run " (a) " and run " (b) }
            (scroll_table("Per-fold rMSE", "compare", &[
                "Model".to_string(),
                format!("Position, run {a} (deg)"),
                format!("Position, run {b} (deg)"),
                "b − a (deg)".into(),
                format!("Velocity, run {a} (deg/s)"),
                format!("Velocity, run {b} (deg/s)"),
                "b − a (deg/s)".into(),
            ], html! {
                @for f in &folds {
                    tr data-fold=(f["fold"].as_str().unwrap_or_default()) {
                        th scope="row" { (fold_label(f["fold"].as_str().unwrap_or_default())) }
                        td { (num(&f["position_deg"]["a"])) } td { (num(&f["position_deg"]["b"])) } td { (signed(&f["position_deg"]["difference"])) }
                        td { (num(&f["velocity_deg_s"]["a"])) } td { (num(&f["velocity_deg_s"]["b"])) } td { (signed(&f["velocity_deg_s"]["difference"])) }
                    }
                }
            }))
            @for (side, list) in [("a", &v["only_in_a"]), ("b", &v["only_in_b"])] {
                @if let Some(l) = list.as_array().filter(|l| !l.is_empty()) {
                    p.count { "Only in run " (v[side]) ": " (l.iter().filter_map(Value::as_str).collect::<Vec<_>>().join(", ")) }
                }
            }
        }
        section aria-labelledby="test" {
            h2 #test { "Wilcoxon signed-rank test" }
            p.count { (v["test"]["method"].as_str().unwrap_or_default()) }
            (scroll_table("The test", "test", &["Quantity", "Folds", "Mean, run A", "Mean, run B", "Mean b − a", "Statistic", "p-value"], html! {
                @for (key, name) in [("position_deg", "Position (deg)"), ("velocity_deg_s", "Velocity (deg/s)")] {
                    (test_row(key, name, &v["test"][key]))
                }
            }))
        }
    }
}

fn test_row(key: &str, name: &str, t: &Value) -> Markup {
    let w = &t["wilcoxon"];
    html! {
        tr data-quantity=(key) {
            th scope="row" { (name) }
            td { (t["folds"]) }
            td { (num(&t["mean_a"])) }
            td { (num(&t["mean_b"])) }
            td { (signed(&t["mean_difference"])) }
            @if w.is_null() {
                td colspan="2" { (t["why_no_test"].as_str().unwrap_or("no test")) }
            } @else {
                td { (num(&w["statistic"])) }
                td.p-value data-p=(w["p_value"]) { (p_value(w["p_value"].as_f64())) }
            }
        }
    }
}

/// A p-value with four significant figures (as read, not rounded to 0).
fn p_value(p: Option<f64>) -> String {
    match p {
        Some(p) if p >= 1e-4 => format!("{p:.4}"),
        Some(p) => format!("{p:.3e}"),
        None => "–".into(),
    }
}

/// One key whose value differs between the two experiment files (`None`: absent).
struct Difference {
    key: String,
    a: Option<String>,
    b: Option<String>,
}

/// Every leaf of a TOML document by its dotted key, values as TOML writes them.
fn leaves(prefix: &str, v: &toml::Value, out: &mut BTreeMap<String, String>) {
    match v {
        // A table without keys still says something (`[package]`: build the robot package).
        toml::Value::Table(t) if t.is_empty() && !prefix.is_empty() => {
            out.insert(prefix.to_string(), "(a table without keys)".to_string());
        }
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaves(&key, v, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

/// The keys whose values differ between experiment files `a` and `b` (text that is not TOML
/// compares as one value, the whole text).
fn differences(a: &str, b: &str) -> Vec<Difference> {
    let flat = |text: &str| {
        let mut out = BTreeMap::new();
        match text.parse::<toml::Table>() {
            Ok(t) => leaves("", &toml::Value::Table(t), &mut out),
            Err(_) => {
                out.insert("(file)".to_string(), text.to_string());
            }
        }
        out
    };
    let (fa, fb) = (flat(a), flat(b));
    let keys: std::collections::BTreeSet<&String> = fa.keys().chain(fb.keys()).collect();
    keys.into_iter()
        .filter(|k| fa.get(*k) != fb.get(*k))
        .map(|k| Difference {
            key: k.clone(),
            a: fa.get(k).cloned(),
            b: fb.get(k).cloned(),
        })
        .collect()
}

fn params(v: &Value, diff: &[Difference]) -> Markup {
    let shown = |x: &Option<String>| x.clone().unwrap_or_else(|| "(not set)".into());
    html! {
        section aria-labelledby="params" {
            h2 #params { "What differs between the experiment files" }
            @if diff.is_empty() {
                p.empty { "The two runs' experiment files set every key alike." }
            } @else {
                (scroll_table("Parameter differences", "params", &["Key".to_string(), format!("Run {}", v["a"]), format!("Run {}", v["b"])], html! {
                    @for d in diff {
                        tr data-key=(d.key) {
                            th scope="row" { code { (d.key) } }
                            td { code { (shown(&d.a)) } }
                            td { code { (shown(&d.b)) } }
                        }
                    }
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_name_each_changed_added_and_dropped_key() {
        let a = "name = \"q\"\n[lstm]\nepochs = 8\nlearning_rate = 0.003\n[windows]\nshift = 10\n";
        let b = "name = \"q\"\n[lstm]\nepochs = 2\nlearning_rate = 0.003\n[package]\n";
        let d = differences(a, b);
        let got: Vec<(&str, Option<&str>, Option<&str>)> = d
            .iter()
            .map(|d| (d.key.as_str(), d.a.as_deref(), d.b.as_deref()))
            .collect();
        assert_eq!(
            got,
            [
                ("lstm.epochs", Some("8"), Some("2")),
                ("package", None, Some("(a table without keys)")),
                ("windows.shift", Some("10"), None),
            ]
        );
        assert!(differences(a, a).is_empty());
    }

    #[test]
    fn p_values_keep_their_small_digits() {
        assert_eq!(p_value(Some(0.0078125)), "0.0078");
        assert_eq!(p_value(Some(3.2e-6)), "3.200e-6");
        assert_eq!(p_value(None), "–");
    }
}
