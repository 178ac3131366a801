//! `calibration/<patient>.json`: one patient's calibration (issue 21), a correction of the
//! model's outputs or the model's heads refit, listed in the manifest's `calibrations` with its
//! sha256 and pinned in `golden.json` by the window module's golden outputs calibrated for that
//! patient.

use crate::{file, BundleError};
pub use dyad_calibration::{Correction, Heads, Method as CalibrationMethod};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What a calibration file of output corrections says first.
pub const CALIBRATION_FORMAT: &str = "dyad patient calibration 1";
/// What a calibration file with refit heads says first: format 1 plus `heads`, so a reader
/// that knows only format 1 refuses it by its first field.
pub const HEADS_CALIBRATION_FORMAT: &str = "dyad patient calibration 2";

/// The window module's outputs on golden input windows with a calibration's heads in place of
/// the model's: what pins a heads calibration in `golden.json` (the package stage computes it
/// with the trained model, `dyad calibrate` with the bundle's native kernel).
pub type HeadsOutput<'a> = &'a mut dyn FnMut(&Heads, &crate::Windows) -> Result<Vec<f32>, String>;
/// The folder of the calibration files, relative to the bundle.
pub const CALIBRATION_DIR: &str = "calibration";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatientCalibration {
    pub format: String,
    /// The id the node's `patient` parameter names (PT1.., or the lab's own).
    pub patient: String,
    /// The identity for method `heads`.
    pub correction: Correction,
    /// Method `heads`: each output's head (weights on its LSTM's hidden state, then the
    /// intercept), raw units, in place of the model's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heads: Option<Heads>,
    /// Where it was fitted, in words (the training windows, or a recording's first seconds).
    pub source: String,
    /// Seconds of the patient's data it was fitted on, when it was a span.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// Windows it was fitted on.
    pub windows: usize,
}

/// The manifest's entry for one calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationRef {
    /// Relative to the bundle: `calibration/<patient>.json`.
    pub file: String,
    pub sha256: String,
}

/// A patient id is a file name too: letters, digits, `_` and `-`, 1 to 64 of them.
pub fn check_patient(id: &str) -> Result<(), BundleError> {
    let ok = (1..=64).contains(&id.len())
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(BundleError::invalid(
            "patient",
            format!("{id:?}"),
            "use 1 to 64 letters, digits, '_' or '-' (e.g. PT3)",
        ))
    }
}

/// `calibration/<patient>.json`, relative to the bundle.
pub fn calibration_file(patient: &str) -> String {
    format!("{CALIBRATION_DIR}/{patient}.json")
}

impl PatientCalibration {
    /// `heads` for method `heads`, else `None`.
    pub fn new(
        patient: &str,
        (correction, heads): (Correction, Option<Heads>),
        source: String,
        seconds: Option<f64>,
        windows: usize,
    ) -> PatientCalibration {
        let format = match heads {
            Some(_) => HEADS_CALIBRATION_FORMAT,
            None => CALIBRATION_FORMAT,
        };
        PatientCalibration {
            format: format.into(),
            patient: patient.into(),
            correction,
            heads,
            source,
            seconds,
            windows,
        }
    }

    pub fn read(path: &Path) -> Result<PatientCalibration, BundleError> {
        let c: PatientCalibration =
            serde_json::from_slice(&file::read(path)?).map_err(|source| BundleError::Parse {
                path: path.into(),
                source,
            })?;
        c.check().map_err(|e| e.in_file(path))?;
        Ok(c)
    }

    /// The format line, the id, finite corrections, and heads exactly for method `heads`.
    pub fn check(&self) -> Result<(), BundleError> {
        let want = match self.heads {
            Some(_) => HEADS_CALIBRATION_FORMAT,
            None => CALIBRATION_FORMAT,
        };
        if self.format != want {
            return Err(BundleError::invalid(
                "format",
                format!("{:?}", self.format),
                format!(
                    "a calibration file {} says \"format\": \"{want}\"",
                    if self.heads.is_some() {
                        "with heads"
                    } else {
                        "without heads"
                    }
                ),
            ));
        }
        check_patient(&self.patient)?;
        let method = self.correction.method;
        match (&self.heads, method) {
            (Some(heads), CalibrationMethod::Heads) => heads
                .check(dyad_lstm_weights::HIDDEN)
                .map_err(|e| BundleError::invalid("heads", "not this model's", e.to_string()))?,
            (None, CalibrationMethod::Heads) => {
                return Err(BundleError::invalid(
                    "heads",
                    "missing",
                    "a calibration of method heads carries the refit heads; fit it again",
                ))
            }
            (Some(_), m) => {
                return Err(BundleError::invalid(
                    "heads",
                    "present",
                    format!("method {} corrects the outputs and carries no heads", m.name()),
                ))
            }
            (None, _) => {}
        }
        let c = &self.correction;
        if let Some(f) = (0..c.offset.len()).find(|&f| !c.offset[f].is_finite() || !c.scale[f].is_finite()) {
            return Err(BundleError::invalid(
                format!("correction (feature {f})"),
                format!("offset {}, scale {}", c.offset[f], c.scale[f]),
                "refit it: every offset and scale is a finite number",
            ));
        }
        Ok(())
    }

    /// Checks it and writes `bundle/calibration/<patient>.json` atomically; returns the path.
    pub fn write(&self, bundle: &Path) -> Result<PathBuf, BundleError> {
        self.check()?;
        let path = bundle.join(calibration_file(&self.patient));
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| BundleError::Write {
                path: dir.into(),
                source,
            })?;
        }
        file::write_atomic(&path, &file::pretty(self, "a calibration")?)?;
        Ok(path)
    }
}

/// Adds `calibration` to the bundle in `bundle` (replacing one of the same patient): the file
/// `calibration/<patient>.json`, its golden vectors (the window module's golden outputs,
/// corrected, or for heads what `heads_output` computes) in `golden.json`, and its entry in
/// the manifest, written in that order, each atomically, so a reader sees the manifest list it
/// only once the rest is in place.
pub fn add_calibration(
    bundle: &Path,
    calibration: &PatientCalibration,
    heads_output: Option<HeadsOutput>,
) -> Result<CalibrationRef, BundleError> {
    calibration.check()?;
    let manifest_path = bundle.join(crate::MANIFEST_FILE);
    let mut manifest = crate::Manifest::read(&manifest_path)?;
    let golden_path = bundle.join(&manifest.golden);
    let mut golden = crate::Golden::read(&golden_path)?;
    let module = golden
        .models
        .get(&manifest.module)
        .ok_or_else(|| BundleError::Invalid {
            path: Some(golden_path.clone()),
            field: format!("models.{}", manifest.module),
            value: "missing".into(),
            fix: "the golden file pins the window module's outputs; re-package the bundle".into(),
        })?;
    let corrected = match (&calibration.heads, heads_output) {
        (None, _) => {
            let mut corrected = module.output.values().to_vec();
            calibration.correction.apply_f32(&mut corrected);
            corrected
        }
        (Some(heads), Some(output)) => output(heads, &golden.input)
            .map_err(|e| BundleError::invalid("heads", "not computable here", e))?,
        (Some(_), None) => {
            return Err(BundleError::invalid(
                "heads",
                "given without a model to compute their golden vectors",
                "add a heads calibration with the package stage or `dyad calibrate`",
            ))
        }
    };
    let path = calibration.write(bundle)?;
    let file = calibration_file(&calibration.patient);
    let sha256 = dyad_files::sha256_file(&path)
        .map_err(|source| BundleError::Read {
            path: path.clone(),
            source,
        })?
        .0;
    golden.models.insert(
        file.clone(),
        crate::GoldenEntry {
            sha256: Some(sha256.clone()),
            output: crate::Windows::new(corrected)?,
        },
    );
    golden.write(&golden_path)?;
    let entry = CalibrationRef { file, sha256 };
    manifest
        .calibrations
        .insert(calibration.patient.clone(), entry.clone());
    manifest.write(&manifest_path)?;
    Ok(entry)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_calibration_round_trips_and_a_bad_one_is_refused_naming_the_field() {
        let tmp = tempfile::tempdir().unwrap();
        let mut c = Correction::identity(CalibrationMethod::Offset);
        c.offset[2] = 0.25;
        let cal = PatientCalibration::new(
            "PT3",
            (c, None),
            "the first 60 s of a recording".into(),
            Some(60.0),
            120,
        );
        let path = cal.write(tmp.path()).unwrap();
        assert!(path.ends_with("calibration/PT3.json"));
        assert_eq!(PatientCalibration::read(&path).unwrap(), cal);
        for bad in ["", "../PT3", "PT 3"] {
            assert!(check_patient(bad).is_err(), "{bad:?}");
        }
        let mut nan = cal.clone();
        nan.correction.scale[5] = f64::NAN;
        let e = nan.write(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("feature 5"), "{e}");
        std::fs::write(&path, br#"{"format": "dyad patient calibration 9"}"#).unwrap();
        assert!(PatientCalibration::read(&path).is_err());
    }

    #[test]
    fn heads_come_with_method_heads_and_format_2_only() {
        let tmp = tempfile::tempdir().unwrap();
        let hidden = dyad_lstm_weights::HIDDEN;
        let heads = Heads {
            weights: vec![vec![0.01; hidden + 1]; crate::FEATURES],
            ridge_per_row: vec![1e-3; crate::FEATURES],
        };
        let identity = Correction::identity(CalibrationMethod::Heads);
        let cal = PatientCalibration::new(
            "PT9",
            (identity.clone(), Some(heads.clone())),
            "test".into(),
            Some(30.0),
            40,
        );
        assert_eq!(cal.format, HEADS_CALIBRATION_FORMAT);
        let path = cal.write(tmp.path()).unwrap();
        assert_eq!(PatientCalibration::read(&path).unwrap(), cal);
        let field = |c: &PatientCalibration| c.check().unwrap_err().field().map(String::from);
        let mut no_heads = cal.clone();
        no_heads.heads = None;
        no_heads.format = CALIBRATION_FORMAT.into();
        assert_eq!(field(&no_heads).as_deref(), Some("heads"));
        let mut old_format = cal.clone();
        old_format.format = CALIBRATION_FORMAT.into();
        assert_eq!(field(&old_format).as_deref(), Some("format"));
        let mut affine = cal.clone();
        affine.correction.method = CalibrationMethod::Affine;
        assert_eq!(field(&affine).as_deref(), Some("heads"));
        let mut short = cal.clone();
        short.heads.as_mut().unwrap().weights[4].truncate(3);
        let e = short.check().unwrap_err().to_string();
        assert!(e.contains("head 4 has 3 weights"), "{e}");
    }
}
