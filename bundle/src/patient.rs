//! `calibration/<patient>.json`: one patient's correction of the model's outputs (issue 21),
//! listed in the manifest's `calibrations` with its sha256 and pinned in `golden.json` by the
//! window module's golden outputs corrected for that patient.

use crate::{file, BundleError};
pub use dyad_calibration::{Correction, Method as CalibrationMethod};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What every calibration file says first.
pub const CALIBRATION_FORMAT: &str = "dyad patient calibration 1";
/// The folder of the calibration files, relative to the bundle.
pub const CALIBRATION_DIR: &str = "calibration";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatientCalibration {
    pub format: String,
    /// The id the node's `patient` parameter names (PT1.., or the lab's own).
    pub patient: String,
    pub correction: Correction,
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
    pub fn new(
        patient: &str,
        correction: Correction,
        source: String,
        seconds: Option<f64>,
        windows: usize,
    ) -> PatientCalibration {
        PatientCalibration {
            format: CALIBRATION_FORMAT.into(),
            patient: patient.into(),
            correction,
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

    /// The format line, the id, and finite corrections.
    pub fn check(&self) -> Result<(), BundleError> {
        if self.format != CALIBRATION_FORMAT {
            return Err(BundleError::invalid(
                "format",
                format!("{:?}", self.format),
                format!("a calibration file says \"format\": \"{CALIBRATION_FORMAT}\""),
            ));
        }
        check_patient(&self.patient)?;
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
/// corrected) in `golden.json`, and its entry in the manifest, written in that order, each
/// atomically, so a reader sees the manifest list it only once the rest is in place.
pub fn add_calibration(
    bundle: &Path,
    calibration: &PatientCalibration,
) -> Result<CalibrationRef, BundleError> {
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
    let mut corrected = module.output.values().to_vec();
    calibration.correction.apply_f32(&mut corrected);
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
        let cal = PatientCalibration::new("PT3", c, "the first 60 s of a recording".into(), Some(60.0), 120);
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
}
