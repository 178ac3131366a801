//! Bearer-token authentication. Writes (every method but GET and HEAD, bar MLflow's search
//! POSTs) always need a token;
//! reads need one only when the server listens beyond loopback. With no token configured, the
//! server refuses every write outright. `/healthz` is always open, for probes.

use crate::error::ApiError;
use crate::state::{AppState, Caller};
use axum::extract::{Request, State};
use axum::http::{header, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

pub async fn layer(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    // MLflow's client sends its searches as POSTs: reads all the same.
    let mlflow_search =
        req.uri().path().starts_with("/api/2.0/mlflow/") && req.uri().path().ends_with("/search");
    let read = matches!(*req.method(), Method::GET | Method::HEAD) || mlflow_search;
    if req.uri().path() == "/healthz" || (read && !state.reads_need_token) {
        return next.run(req).await;
    }
    match authenticate(&state, &req, read) {
        Ok(caller) => {
            req.extensions_mut().insert(caller);
            next.run(req).await
        }
        Err(e) => e.into_response(),
    }
}

fn authenticate(state: &AppState, req: &Request, read: bool) -> Result<Caller, ApiError> {
    if state.tokens.is_empty() {
        return Err(ApiError::WritesDisabled(if read {
            "this server needs a token for reads but has none configured: start it with DYAD_API_TOKEN set"
                .into()
        } else {
            "this server has no API token configured, so it accepts no writes: start it with DYAD_API_TOKEN set (or a [tokens] table in --config)".into()
        }));
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().split_once(' '))
        // The scheme's name is case-insensitive (RFC 9110, 11.1): `bearer` is `Bearer`.
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .map(|(_, token)| token.trim());
    let Some(presented) = presented else {
        return Err(ApiError::Unauthorized(
            "this request needs `Authorization: Bearer <token>` (the server's DYAD_API_TOKEN)".into(),
        ));
    };
    state
        .tokens
        .name_of(presented)
        .map(|name| Caller(name.to_string()))
        .ok_or_else(|| ApiError::Unauthorized("the bearer token is not one this server accepts".into()))
}
