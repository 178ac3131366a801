//! The queue page (`/queue`): queue an experiment file of the server's `--experiments` folder,
//! with overrides of single keys, through `POST /api/v1/runs` — which validates the result as
//! `dyad queue` validates a file before anything is queued — and show its message beside the
//! field it is about.

use super::layout::{page as layout, write_form, PageError};
use crate::state::AppState;
use crate::submit::known_experiments;
use axum::extract::State;
use axum::response::Html;
use maud::html;

/// The API's error codes that are about the experiment chosen (the rest of a refusal is shown
/// under the form).
const EXPERIMENT_ERRORS: &str = "unknown_experiment invalid_experiment invalid_sweep";
/// ... and those about an override (its message names the key and the fix).
const OVERRIDE_ERRORS: &str = "invalid_override invalid_json";

pub(crate) async fn page(State(s): State<AppState>) -> Result<Html<String>, PageError> {
    // A folder read, not a store call: it does not wait for a store connection.
    let names = s.work(|c| Ok(known_experiments(&c.experiments))).await?;
    let fields = html! {
        div.field {
            label for="queue-experiment" { "Experiment file" }
            select #queue-experiment name="experiment" data-field="experiment" data-errors=(EXPERIMENT_ERRORS)
                aria-describedby="queue-experiment-hint" {
                @for n in &names { option value=(n) selected[n == "quick"] { (n) ".toml" } }
            }
            p.hint #queue-experiment-hint { "The files of the server's experiments folder." }
        }
        div.field {
            label for="queue-overrides" { "Overrides" }
            textarea #queue-overrides name="overrides" rows="4" cols="40" spellcheck="false"
                data-field="overrides" data-json="overrides" data-errors=(OVERRIDE_ERRORS)
                aria-describedby="queue-overrides-hint" placeholder="lstm.epochs = 2" {}
            p.hint #queue-overrides-hint {
                "One " code { "key = value" } " a line (a dotted key of the experiment file; the value as in TOML or JSON: "
                code { "2" } ", " code { "3e-3" } ", " code { "true" } ", " code { "\"text\"" } "). Empty: the file as it is."
            }
        }
    };
    let content = html! {
        @if names.is_empty() {
            p.empty { "The server's experiments folder has no .toml file: start `dyad serve --experiments DIR` with the lab's experiment files." }
        }
        (write_form("queue", "Queue an experiment", "POST", "/api/v1/runs", fields, "Queue"))
    };
    Ok(Html(layout("Queue", "Queue", content).into_string()))
}
