//! What every page shares: the document around a page's content, and errors as pages.

use crate::error::ApiError;
use axum::response::{Html, IntoResponse, Response};
use maud::{html, Markup, DOCTYPE};

/// The dashboard's sections, in the order of the navigation.
const SECTIONS: [(&str, &str); 5] = [
    ("Runs", "/"),
    ("Compare", "/compare"),
    ("Models", "/models"),
    ("Queue", "/queue"),
    ("Sweeps", "/sweeps"),
];

/// A whole page: `title` in the tab and as its heading, `current` the section it belongs to.
pub(crate) fn page(title: &str, current: &str, content: Markup) -> Markup {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) " · dyad" }
                link rel="stylesheet" href="/dashboard.css";
                script src="/dashboard.js" defer {}
            }
            body {
                a.skip href="#main" { "Skip to the content" }
                header {
                    span.brand { "dyad" }
                    (token_form())
                    nav aria-label="Sections" {
                        @for (name, href) in SECTIONS {
                            @if name == current {
                                a href=(href) aria-current="page" { (name) }
                            } @else {
                                a href=(href) { (name) }
                            }
                        }
                    }
                }
                main #main tabindex="-1" {
                    h1 { (title) }
                    (content)
                }
            }
        }
    }
}

/// Where the API token is typed, once a browser session (kept in sessionStorage by the page's
/// script, sent as the bearer header of every write); hidden until the script runs, since
/// nothing else would use it.
fn token_form() -> Markup {
    html! {
        form #token-form hidden aria-label="API token" {
            span #token-set hidden { "Token in use for this browser session" }
            span #token-unset {
                label for="token" { "API token" }
                input #token type="password" name="token" autocomplete="off" spellcheck="false" size="18";
            }
            button #token-use type="submit" { "Use" }
            button #token-forget type="button" hidden { "Forget" }
        }
    }
}

/// A form whose submission is a call of the API (`method` on `path`, where `{name}` is filled
/// from the input with `data-path="name"`; a JSON body of the inputs with `data-field`), made by
/// the page's script with the session's token. The API's message, when it refuses, is shown
/// beside the field it names (`data-errors` on a field lists the error codes that belong to
/// it) or under the form.
pub(crate) fn write_form(
    id: &str,
    title: &str,
    method: &str,
    path: &str,
    fields: Markup,
    button: &str,
) -> Markup {
    html! {
        section aria-labelledby=(format!("{id}-title")) {
            h2 id=(format!("{id}-title")) { (title) }
            form.write #(id) data-api-method=(method) data-api-path=(path) novalidate {
                (fields)
                button type="submit" { (button) }
                p.form-error role="alert" {}
                p.form-status role="status" {}
            }
            noscript { p.empty { "This form sends the API's call from the page's script, with your token: turn JavaScript on to use it." } }
        }
    }
}

/// A table in a region of its own that scrolls sideways (so the page never does, at any zoom),
/// named `label` for screen readers and keyboard users (it takes focus to scroll): a header row
/// of `headings`, then `rows`.
pub(crate) fn scroll_table<H: AsRef<str>>(label: &str, class: &str, headings: &[H], rows: Markup) -> Markup {
    html! {
        div.scroll role="region" aria-label=(label) tabindex="0" {
            table class=(class) {
                thead { tr { @for h in headings { th scope="col" { (h.as_ref()) } } } }
                tbody { (rows) }
            }
        }
    }
}

/// An error a page met, as a page with the API's status and message (which names the
/// parameter and the fix).
pub(crate) struct PageError(pub ApiError);

impl From<ApiError> for PageError {
    fn from(e: ApiError) -> PageError {
        PageError(e)
    }
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let status = self.0.status();
        let body = page(
            status.canonical_reason().unwrap_or("Error"),
            "",
            html! { p.error role="alert" { (self.0.to_string()) } p { a href="/" { "All runs" } } },
        );
        (status, Html(body.into_string())).into_response()
    }
}
