//! Request parsing that answers with the API's JSON errors instead of axum's plain-text
//! rejections: JSON bodies, query strings, ids in the path, pagination.

use crate::error::{from_body_rejection, json_wording, ApiError};
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use dyad_store::Page;
use serde::de::DeserializeOwned;

/// A JSON body (`Content-Type: application/json`).
pub struct Json<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        match axum::Json::<T>::from_request(req, state).await {
            Ok(axum::Json(v)) => Ok(Json(v)),
            Err(JsonRejection::JsonDataError(e)) => {
                Err(ApiError::bad("invalid_json", json_wording(&e.body_text())))
            }
            Err(JsonRejection::JsonSyntaxError(e)) => {
                Err(ApiError::bad("invalid_json", json_wording(&e.body_text())))
            }
            Err(e) => Err(from_body_rejection(e.status(), e.body_text())),
        }
    }
}

/// A query string; the structs deny unknown fields, so a misspelt parameter is a 400 naming it.
pub struct Query<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        axum::extract::Query::<T>::from_request_parts(parts, state)
            .await
            .map(|q| Query(q.0))
            .map_err(|e: QueryRejection| {
                let text = e.body_text();
                let detail = text.trim_start_matches("Failed to deserialize query string: ");
                ApiError::bad(
                    "invalid_query",
                    format!("the query: {}", dyad_runner::plain_wording(detail)),
                )
            })
    }
}

/// A run id from the path.
pub fn run_id(text: &str) -> Result<i64, ApiError> {
    text.parse::<i64>().ok().filter(|id| *id > 0).ok_or_else(|| {
        ApiError::bad(
            "invalid_run_id",
            format!("run id {text:?} is not a run id: use a positive integer (GET /api/v1/runs lists them)"),
        )
    })
}

/// `limit` (1..=max, `default` when absent) and `offset` (0 or more).
pub fn page(limit: Option<i64>, offset: Option<i64>, (default, max): (i64, i64)) -> Result<Page, ApiError> {
    let limit = limit.unwrap_or(default);
    if !(1..=max).contains(&limit) {
        return Err(ApiError::bad(
            "invalid_pagination",
            format!("limit = {limit}: use 1..={max}"),
        ));
    }
    let offset = offset.unwrap_or(0);
    if !(0..=i64::from(i32::MAX)).contains(&offset) {
        return Err(ApiError::bad(
            "invalid_pagination",
            format!("offset = {offset}: use 0 or more (the `next_offset` of the previous page)"),
        ));
    }
    Ok(Page { limit, offset })
}

/// The `next_offset` of a page: where the next page starts, or `None` after the last.
pub fn next_offset(page: Page, returned: usize, total: i64) -> Option<i64> {
    let next = page.offset + returned as i64;
    (returned > 0 && next < total).then_some(next)
}
