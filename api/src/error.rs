//! The API's one error type. Every failure becomes `{"error_code": "...", "message": "..."}`
//! with the status that fits; the message names the parameter or field and the fix.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use dyad_store::StoreError;

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// Malformed or out-of-range input; `code` says which kind (`invalid_json`, ...).
    #[error("{message}")]
    BadRequest { code: &'static str, message: String },
    #[error("{0}")]
    Unauthorized(String),
    /// No token is configured: the server refuses every write.
    #[error("{0}")]
    WritesDisabled(String),
    #[error("{message}")]
    NotFound { code: &'static str, message: String },
    #[error("{0}")]
    MethodNotAllowed(String),
    /// The request is well-formed but the resource's state forbids it.
    #[error("{message}")]
    Conflict { code: &'static str, message: String },
    #[error("{0}")]
    PayloadTooLarge(String),
    #[error("{0}")]
    UnsupportedMediaType(String),
    #[error("database: {0}")]
    Store(#[from] StoreError),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: std::net::SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Internal(String),
    /// The server could not do what was asked for a reason of its own (a tool it runs failed),
    /// not the request's: a 500 that says which and why.
    #[error("{message}")]
    ServerFailed { code: &'static str, message: String },
}

impl ApiError {
    pub fn bad(code: &'static str, message: impl Into<String>) -> ApiError {
        ApiError::BadRequest {
            code,
            message: message.into(),
        }
    }

    pub fn not_found(code: &'static str, message: impl Into<String>) -> ApiError {
        ApiError::NotFound {
            code,
            message: message.into(),
        }
    }

    pub fn conflict(code: &'static str, message: impl Into<String>) -> ApiError {
        ApiError::Conflict {
            code,
            message: message.into(),
        }
    }

    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::BadRequest { .. } => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized(_) => StatusCode::UNAUTHORIZED,
            ApiError::WritesDisabled(_) => StatusCode::FORBIDDEN,
            ApiError::NotFound { .. } => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed(_) => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Conflict { .. } => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Store(_)
            | ApiError::Internal(_)
            | ApiError::Listen { .. }
            | ApiError::ServerFailed { .. } => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    pub fn code(&self) -> &'static str {
        match self {
            ApiError::BadRequest { code, .. }
            | ApiError::NotFound { code, .. }
            | ApiError::Conflict { code, .. }
            | ApiError::ServerFailed { code, .. } => code,
            ApiError::Unauthorized(_) => "unauthorized",
            ApiError::WritesDisabled(_) => "writes_disabled",
            ApiError::MethodNotAllowed(_) => "method_not_allowed",
            ApiError::PayloadTooLarge(_) => "body_too_large",
            ApiError::UnsupportedMediaType(_) => "unsupported_media_type",
            ApiError::Store(_) => "store_error",
            ApiError::Internal(_) | ApiError::Listen { .. } => "internal_error",
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = axum::Json(serde_json::json!({
            "error_code": self.code(),
            "message": self.to_string(),
        }));
        let mut response = (self.status(), body).into_response();
        if matches!(self, ApiError::Unauthorized(_)) {
            response.headers_mut().insert(
                axum::http::header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer"),
            );
        }
        response
    }
}

/// A rejection of axum's body extractors, keeping its status (413 for a body over the limit).
/// What is wrong with a JSON body, in one wording for every route: `the JSON body: ` and
/// serde's words said plainly (`dyad_runner::plain_wording`), the position last.
pub fn json_wording(detail: &str) -> String {
    let d = detail
        .trim_start_matches("Failed to deserialize the JSON body into the target type: ")
        .trim_start_matches("Failed to parse the request body as JSON: ");
    match d.rsplit_once(" at line ") {
        Some((what, at)) => format!(
            "the JSON body: {} (at line {})",
            dyad_runner::plain_wording(what),
            at.replace(" column ", ", column ")
        ),
        None => format!("the JSON body: {}", dyad_runner::plain_wording(d)),
    }
}

pub fn from_body_rejection(status: StatusCode, text: String) -> ApiError {
    match status {
        StatusCode::PAYLOAD_TOO_LARGE => ApiError::PayloadTooLarge(format!(
            "the request body is over the server's limit ({text}); send a smaller body"
        )),
        StatusCode::UNSUPPORTED_MEDIA_TYPE => {
            ApiError::UnsupportedMediaType(format!("{text}; send `Content-Type: application/json`"))
        }
        _ => ApiError::bad("invalid_body", text),
    }
}
