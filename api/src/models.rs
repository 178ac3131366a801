//! The model registry over HTTP: register a run's robot bundle under a name (the next
//! version), point an alias (`robot`) at a version (which builds its robot package), download
//! the alias's package as a tar (a read never builds anything), and
//! list every alias change. Registration refuses a bundle whose manifest the bundle format
//! refuses; promotion checks the manifest and the golden vectors again, on the files as they
//! are now, and refuses a bundle that fails either.

use crate::artifacts::folder;
use crate::error::ApiError;
use crate::extract::Json;
use crate::manifest;
use crate::runs::existing;
use crate::state::{ApiConfig, AppState, Caller};
use crate::tarball;
use axum::extract::{Path, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use dyad_store::{DeploymentRow, GoldenCheck, ModelVersionRow, NewVersion};
use serde::Deserialize;
use serde_json::{json, Value};

pub(crate) fn check_name(what: &str, name: &str) -> Result<(), ApiError> {
    let ok = (1..=64).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c));
    if ok {
        Ok(())
    } else {
        Err(ApiError::bad(
            "invalid_name",
            format!("{what} {name:?}: use 1 to 64 letters, digits, '-' and '_'"),
        ))
    }
}

/// The version's row, and what its bundle's manifest says (read from disk each time: the
/// store keeps no copy).
fn version_json(c: &ApiConfig, v: &ModelVersionRow) -> Value {
    let (manifest, manifest_error) = manifest::view(c, &v.artifact_hash);
    json!({
        "name": v.model,
        "version": v.version,
        "run": v.run_id,
        "artifact_hash": v.artifact_hash,
        "registered_by": v.registered_by,
        "created_at": v.created_at,
        "golden": {
            "passed": v.golden_passed,
            "max_abs_diff": v.golden_max_abs_diff,
            "message": v.golden_message,
            "checked_at": v.golden_checked_at,
        },
        "manifest": manifest,
        "manifest_error": manifest_error,
    })
}

fn deployment_json(d: &DeploymentRow) -> Value {
    json!({
        "id": d.id,
        "model": d.model,
        "alias": d.alias,
        "from_version": d.from_version,
        "to_version": d.to_version,
        "actor": d.actor,
        "at": d.at,
    })
}

fn unknown_model(name: &str) -> ApiError {
    ApiError::not_found(
        "model_not_found",
        format!("no model named {name:?} (POST /api/v1/models registers one)"),
    )
}

/// The golden check of a bundle folder; a check that cannot run at all is the server's fault.
fn golden(c: &ApiConfig, hash: &str) -> Result<GoldenCheck, ApiError> {
    let dir = folder(c, hash)?;
    c.verifier
        .verify(&dir)
        .map_err(|e| ApiError::Internal(format!("could not run the golden-vector check: {e}")))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Register {
    name: String,
    run: i64,
}

pub async fn register(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    Json(body): Json<Register>,
) -> Result<Response, ApiError> {
    check_name("name", &body.name)?;
    let (json, v) = s
        .work(move |c| {
            existing(c, body.run)?;
            let bundle = c.store.run_bundle(body.run)?.ok_or_else(|| {
                ApiError::conflict(
                    "no_bundle",
                    format!(
                        "run {} has no robot bundle: its experiment needs a [package] table and its package job must succeed",
                        body.run
                    ),
                )
            })?;
            manifest::checked(c, &bundle.hash, &format!("of run {} cannot be registered", body.run))?;
            let check = golden(c, &bundle.hash)?;
            let v = c.store.register_version(&NewVersion {
                model: &body.name,
                run: body.run,
                artifact_hash: &bundle.hash,
                registered_by: &caller.0,
                golden: &check,
            })?;
            Ok((version_json(c, &v), v))
        })
        .await?;
    let location = format!("/api/v1/models/{}/versions/{}", v.model, v.version);
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        axum::Json(json),
    )
        .into_response())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetAlias {
    version: i64,
}

pub async fn set_alias(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    Path((name, alias)): Path<(String, String)>,
    Json(body): Json<SetAlias>,
) -> Result<axum::Json<Value>, ApiError> {
    check_name("model", &name)?;
    check_name("alias", &alias)?;
    s.work(move |c| {
        c.store.model(&name)?.ok_or_else(|| unknown_model(&name))?;
        let v = c.store.model_version(&name, body.version)?.ok_or_else(|| {
            ApiError::not_found(
                "version_not_found",
                format!("model {name:?} has no version {} (GET /api/v1/models/{name} lists them)", body.version),
            )
        })?;
        manifest::checked(
            c,
            &v.artifact_hash,
            &format!("of model {name:?} version {} cannot become `{alias}`", v.version),
        )?;
        let check = golden(c, &v.artifact_hash)?;
        c.store.record_golden(v.id, &check)?;
        if !check.passed {
            return Err(ApiError::conflict(
                "golden_mismatch",
                format!(
                    "model {name:?} version {} cannot become `{alias}`: its golden vectors do not reproduce ({})",
                    v.version, check.message
                ),
            ));
        }
        // The robot package is built now, by the token holder, so that a download (a read,
        // open to anyone on loopback) only ever serves what exists.
        robot_package(c, &v.artifact_hash, &folder(c, &v.artifact_hash)?)?;
        let d = c.store.set_alias(&v, &alias, &caller.0)?;
        let v = c.store.model_version(&name, v.version)?.unwrap_or(v);
        Ok(axum::Json(json!({"deployment": deployment_json(&d), "version": version_json(c, &v)})))
    })
    .await
}

pub async fn list(State(s): State<AppState>) -> Result<axum::Json<Value>, ApiError> {
    s.db(|c| Ok(axum::Json(json!({"models": models_json(c)?})))).await
}

pub async fn get(State(s): State<AppState>, Path(name): Path<String>) -> Result<axum::Json<Value>, ApiError> {
    check_name("model", &name)?;
    s.db(move |c| model_json(c, &name).map(axum::Json)).await
}

/// Model `name` as `GET /api/v1/models/{name}` answers it: its versions (each with its golden
/// check and manifest) and its aliases.
pub(crate) fn model_json(c: &ApiConfig, name: &str) -> Result<Value, ApiError> {
    let m = c.store.model(name)?.ok_or_else(|| unknown_model(name))?;
    let versions: Vec<Value> = c
        .store
        .model_versions(name)?
        .iter()
        .map(|v| version_json(c, v))
        .collect();
    let aliases: serde_json::Map<String, Value> = c
        .store
        .aliases(name)?
        .into_iter()
        .map(|(a, v)| (a, json!(v)))
        .collect();
    Ok(json!({
        "name": m.name,
        "created_at": m.created_at,
        "versions": versions,
        "aliases": aliases,
    }))
}

/// Every alias change of model `name`, oldest first, as `GET .../deployments` lists them.
pub(crate) fn deployments_json(c: &ApiConfig, name: &str) -> Result<Vec<Value>, ApiError> {
    c.store.model(name)?.ok_or_else(|| unknown_model(name))?;
    Ok(c.store.deployments(name)?.iter().map(deployment_json).collect())
}

/// Every model as `GET /api/v1/models` lists them.
pub(crate) fn models_json(c: &ApiConfig) -> Result<Vec<Value>, ApiError> {
    Ok(c.store
        .models()?
        .iter()
        .map(|m| json!({"name": m.name, "created_at": m.created_at, "versions": m.versions, "latest_version": m.latest_version}))
        .collect())
}

pub async fn deployments(
    State(s): State<AppState>,
    Path(name): Path<String>,
) -> Result<axum::Json<Value>, ApiError> {
    check_name("model", &name)?;
    s.db(move |c| {
        let log = deployments_json(c, &name)?;
        Ok(axum::Json(json!({"model": name, "deployments": log})))
    })
    .await
}

fn aliased(c: &ApiConfig, name: &str, alias: &str) -> Result<ModelVersionRow, ApiError> {
    check_name("model", name)?;
    check_name("alias", alias)?;
    c.store.model(name)?.ok_or_else(|| unknown_model(name))?;
    c.store.alias_version(name, alias)?.ok_or_else(|| {
        ApiError::not_found(
            "alias_not_found",
            format!(
                "model {name:?} has no alias `{alias}` (PUT /api/v1/models/{name}/aliases/{alias} sets it)"
            ),
        )
    })
}

pub async fn get_alias(
    State(s): State<AppState>,
    Path((name, alias)): Path<(String, String)>,
) -> Result<axum::Json<Value>, ApiError> {
    s.db(move |c| Ok(axum::Json(version_json(c, &aliased(c, &name, &alias)?))))
        .await
}

/// Where the robot package of a bundle lives.
fn package_dir(c: &ApiConfig, hash: &str) -> std::path::PathBuf {
    c.artifacts.join("packages").join(hash)
}

/// The robot package of a bundle, built when an alias is set to its version, into
/// `ARTIFACTS/packages/<hash>` (the packager builds under a temporary name and renames, so two
/// promotions at once leave one whole package), and reused after.
fn robot_package(
    c: &ApiConfig,
    hash: &str,
    bundle: &std::path::Path,
) -> Result<std::path::PathBuf, ApiError> {
    let dir = package_dir(c, hash);
    if dir.is_dir() {
        return Ok(dir);
    }
    let parent = c.artifacts.join("packages");
    std::fs::create_dir_all(&parent)
        .map_err(|e| ApiError::Internal(format!("creating {}: {e}", parent.display())))?;
    match c.verifier.package(bundle, &dir) {
        Ok(()) => Ok(dir),
        Err(_) if dir.is_dir() => Ok(dir),
        // The version passed its golden check when it was registered: a package that cannot be
        // built now is the server's failure (its dyad-node, its disk), not the request's.
        Err(e) => Err(ApiError::ServerFailed {
            code: "package_failed",
            message: format!("the server could not build the robot package for bundle {hash}: {e}"),
        }),
    }
}

/// The aliased version's robot package (built when the alias was set; a GET never builds) as
/// `<name>-v<version>.tar`, entries under
/// `<name>-v<version>/`: `bundle/` (model.pt, manifest.json, golden.json), `bin/dyad-node`,
/// `dyad-node.toml`, `run-dyad-node.sh` and `README.md`.
pub async fn bundle(
    State(s): State<AppState>,
    Path((name, alias)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let (v, dir) = s
        .db(move |c| {
            let v = aliased(c, &name, &alias)?;
            let dir = package_dir(c, &v.artifact_hash);
            if !dir.is_dir() {
                return Err(ApiError::conflict(
                    "package_missing",
                    format!(
                        "model {name:?} version {} (alias `{alias}`) has no robot package on this server \
                         (it is built when the alias is set, and {} is missing): set the alias again \
                         with PUT /api/v1/models/{name}/aliases/{alias} {{\"version\": {}}} and the token, \
                         which rebuilds it",
                        v.version,
                        dir.display(),
                        v.version
                    ),
                ));
            }
            Ok((v, dir))
        })
        .await?;
    let stem = format!("{}-v{}", v.model, v.version);
    let mut r = tarball::response(dir, stem.clone(), &format!("{stem}.tar"));
    r.headers_mut()
        .insert("x-dyad-model-version", HeaderValue::from(v.version));
    Ok(r)
}
