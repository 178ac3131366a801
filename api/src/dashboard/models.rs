//! The models pages: `/models` (every registered model, and registering a run's bundle) and
//! `/models/{name}` (its versions with their golden-check results, its aliases with the robot
//! package's download, the deployments log, and moving an alias to a version). They read what
//! `GET /api/v1/models…` answers; the writes are the API's own calls, made by the page's
//! script with the token the user typed (`assets/dashboard.js`), so a write is refused or
//! allowed exactly as over HTTP, and its message is shown beside the form.

use super::layout::{page as layout, scroll_table, write_form, PageError};
use super::runs::{started, text};
use crate::models::{check_name, deployments_json, model_json, models_json};
use crate::state::AppState;
use axum::extract::{Path, State};
use axum::response::Html;
use maud::{html, Markup};
use serde_json::Value;

pub(crate) async fn list(State(s): State<AppState>) -> Result<Html<String>, PageError> {
    let models = s.db(models_json).await?;
    let content = html! {
        @if models.is_empty() {
            p.empty { "No model is registered yet: register a finished run's robot bundle below." }
        } @else {
            (scroll_table("Models", "models", &["Model", "Versions", "Latest version", "Registered (UTC)"], html! {
                @for m in &models {
                    tr data-model=(text(&m["name"])) {
                        th scope="row" { a href=(format!("/models/{}", text(&m["name"]))) { (text(&m["name"])) } }
                        td { (text(&m["versions"])) }
                        td { (text(&m["latest_version"])) }
                        td { (started(&text(&m["created_at"]))) }
                    }
                }
            }))
        }
        (register_form(None))
    };
    Ok(Html(layout("Models", "Models", content).into_string()))
}

/// Registering a run's bundle as the next version of a model (`POST /api/v1/models`).
fn register_form(name: Option<&str>) -> Markup {
    write_form(
        "register",
        "Register a run's robot bundle",
        "POST",
        "/api/v1/models",
        html! {
            div.field {
                label for="register-name" { "Model name" }
                input #register-name name="name" type="text" required maxlength="64" pattern="[A-Za-z0-9_-]+"
                    value=(name.unwrap_or("st")) data-field="name";
            }
            div.field {
                label for="register-run" { "Run" }
                input #register-run name="run" type="number" min="1" step="1" required data-field="run" data-json="number";
            }
        },
        "Register",
    )
}

pub(crate) async fn model(
    State(s): State<AppState>,
    Path(name): Path<String>,
) -> Result<Html<String>, PageError> {
    check_name("model", &name)?;
    let n = name.clone();
    let (m, log) = s
        .db(move |c| Ok((model_json(c, &n)?, deployments_json(c, &n)?)))
        .await?;
    let aliases = m["aliases"].as_object().cloned().unwrap_or_default();
    let content = html! {
        section aria-labelledby="aliases" {
            h2 #aliases { "Aliases" }
            @if aliases.is_empty() {
                p.empty { "No alias yet: point `robot` at a version whose golden check passed." }
            } @else {
                ul.aliases {
                    @for (alias, version) in &aliases {
                        li data-alias=(alias) data-version=(text(version)) {
                            code { (alias) } " → version " strong { (text(version)) } " · "
                            a href=(format!("/api/v1/models/{name}/aliases/{alias}/bundle")) download {
                                "Download the robot package (" (name) "-v" (text(version)) ".tar)"
                            }
                        }
                    }
                }
            }
        }
        (versions(&name, &m, &aliases))
        (deployments(&log))
        (set_alias_form(&name, &m))
        (register_form(Some(&name)))
    };
    Ok(Html(
        layout(&format!("Model {name}"), "Models", content).into_string(),
    ))
}

fn versions(name: &str, m: &Value, aliases: &serde_json::Map<String, Value>) -> Markup {
    let list = m["versions"].as_array().cloned().unwrap_or_default();
    html! {
        section aria-labelledby="versions" {
            h2 #versions { "Versions" }
            (scroll_table("Versions", "versions", &["Version", "Run", "Golden check", "Largest difference", "Registered by", "Registered (UTC)", "Aliases"], html! {
                @for v in &list {
                    @let version = text(&v["version"]);
                    @let golden = &v["golden"];
                    tr data-version=(version) {
                        th scope="row" { (name) " v" (version) }
                        td { a href=(format!("/runs/{}", text(&v["run"]))) { "run " (text(&v["run"])) } }
                        td.golden {
                            @match golden["passed"].as_bool() {
                                Some(true) => span.state.succeeded { "passed" },
                                Some(false) => span.state.failed title=(text(&golden["message"])) { "failed" },
                                None => span.state { "not checked" },
                            }
                            @if golden["passed"] == false { " — " (text(&golden["message"])) }
                        }
                        td { (golden["max_abs_diff"].as_f64().map_or("–".into(), |d| format!("{d:.2e}"))) }
                        td { (text(&v["registered_by"])) }
                        td { (started(&text(&v["created_at"]))) }
                        td.version-aliases {
                            (aliases.iter().filter(|(_, n)| **n == v["version"]).map(|(a, _)| a.as_str()).collect::<Vec<_>>().join(", "))
                        }
                    }
                }
            }))
        }
    }
}

/// Moving an alias to a version (`PUT /api/v1/models/{name}/aliases/{alias}`): the server
/// checks the golden vectors again and builds the robot package before it moves.
fn set_alias_form(name: &str, m: &Value) -> Markup {
    let list = m["versions"].as_array().cloned().unwrap_or_default();
    write_form(
        "promote",
        "Move an alias",
        "PUT",
        &format!("/api/v1/models/{name}/aliases/{{alias}}"),
        html! {
            div.field {
                label for="promote-alias" { "Alias" }
                input #promote-alias name="alias" type="text" required maxlength="64" pattern="[A-Za-z0-9_-]+" value="robot" data-path="alias";
            }
            div.field {
                label for="promote-version" { "Version" }
                select #promote-version name="version" data-field="version" data-json="number" {
                    @for v in list.iter().rev() {
                        option value=(text(&v["version"])) { "v" (text(&v["version"])) " (run " (text(&v["run"])) ")" }
                    }
                }
            }
        },
        "Move the alias",
    )
}

fn deployments(log: &[Value]) -> Markup {
    html! {
        section aria-labelledby="deployments" {
            h2 #deployments { "Deployments log" }
            @if log.is_empty() {
                p.empty { "No alias has been set yet." }
            } @else {
                (scroll_table("Deployments log", "deployments", &["When (UTC)", "Alias", "From version", "To version", "Who"], html! {
                    @for d in log.iter().rev() {
                        tr data-deployment=(text(&d["id"])) {
                            td { (started(&text(&d["at"]))) }
                            td { code { (text(&d["alias"])) } }
                            td { (text(&d["from_version"])) }
                            td { (text(&d["to_version"])) }
                            td { (text(&d["actor"])) }
                        }
                    }
                }))
            }
        }
    }
}
