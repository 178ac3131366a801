//! A registered bundle's manifest, read and checked with the bundle format's own types (no
//! libtorch needed), so the registry refuses what the robot node would refuse for its manifest
//! and shows what the manifest says about the model.

use crate::artifacts::folder;
use crate::error::ApiError;
use crate::state::ApiConfig;
use dyad_bundle::{BundleError, Manifest, MANIFEST_FILE};
use serde_json::{json, Value};

fn read(c: &ApiConfig, hash: &str) -> Result<Result<Manifest, BundleError>, ApiError> {
    let path = folder(c, hash)?.join(MANIFEST_FILE);
    Ok(Manifest::read(&path).and_then(|m| match m.check() {
        Ok(()) => Ok(m),
        Err(e) => Err(e.in_file(&path)),
    }))
}

/// The bundle's manifest, or 409 `invalid_manifest` naming the field: the request is fine,
/// the bundle is not one a robot can open.
pub fn checked(c: &ApiConfig, hash: &str, doing: &str) -> Result<Manifest, ApiError> {
    read(c, hash)?.map_err(|e| {
        ApiError::conflict(
            "invalid_manifest",
            format!("bundle {hash} {doing}: {e}; package the run again with this dyad"),
        )
    })
}

/// For a version's JSON: what its manifest says, or, for a bundle whose manifest no longer
/// reads (changed on disk since it was registered), null and why.
pub fn view(c: &ApiConfig, hash: &str) -> (Value, Option<String>) {
    match read(c, hash) {
        Ok(Ok(m)) => (summary(&m), None),
        Ok(Err(e)) => (Value::Null, Some(e.to_string())),
        Err(e) => (Value::Null, Some(e.to_string())),
    }
}

fn summary(m: &Manifest) -> Value {
    json!({
        "format": m.format,
        "fold": m.fold,
        "rate_hz": m.rate_hz,
        "window": m.window,
        "target_offsets": m.target_offsets,
        "horizon": {
            "output_index_of_newest_input": m.horizon.output_index_of_newest_input,
            "choices_samples": m.horizon.choices_samples,
        },
        "joints": m.joints,
        "libtorch": m.libtorch,
        "module_sha256": m.module_sha256,
        "windows_series_sha256": m.training.windows_series_sha256,
        "row_modules": m.row_modules.as_ref().map_or(0, |r| r.files.len()),
        "native_weights": m.native.as_ref().map(|n| &n.weights),
    })
}
