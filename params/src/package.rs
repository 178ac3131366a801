//! `[package]`: the model shipped to the robot.

use crate::calibrate::CalibrationMethod;
use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackageParams {
    /// "all" (the all-dyads model) or "PT1".."PT8".
    #[serde(default = "default_fold")]
    pub fold: String,
    /// With a `[calibrate]` table, the per-patient corrections the bundle carries
    /// (`calibration/<patient>.json`) are this method's: for the all-dyads model one per known
    /// patient, for a leave-one-out fold the held-out patient's.
    #[serde(default = "default_method")]
    pub calibration_method: CalibrationMethod,
    /// For a leave-one-out fold: the span of the held-out patient's calibration, seconds (one
    /// of `calibrate.seconds`).
    #[serde(default = "default_seconds")]
    pub calibration_seconds: f64,
}

fn default_fold() -> String {
    "all".into()
}

/// At paper scale the affine fit beats the offset in every fold and at every span
/// (BENCHMARKS.md, "Per-patient calibration").
fn default_method() -> CalibrationMethod {
    CalibrationMethod::Affine
}

fn default_seconds() -> f64 {
    60.0
}

impl Default for PackageParams {
    fn default() -> Self {
        PackageParams {
            fold: default_fold(),
            calibration_method: default_method(),
            calibration_seconds: default_seconds(),
        }
    }
}

impl PackageParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let ok = self.fold == "all"
            || self
                .fold
                .strip_prefix("PT")
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n >= 1);
        finite(
            "calibration_seconds",
            self.calibration_seconds,
            self.calibration_seconds > 0.0 && self.calibration_seconds <= crate::calibrate::MAX_SECONDS,
            "use one of calibrate.seconds above 0 (e.g. 60)",
        )?;
        if ok {
            Ok(())
        } else {
            Err(ParamError::new(
                "fold",
                format!("{:?}", self.fold),
                "use \"all\" or \"PT1\"..\"PT8\"",
            ))
        }
    }
}
