//! The HTTP API over the store and the queue (axum + tokio): queue experiments and follow their
//! runs, read metrics and the rMSE table, compare two runs, download artifacts, and keep the
//! registry of robot models; MLflow's read API for MLflow's own client. `dyad serve` starts it
//! next to the queue workers.
//!
//! The store is blocking, so handlers reach it on tokio's blocking threads ([`AppState::db`]).
//! The golden-vector check of a bundle needs libtorch, which this crate must not link: the
//! binary hands one in ([`BundleTools`]).

mod artifacts;
mod auth;
mod child_tools;
mod compare;
mod dashboard;
mod error;
mod extract;
mod manifest;
mod metrics;
mod mlflow;
mod mlflow_artifacts;
mod mlflow_filter;
mod mlflow_latest;
mod mlflow_registry;
mod mlflow_views;
mod mlflow_write;
mod models;
mod openapi;
mod openapi_schemas;
mod runs;
mod state;
mod submit;
mod sweeps;
mod table;
mod table_cache;
mod tarball;
mod tokens_config;

pub use child_tools::DyadBinary;
pub use error::ApiError;
pub use mlflow_views::RunViews;
pub use openapi::document as openapi_document;
pub use state::{ApiConfig, AppState, BundleTools, Caller, Tokens};
pub use submit::data_root;
pub use table_cache::TableCache;
pub use tokens_config::tokens_from;

use axum::extract::{DefaultBodyLimit, State};
use axum::routing::{get, post};
use axum::{middleware, Json, Router};
use std::net::SocketAddr;

async fn health(State(s): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    let build = s.build.clone();
    let runs = s
        .db(|c| {
            Ok(c.store
                .runs_page(&Default::default(), dyad_store::Page { limit: 1, offset: 0 })?
                .1)
        })
        .await?;
    Ok(Json(serde_json::json!({
        "status": "ok",
        "runs": runs,
        "dyad_version": build.dyad_version,
        "git_commit": build.git_commit,
    })))
}

async fn no_route(uri: axum::http::Uri) -> ApiError {
    // MLflow's clients read MLflow's code for an endpoint a server lacks.
    let path = uri.path();
    let code = if path.starts_with("/api/2.0/mlflow") || path.starts_with("/api/3.0/mlflow") {
        "ENDPOINT_NOT_FOUND"
    } else {
        "route_not_found"
    };
    ApiError::not_found(
        code,
        format!("no endpoint {}: /api/v1/openapi.json lists them", uri.path()),
    )
}

async fn wrong_method(method: axum::http::Method, uri: axum::http::Uri) -> ApiError {
    ApiError::MethodNotAllowed(format!(
        "{method} is not allowed on {}: /api/v1/openapi.json lists the methods",
        uri.path()
    ))
}

/// A body declared larger than the limit is refused before any of it is read, so a client
/// waiting on `Expect: 100-continue` never sends it; a body without a declared length is cut
/// off by the extractors at the same limit.
async fn declared_size(
    State(s): State<AppState>,
    req: axum::extract::Request,
    next: middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let declared = req
        .headers()
        .get(axum::http::header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    match declared {
        Some(n) if n > s.max_body_bytes as u64 => ApiError::PayloadTooLarge(format!(
            "the request body is {n} bytes, over the server's limit of {} bytes; send a smaller body",
            s.max_body_bytes
        ))
        .into_response(),
        _ => next.run(req).await,
    }
}

/// A handler that panicked answers 500 in the API's error shape; the connection survives.
fn panicked(_: Box<dyn std::any::Any + Send>) -> axum::response::Response {
    use axum::response::IntoResponse;
    ApiError::Internal("the server hit a bug handling this request".into()).into_response()
}

pub fn router(state: AppState) -> Router {
    let limit = state.max_body_bytes;
    Router::new()
        .merge(dashboard::routes())
        .route("/healthz", get(health))
        .route("/api/v1/openapi.json", get(openapi::get))
        .route("/api/v1/runs", get(runs::list).post(runs::create))
        .route("/api/v1/runs/{id}", get(runs::get))
        .route("/api/v1/runs/{id}/cancel", post(runs::cancel))
        .route("/api/v1/runs/{id}/metrics", get(metrics::list))
        .route("/api/v1/runs/{id}/table", get(table::get))
        .route("/api/v1/runs/{id}/closed-loop", get(table::closed_loop))
        .route("/api/v1/runs/{id}/artifacts", get(artifacts::list))
        .route("/api/v1/compare", get(compare::get))
        .route("/api/v1/sweeps", get(sweeps::list))
        .route("/api/v1/sweeps/{id}", get(sweeps::get))
        .route("/api/v1/sweeps/{id}/cancel", post(sweeps::cancel))
        .route("/api/v1/artifacts/{hash}", get(artifacts::tar))
        .route("/api/v1/artifacts/{hash}/{*path}", get(artifacts::file))
        .route("/api/v1/models", get(models::list).post(models::register))
        .route("/api/v1/models/{name}", get(models::get))
        .route("/api/v1/models/{name}/deployments", get(models::deployments))
        .route(
            "/api/v1/models/{name}/aliases/{alias}",
            get(models::get_alias).put(models::set_alias),
        )
        .route(
            "/api/v1/models/{name}/aliases/{alias}/bundle",
            get(models::bundle),
        )
        .route(
            "/api/2.0/mlflow/experiments/search",
            get(mlflow::search_experiments).post(mlflow::search_experiments),
        )
        .route("/api/2.0/mlflow/experiments/get", get(mlflow::get_experiment))
        .route(
            "/api/2.0/mlflow/experiments/get-by-name",
            get(mlflow::get_experiment),
        )
        .route(
            "/api/2.0/mlflow/runs/search",
            get(mlflow::search_runs).post(mlflow::search_runs),
        )
        .route("/api/2.0/mlflow/runs/get", get(mlflow::get_run))
        .route("/api/2.0/mlflow/runs/set-tag", post(mlflow_write::set_tag))
        .route("/api/2.0/mlflow/runs/delete-tag", post(mlflow_write::delete_tag))
        .route("/api/2.0/mlflow/runs/delete", post(mlflow_write::delete_run))
        .route("/api/2.0/mlflow/runs/restore", post(mlflow_write::restore_run))
        .route("/api/2.0/mlflow/metrics/get-history", get(mlflow::metric_history))
        .route(
            "/api/2.0/mlflow/registered-models/get",
            get(mlflow_registry::get_registered_model),
        )
        .route(
            "/api/2.0/mlflow/registered-models/alias",
            get(mlflow_registry::get_model_version_by_alias),
        )
        .route(
            "/api/2.0/mlflow/model-versions/get",
            get(mlflow_registry::get_model_version),
        )
        .route(
            "/api/2.0/mlflow/logged-models/search",
            post(mlflow_registry::search_logged_models),
        )
        .route(
            "/api/2.0/mlflow/model-versions/search",
            get(mlflow_registry::search_model_versions),
        )
        .route("/api/2.0/mlflow-artifacts/artifacts", get(mlflow_artifacts::list))
        .route(
            "/api/2.0/mlflow-artifacts/artifacts/{*path}",
            get(mlflow_artifacts::download),
        )
        // Only on the routes: a path that does not exist answers 404 with or without a token,
        // and so says nothing a token would be needed to learn.
        .route_layer(middleware::from_fn_with_state(state.clone(), auth::layer))
        .fallback(no_route)
        .method_not_allowed_fallback(wrong_method)
        .layer(middleware::from_fn_with_state(state.clone(), declared_size))
        .layer(DefaultBodyLimit::max(limit))
        .layer(tower_http::catch_panic::CatchPanicLayer::custom(panicked))
        .with_state(state)
}

/// Listens on `addr`, tells `on_bound` the address it got (port 0 picks a free one), and serves
/// until SIGINT or SIGTERM.
pub fn serve(config: ApiConfig, addr: SocketAddr, on_bound: impl FnOnce(SocketAddr)) -> Result<(), ApiError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|source| ApiError::Listen { addr, source })?;
    // The store owns a runtime, which may not be dropped inside this one: the state outlives it.
    let state = AppState::new(config);
    let app = router(state.clone());
    let served = rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|source| ApiError::Listen { addr, source })?;
        let bound = listener
            .local_addr()
            .map_err(|source| ApiError::Listen { addr, source })?;
        on_bound(bound);
        axum::serve(listener, app)
            .with_graceful_shutdown(shutdown())
            .await
            .map_err(|source| ApiError::Listen { addr: bound, source })
    });
    drop(rt);
    drop(state);
    served
}

async fn shutdown() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term => {}
    }
}

#[cfg(test)]
mod tests;
