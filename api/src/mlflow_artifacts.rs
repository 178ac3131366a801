//! MLflow's proxied artifact routes (`/api/2.0/mlflow-artifacts/artifacts`), so that
//! `MlflowClient.list_artifacts` and `download_artifacts` read a run's artifacts. A run's
//! `artifact_uri` is `mlflow-artifacts:/runs/<id>`, which the client resolves against its
//! tracking URI; below it each job with an artifact is a folder (`lstm_PT3/`, `package/`) holding
//! that artifact's files. Listing and download go through the same checks as `/api/v1/artifacts`.

use crate::artifacts::{folder, serve_file};
use crate::error::ApiError;
use crate::mlflow::missing;
use crate::state::{ApiConfig, AppState};
use crate::tarball;
use axum::extract::{Path, Request, State};
use axum::response::Response;
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// The artifact root of run `id` as its MLflow view names it.
pub fn artifact_uri(id: i64) -> String {
    format!("mlflow-artifacts:/runs/{id}")
}

/// `runs/<id>[/<job>[/<rest>]]`: the run, the job and the path inside its artifact.
fn split(path: &str) -> Result<(i64, Option<&str>, &str), ApiError> {
    let path = path.trim_matches('/');
    let bad = || {
        missing(format!(
            "artifact path {path:?}: use runs/<run id>/<job>/<file> (a run's artifact_uri is mlflow-artifacts:/runs/<run id>)"
        ))
    };
    let rest = path.strip_prefix("runs/").ok_or_else(bad)?;
    let mut parts = rest.splitn(3, '/');
    let id: i64 = parts.next().and_then(|i| i.parse().ok()).ok_or_else(bad)?;
    let job = parts.next().filter(|j| !j.is_empty());
    let inner = parts.next().unwrap_or("");
    if inner.split('/').any(|c| c == ".." || c == ".") {
        return Err(bad());
    }
    Ok((id, job, inner))
}

/// The artifact hash of each job of run `id` that made one.
fn job_hashes(c: &ApiConfig, id: i64) -> Result<BTreeMap<String, String>, ApiError> {
    crate::runs::existing(c, id)?;
    Ok(c.store
        .run_artifacts_by_job(id)?
        .into_iter()
        .map(|a| (a.job, a.hash))
        .collect())
}

fn hash_of(c: &ApiConfig, id: i64, job: &str) -> Result<String, ApiError> {
    job_hashes(c, id)?.remove(job).ok_or_else(|| {
        missing(format!(
            "run {id} has no artifact of a job {job:?} (list runs/{id} to see its jobs)"
        ))
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    path: Option<String>,
}

/// The entries directly below `path`: `{"files": [{"path", "is_dir", "file_size"}]}`, names
/// relative to `path`, as MLflow's server answers.
pub async fn list(
    State(s): State<AppState>,
    crate::extract::Query(q): crate::extract::Query<ListQuery>,
) -> Result<Json<Value>, ApiError> {
    let path = q.path.unwrap_or_default();
    s.db(move |c| {
        let (id, job, inner) = split(&path)?;
        let Some(job) = job else {
            let files: Vec<Value> = job_hashes(c, id)?
                .into_keys()
                .map(|job| json!({"path": job, "is_dir": true}))
                .collect();
            return Ok(Json(json!({"files": files})));
        };
        let dir = folder(c, &hash_of(c, id, job)?)?;
        let all = tarball::files(&dir)
            .map_err(|e| ApiError::Internal(format!("listing {}: {e}", dir.display())))?;
        // Children of `inner`: a file directly in it, or the first folder on the way to one.
        let mut children: BTreeMap<String, Option<u64>> = BTreeMap::new();
        for (rel, bytes) in all {
            let rel = rel.to_string_lossy().into_owned();
            let below = if inner.is_empty() {
                Some(rel.as_str())
            } else {
                rel.strip_prefix(inner).and_then(|r| r.strip_prefix('/'))
            };
            let Some(below) = below else { continue };
            match below.split_once('/') {
                Some((dir, _)) => children.insert(dir.to_string(), None),
                None => children.insert(below.to_string(), Some(bytes)),
            };
        }
        let files: Vec<Value> = children
            .into_iter()
            .map(|(name, bytes)| match bytes {
                Some(b) => json!({"path": name, "is_dir": false, "file_size": b}),
                None => json!({"path": name, "is_dir": true}),
            })
            .collect();
        Ok(Json(json!({"files": files})))
    })
    .await
}

/// One file: `runs/<id>/<job>/<file>`.
pub async fn download(
    State(s): State<AppState>,
    Path(path): Path<String>,
    req: Request,
) -> Result<Response, ApiError> {
    let (hash, inner) = {
        let path = path.clone();
        s.db(move |c| {
            let (id, job, inner) = split(&path)?;
            let job = job
                .ok_or_else(|| missing(format!("{path:?} is a folder: list it, then download its files")))?;
            Ok((hash_of(c, id, job)?, inner.to_string()))
        })
        .await?
    };
    serve_file(&s, hash, inner, req).await
}

#[cfg(test)]
mod tests {
    use super::split;

    #[test]
    fn paths_name_a_run_a_job_and_a_file_inside_it() {
        assert_eq!(split("runs/7").unwrap(), (7, None, ""));
        assert_eq!(split("runs/7/package").unwrap(), (7, Some("package"), ""));
        assert_eq!(
            split("/runs/7/package/bundle/golden.json").unwrap(),
            (7, Some("package"), "bundle/golden.json")
        );
        for bad in ["", "7", "runs/x", "runs/7/package/../../etc", "other/7"] {
            assert!(split(bad).is_err(), "{bad}");
        }
    }
}
