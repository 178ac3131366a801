//! What every page shares: the document around a page's content, and errors as pages.

use crate::error::ApiError;
use axum::response::{Html, IntoResponse, Response};
use maud::{html, Markup, DOCTYPE};

/// The dashboard's sections, in the order of the navigation.
const SECTIONS: [(&str, &str); 1] = [("Runs", "/")];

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
