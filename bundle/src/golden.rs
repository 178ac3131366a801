use crate::{file, BundleError, FEATURES, WINDOW};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// `golden.json`: a batch of input windows and, per module file, the outputs it must
/// reproduce. The package stage writes `[B][50][8]` for the input and each output; the
/// authors' published file (`shared/models/authors/golden.json`) has `[1][50][8]` or
/// `[50][8]`, so reading takes any nesting of numbers that makes whole windows.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Golden {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    pub input: Windows,
    /// By module file name ("model.pt").
    pub models: BTreeMap<String, GoldenEntry>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GoldenEntry {
    /// The module file's sha256 (hex), where the file pins one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
    pub output: Windows,
}

/// Whole windows of `[WINDOW][FEATURES]` float32 values, row-major, one after another.
#[derive(Clone, Debug, PartialEq)]
pub struct Windows {
    values: Vec<f32>,
}

impl Windows {
    /// `values` must hold a positive whole number of windows.
    pub fn new(values: Vec<f32>) -> Result<Windows, BundleError> {
        if values.is_empty() || !values.len().is_multiple_of(WINDOW * FEATURES) {
            return Err(BundleError::Shape { values: values.len() });
        }
        Ok(Windows { values })
    }

    pub fn batch(&self) -> usize {
        self.values.len() / (WINDOW * FEATURES)
    }

    pub fn values(&self) -> &[f32] {
        &self.values
    }

    pub fn into_values(self) -> Vec<f32> {
        self.values
    }

    /// Numbers at any depth of nesting, flattened, as f32 (what the modules compute in).
    fn from_value(v: &Value, field: &str, path: &Path) -> Result<Windows, BundleError> {
        let invalid = |value: String, fix: String| BundleError::Invalid {
            path: Some(path.into()),
            field: field.into(),
            value,
            fix,
        };
        let mut values = Vec::new();
        flatten(v, &mut values).map_err(|found| {
            invalid(
                format!("not all numbers (found {found})"),
                format!("write [B][{WINDOW}][{FEATURES}] numbers"),
            )
        })?;
        let n = values.len();
        Windows::new(values).map_err(|_| invalid(format!("{n} numbers"), crate::error::shape_fix()))
    }
}

/// `[B][50][8]`, as the package stage has always written it.
impl Serialize for Windows {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let nested: Vec<Vec<&[f32]>> = self
            .values
            .chunks(WINDOW * FEATURES)
            .map(|w| w.chunks(FEATURES).collect())
            .collect();
        nested.serialize(s)
    }
}

/// `found` is the first thing that is not a number.
fn flatten(v: &Value, out: &mut Vec<f32>) -> Result<(), String> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|i| flatten(i, out)),
        Value::Number(n) => {
            out.push(n.as_f64().ok_or_else(|| n.to_string())? as f32);
            Ok(())
        }
        other => Err(other.to_string()),
    }
}

/// The file as serde sees it; the windows are shaped (and their errors named) after.
#[derive(Deserialize)]
struct RawGolden {
    note: Option<String>,
    input: Value,
    models: BTreeMap<String, RawEntry>,
}

#[derive(Deserialize)]
struct RawEntry {
    sha256: Option<String>,
    output: Value,
}

impl Golden {
    /// The file at `path`, every output with as many windows as the input.
    pub fn read(path: &Path) -> Result<Golden, BundleError> {
        Golden::from_json(&file::read(path)?, path)
    }

    /// Parses golden bytes; `path` names the file in errors.
    pub fn from_json(bytes: &[u8], path: &Path) -> Result<Golden, BundleError> {
        let raw: RawGolden = serde_json::from_slice(bytes).map_err(|source| BundleError::Parse {
            path: path.into(),
            source,
        })?;
        let input = Windows::from_value(&raw.input, "input", path)?;
        let mut models = BTreeMap::new();
        for (name, entry) in raw.models {
            let field = format!("models.{name}.output");
            let output = Windows::from_value(&entry.output, &field, path)?;
            if output.batch() != input.batch() {
                return Err(BundleError::Invalid {
                    path: Some(path.into()),
                    field,
                    value: format!("{} windows", output.batch()),
                    fix: format!(
                        "the input holds {}: an output has one window per input window",
                        input.batch()
                    ),
                });
            }
            models.insert(
                name,
                GoldenEntry {
                    sha256: entry.sha256,
                    output,
                },
            );
        }
        Ok(Golden {
            note: raw.note,
            input,
            models,
        })
    }

    /// The file's bytes: pretty JSON, each f32 printed as the f64 it widens to, the bytes the
    /// package stage wrote before this type existed.
    pub fn to_json(&self) -> Result<Vec<u8>, BundleError> {
        file::pretty(self, "the golden vectors")
    }

    /// Writes the file to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<(), BundleError> {
        file::write_atomic(path, &self.to_json()?)
    }
}
