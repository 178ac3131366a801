//! Artifacts: the listing of a run's artifact folders with their files, one file with its
//! content type (plots open in a browser), and a whole folder as a tar.

use crate::error::ApiError;
use crate::extract::run_id;
use crate::runs::existing;
use crate::state::{ApiConfig, AppState};
use crate::tarball;
use axum::extract::{Path, Request, State};
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use dyad_store::JobArtifact;
use serde_json::{json, Value};
use std::path::{Component, PathBuf};
use tower::ServiceExt;

/// Artifacts are our own outputs, but an SVG served inline could still carry script: forbid it
/// all, keeping inline styles and embedded images, and stop browsers from sniffing types.
const ARTIFACT_CSP: &str = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; sandbox";

fn check_hash(hash: &str) -> Result<(), ApiError> {
    if hash.len() == 64
        && hash
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        Ok(())
    } else {
        Err(ApiError::bad(
            "invalid_hash",
            format!("artifact {hash:?}: use the 64 lowercase hex digits of an artifact hash (GET /api/v1/runs/RUN/artifacts lists them)"),
        ))
    }
}

/// The folder of an artifact: the server's own artifact store first (content-addressed, so the
/// same hash is the same content wherever the runner wrote it), else the path the runner recorded.
pub fn folder(c: &ApiConfig, hash: &str) -> Result<PathBuf, ApiError> {
    check_hash(hash)?;
    let row = c.store.artifact_row(hash)?.ok_or_else(|| {
        ApiError::not_found(
            "artifact_not_found",
            format!("artifact {hash} is not in the store"),
        )
    })?;
    let local = c.artifacts.join("objects").join(hash);
    let recorded = PathBuf::from(&row.path);
    [local, recorded].into_iter().find(|p| p.is_dir()).ok_or_else(|| {
        ApiError::not_found(
            "artifact_missing",
            format!(
                "artifact {hash} is recorded but its folder is gone from {}",
                c.artifacts.display()
            ),
        )
    })
}

fn content_type(path: &std::path::Path) -> String {
    mime_guess::from_path(path)
        .first_or_octet_stream()
        .essence_str()
        .to_string()
}

/// An artifact of a run with the files of its folder (path inside it, bytes); no files when
/// its folder is gone.
pub(crate) struct RunArtifact {
    pub row: JobArtifact,
    pub files: Vec<(String, u64)>,
}

impl RunArtifact {
    /// The job's fold as a name: `PT3`, `all` (a fold recorded as a number names nothing).
    pub fn fold(&self) -> Option<String> {
        self.row
            .fold
            .as_deref()
            .and_then(|f| serde_json::from_str::<Value>(f).ok())
            .and_then(|f| f.as_str().map(str::to_string))
    }

    /// Where file `rel` of this artifact is served.
    pub fn url(&self, rel: &str) -> String {
        format!("/api/v1/artifacts/{}/{rel}", self.row.hash)
    }
}

/// Every artifact of run `id`, by job, with its files (none for a run that does not exist: the
/// caller has checked that it does).
pub(crate) fn run_artifacts(c: &ApiConfig, id: i64) -> Result<Vec<RunArtifact>, ApiError> {
    let mut out = Vec::new();
    for row in c.store.run_artifacts_by_job(id)? {
        let files = match folder(c, &row.hash) {
            Ok(dir) => tarball::files(&dir)
                .map_err(|e| ApiError::Internal(format!("listing artifact {}: {e}", row.hash)))?
                .into_iter()
                .map(|(rel, bytes)| (rel.to_string_lossy().into_owned(), bytes))
                .collect(),
            Err(_) => vec![],
        };
        out.push(RunArtifact { row, files });
    }
    Ok(out)
}

pub async fn list(State(s): State<AppState>, Path(id): Path<String>) -> Result<Json<Value>, ApiError> {
    let id = run_id(&id)?;
    let artifacts = s
        .db(move |c| {
            existing(c, id)?;
            run_artifacts(c, id)
        })
        .await?;
    let out: Vec<Value> = artifacts
        .iter()
        .map(|a| {
            let files: Vec<Value> = a
                .files
                .iter()
                .map(|(rel, bytes)| {
                    json!({
                        "path": rel,
                        "bytes": bytes,
                        "content_type": content_type(std::path::Path::new(rel)),
                        "url": a.url(rel),
                    })
                })
                .collect();
            json!({
                "hash": a.row.hash,
                "job": a.row.job,
                "fold": a.fold(),
                "kind": a.row.kind,
                "bytes": a.row.bytes,
                "tar_url": format!("/api/v1/artifacts/{}", a.row.hash),
                "files": files,
            })
        })
        .collect();
    Ok(Json(json!({"run": id, "artifacts": out})))
}

/// The whole folder as a tar (`<hash>/...`).
pub async fn tar(State(s): State<AppState>, Path(hash): Path<String>) -> Result<Response, ApiError> {
    let dir = {
        let hash = hash.clone();
        s.db(move |c| folder(c, &hash)).await?
    };
    Ok(tarball::response(dir, hash.clone(), &format!("{hash}.tar")))
}

/// One file of an artifact, with its content type, conditional and range requests.
pub async fn file(
    State(s): State<AppState>,
    Path((hash, rel)): Path<(String, String)>,
    req: Request,
) -> Result<Response, ApiError> {
    serve_file(&s, hash, rel, req).await
}

/// File `rel` of artifact `hash` (never outside it), with its content type, conditional and
/// range requests, as `req` asks.
pub(crate) async fn serve_file(
    s: &AppState,
    hash: String,
    rel: String,
    req: Request,
) -> Result<Response, ApiError> {
    let rel_path = PathBuf::from(&rel);
    if rel.is_empty() || !rel_path.components().all(|c| matches!(c, Component::Normal(_))) {
        return Err(ApiError::bad(
            "invalid_path",
            format!("file {rel:?}: use a path inside the artifact as listed, without `..`"),
        ));
    }
    let path = s
        .db(move |c| {
            let dir = folder(c, &hash)?;
            let path = dir.join(&rel_path);
            // A symlink inside the artifact must not lead out of it.
            let inside = match (dir.canonicalize(), path.canonicalize()) {
                (Ok(d), Ok(p)) => p.starts_with(d) && p.is_file(),
                _ => false,
            };
            if !inside {
                return Err(ApiError::not_found(
                    "file_not_found",
                    format!("artifact {hash} has no file {rel:?} (GET /api/v1/runs/RUN/artifacts lists its files)"),
                ));
            }
            Ok(path)
        })
        .await?;
    let mime = content_type(&path);
    let mut response = tower_http::services::ServeFile::new_with_mime(
        &path,
        &mime.parse().unwrap_or(mime_guess::mime::APPLICATION_OCTET_STREAM),
    )
    .oneshot(req)
    .await
    .map_err(|e| ApiError::Internal(format!("reading {}: {e}", path.display())))?
    .into_response();
    let h = response.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(ARTIFACT_CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    Ok(response)
}
