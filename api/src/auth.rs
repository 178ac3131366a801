//! Bearer-token authentication. Writes (every method but GET and HEAD, bar MLflow's search
//! POSTs) always need a token;
//! reads need one only when the server listens beyond loopback. With no token configured, the
//! server refuses every write outright. `/healthz` is always open, for probes. A read may also
//! carry the token as the `dyad_token` cookie, which the dashboard sets from the token typed in
//! it, so a browser can load pages; a write needs the header (a cookie rides along with any
//! request another site makes a browser send, a header does not).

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
        .map(|(_, token)| token.trim().to_string())
        .or_else(|| read.then(|| cookie_token(req)).flatten());
    let Some(presented) = presented.as_deref() else {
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

/// The `dyad_token` cookie's value, percent-decoded (the dashboard writes it with
/// `encodeURIComponent`).
fn cookie_token(req: &Request) -> Option<String> {
    let cookies = req.headers().get_all(header::COOKIE);
    let value = cookies
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(name, _)| *name == "dyad_token")
        .map(|(_, v)| v)?;
    percent_decoded(value).filter(|t| !t.is_empty())
}

fn percent_decoded(v: &str) -> Option<String> {
    let bytes = v.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::percent_decoded;

    #[test]
    fn cookie_values_are_percent_decoded() {
        assert_eq!(percent_decoded("a%2Bb%3D").as_deref(), Some("a+b="));
        assert_eq!(percent_decoded("plain").as_deref(), Some("plain"));
        assert_eq!(percent_decoded("bad%2"), None);
    }
}
