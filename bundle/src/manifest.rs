use crate::format::{not_a_version, FormatVersion};
use crate::{file, BundleError};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// `manifest.json`: what a bundle holds and how to feed it. Fields are in the order the
/// package stage has always listed them; numbers carry their unit in the name.
///
/// Read with [`Manifest::read`] and then [`Manifest::check`]; write with [`Manifest::write`],
/// whose bytes are those of the stage's earlier untyped writer for the same values.
/// Unknown fields (a later minor version's) are ignored on reading and not kept.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: FormatVersion,
    /// The window module, relative to the bundle: `[B][50][8] -> [B][50][8]`, raw units.
    pub module: String,
    pub module_sha256: String,
    pub signature: String,
    /// Feature names in input order (see [`feature_names`]).
    pub inputs: Vec<String>,
    /// Feature names in output order.
    pub outputs: Vec<String>,
    pub units: Units,
    pub normalisation: String,
    pub rate_hz: f64,
    /// Samples per window.
    pub window: usize,
    /// Offsets (samples, from the newest input) of the first and the last output row.
    pub target_offsets: [i64; 2],
    pub horizon: Horizon,
    pub mirroring: String,
    /// Joint names in feature order, each exoskeleton in its own numbering.
    pub joints: Vec<String>,
    /// The libtorch the modules were traced with.
    pub libtorch: String,
    /// The training fold: "all", "identity", or the dyad left out.
    pub fold: String,
    /// Fold "identity": the known patient whose identity the weights hold; the node runs the
    /// bundle for that patient only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient: Option<String>,
    pub training: Training,
    pub metrics: Metrics,
    /// The golden file, relative to the bundle.
    pub golden: String,
    /// Absent in bundles from before package stage 3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub row_modules: Option<RowModules>,
    /// Absent in bundles from before package stage 4.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub native: Option<Native>,
    /// Per-patient calibrations by patient id (issue 21); absent when the bundle has none.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub calibrations: BTreeMap<String, crate::CalibrationRef>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Units {
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
}

/// Which output row predicts which horizon.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Horizon {
    /// The output row at the newest input sample's time (horizon 0).
    pub output_index_of_newest_input: i64,
    /// Horizons (samples after the newest input) the output covers.
    pub choices_samples: Vec<i64>,
    pub rule: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Training {
    /// The fold's training parameters as the trainer recorded them.
    pub params: Value,
    pub epochs_run: usize,
    pub best_epoch: usize,
    /// sha256 of the windows' series file the model was trained on.
    pub windows_series_sha256: String,
    pub train_windows: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The fold's own test evaluation.
    pub test: Value,
    /// The run's rMSE table (null where the evaluate stage wrote none).
    pub table: Value,
}

/// One module per horizon: output row -> file relative to the bundle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowModules {
    #[serde(deserialize_with = "row_files")]
    pub files: BTreeMap<usize, String>,
    pub signature: String,
    pub r#use: String,
}

/// The node's native kernel's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Native {
    /// The safetensors file, relative to the bundle.
    pub weights: String,
    pub weights_sha256: String,
    pub layout: String,
    pub r#use: String,
}

/// Feature names in feature order: `{side}_{joint}_rad` for each joint, then
/// `{side}_{joint}_rad_s` (side "patient" for inputs, "therapist" for outputs).
pub fn feature_names(side: &str, joints: &[impl AsRef<str>]) -> Vec<String> {
    ["rad", "rad_s"]
        .iter()
        .flat_map(|unit| {
            joints
                .iter()
                .map(move |j| format!("{side}_{}_{unit}", j.as_ref()))
        })
        .collect()
}

/// Keys are rows written as whole numbers ("24"); anything else is refused here, naming the
/// field, rather than with serde's message about an integer.
fn row_files<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<usize, String>, D::Error> {
    BTreeMap::<String, String>::deserialize(d)?
        .into_iter()
        .map(|(key, file)| match key.parse::<usize>() {
            Ok(row) if row.to_string() == key => Ok((row, file)),
            _ => Err(D::Error::custom(format!(
                "field `row_modules.files` has key {key:?}; keys are output rows written as whole numbers, e.g. \"24\""
            ))),
        })
        .collect()
}

/// Just the version, read before the rest: another major may differ in any other field,
/// and its manifest must be refused for its version, not for a field it lacks.
#[derive(Deserialize)]
struct Probe {
    #[serde(default)]
    format: Value,
}

impl Manifest {
    pub fn read(path: &Path) -> Result<Manifest, BundleError> {
        Manifest::from_json(&file::read(path)?, path)
    }

    /// Parses manifest bytes; `path` names the file in errors.
    pub fn from_json(bytes: &[u8], path: &Path) -> Result<Manifest, BundleError> {
        let parse = |source| BundleError::Parse {
            path: path.into(),
            source,
        };
        let refuse = |value: String, fix: String| BundleError::Invalid {
            path: Some(path.into()),
            field: "format".into(),
            value,
            fix,
        };
        let probe: Probe = serde_json::from_slice(bytes).map_err(parse)?;
        let version = match &probe.format {
            Value::String(text) => {
                FormatVersion::parse(text).ok_or_else(|| refuse(format!("{text:?}"), not_a_version()))?
            }
            Value::Null => {
                return Err(refuse(
                    "missing".into(),
                    format!(
                        "a bundle manifest says \"format\": \"{}\"",
                        FormatVersion::CURRENT
                    ),
                ))
            }
            other => return Err(refuse(other.to_string(), not_a_version())),
        };
        if !version.is_readable() {
            return Err(refuse(format!("{:?}", version.to_string()), version.refusal()));
        }
        serde_json::from_slice(bytes).map_err(parse)
    }

    /// The file's bytes: pretty JSON, keys sorted (row keys as strings, "10" before "9"), the
    /// bytes the package stage wrote before this type existed.
    pub fn to_json(&self) -> Result<Vec<u8>, BundleError> {
        file::pretty(self, "the manifest")
    }

    /// Checks the manifest ([`Manifest::check`]) and writes it to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<(), BundleError> {
        self.check()?;
        file::write_atomic(path, &self.to_json()?)
    }
}
