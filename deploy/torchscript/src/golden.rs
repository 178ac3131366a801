//! Golden vectors: a fixed input window and the outputs PyTorch computed for it, in the
//! layout of `shared/models/authors/golden.json` (`{"input": [[..8..] x 50] or [1][50][8],
//! "models": {"<file name>": {"sha256": "...", "output": ...}}}`).

use crate::model::{Model, ModelError, Window};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct GoldenEntry {
    pub sha256: Option<String>,
    pub output: Window,
}

#[derive(Clone, Debug)]
pub struct GoldenFile {
    pub path: PathBuf,
    pub input: Window,
    pub models: BTreeMap<String, GoldenEntry>,
}

/// The result of running a model on the golden input.
#[derive(Clone, Debug)]
pub struct Verification {
    pub max_abs_diff: f32,
    pub tolerance: f32,
    pub sha256: String,
    pub expected_sha256: Option<String>,
}

impl Verification {
    pub fn passed(&self) -> bool {
        self.max_abs_diff <= self.tolerance && self.expected_sha256.as_ref().is_none_or(|h| *h == self.sha256)
    }
}

fn flatten(v: &Value, out: &mut Vec<f32>) -> Result<(), String> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|i| flatten(i, out)),
        Value::Number(n) => {
            out.push(n.as_f64().ok_or("number out of range")? as f32);
            Ok(())
        }
        other => Err(format!("expected numbers, found {other}")),
    }
}

pub fn sha256_file(path: &Path) -> Result<String, ModelError> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.into(),
        source,
    })?;
    Ok(Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

impl GoldenFile {
    pub fn read(path: &Path) -> Result<GoldenFile, ModelError> {
        let bad = |message: String| ModelError::Golden {
            path: path.into(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            path: path.into(),
            source,
        })?;
        let json: Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let window = |v: &Value, field: &str| -> Result<Window, ModelError> {
            let mut values = Vec::new();
            flatten(v, &mut values).map_err(|e| bad(format!("field `{field}`: {e}")))?;
            Window::new(values).map_err(|e| bad(format!("field `{field}`: {e}")))
        };
        let input = window(
            json.get("input")
                .ok_or_else(|| bad("missing field `input`".into()))?,
            "input",
        )?;
        let mut models = BTreeMap::new();
        let entries = json
            .get("models")
            .and_then(Value::as_object)
            .ok_or_else(|| bad("missing object `models`".into()))?;
        for (name, entry) in entries {
            let output = window(
                entry
                    .get("output")
                    .ok_or_else(|| bad(format!("models.{name}: missing `output`")))?,
                &format!("models.{name}.output"),
            )?;
            if output.batch != input.batch {
                return Err(bad(format!(
                    "models.{name}.output has batch {}, input has {}",
                    output.batch, input.batch
                )));
            }
            let sha256 = entry.get("sha256").and_then(Value::as_str).map(str::to_owned);
            models.insert(name.clone(), GoldenEntry { sha256, output });
        }
        Ok(GoldenFile {
            path: path.into(),
            input,
            models,
        })
    }

    /// Runs `model` on the golden input and compares with the entry named like the model's file.
    pub fn verify(&self, model: &Model, tolerance: f32) -> Result<Verification, ModelError> {
        let name = model
            .path()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let entry = self.models.get(&name).ok_or_else(|| ModelError::Golden {
            path: self.path.clone(),
            message: format!(
                "no entry for `{name}`; entries: {}",
                self.models.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })?;
        let got = model.forward(&self.input)?;
        let max_abs_diff = got
            .values
            .iter()
            .zip(&entry.output.values)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        Ok(Verification {
            max_abs_diff: if max_abs_diff.is_nan() {
                f32::INFINITY
            } else {
                max_abs_diff
            },
            tolerance,
            sha256: sha256_file(model.path())?,
            expected_sha256: entry.sha256.clone(),
        })
    }
}
