//! `[package]`: the model shipped to the robot.

use crate::calibrate::CalibrationMethod;
use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackageParams {
    /// "all" (the all-dyads model), "identity" (the all-dyads model with the patient's
    /// identity, for one known patient: `patient`) or "PT1".."PT8".
    #[serde(default = "default_fold")]
    pub fold: String,
    /// For fold "identity": the known patient (PTk) whose identity the bundle's model holds
    /// (its per-patient biases folded into the weights). A bundle per patient.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patient: Option<String>,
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

/// At paper scale the heads refit beats the affine and offset corrections in every fold and at
/// every span (BENCHMARKS.md, "Novel patients: the heads refit").
fn default_method() -> CalibrationMethod {
    CalibrationMethod::Heads
}

fn default_seconds() -> f64 {
    60.0
}

impl Default for PackageParams {
    fn default() -> Self {
        PackageParams {
            fold: default_fold(),
            patient: None,
            calibration_method: default_method(),
            calibration_seconds: default_seconds(),
        }
    }
}

impl PackageParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let patient_id = |s: &str| {
            s.strip_prefix("PT")
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n >= 1)
        };
        finite(
            "calibration_seconds",
            self.calibration_seconds,
            self.calibration_seconds > 0.0 && self.calibration_seconds <= crate::calibrate::MAX_SECONDS,
            "use one of calibrate.seconds above 0 (e.g. 60)",
        )?;
        if !(self.fold == "all" || self.fold == "identity" || patient_id(&self.fold)) {
            return Err(ParamError::new(
                "fold",
                format!("{:?}", self.fold),
                "use \"all\", \"identity\" or \"PT1\"..\"PT8\"",
            ));
        }
        match (self.fold.as_str(), &self.patient) {
            ("identity", Some(p)) if patient_id(p) => Ok(()),
            ("identity", Some(p)) => Err(ParamError::new(
                "patient",
                format!("{p:?}"),
                "use a known patient's id, \"PT1\"..\"PT8\"",
            )),
            ("identity", None) => Err(ParamError::new(
                "patient",
                "missing",
                "fold \"identity\" holds one known patient's identity: name it, e.g. patient = \"PT3\"",
            )),
            (_, Some(p)) => Err(ParamError::new(
                "patient",
                format!("{p:?}"),
                "only fold \"identity\" is packaged for one patient: remove `patient`, or use fold = \"identity\"",
            )),
            (_, None) => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(fold: &str, patient: Option<&str>) -> Result<(), String> {
        PackageParams {
            fold: fold.into(),
            patient: patient.map(String::from),
            ..PackageParams::default()
        }
        .check()
        .map_err(|e| e.to_string())
    }

    #[test]
    fn the_identity_fold_is_packaged_for_one_named_patient_and_no_other_fold_is() {
        assert!(check("identity", Some("PT3")).is_ok());
        assert!(check("all", None).is_ok() && check("PT2", None).is_ok());
        let e = check("identity", None).unwrap_err();
        assert!(e.contains("`patient`") && e.contains("patient = \"PT3\""), "{e}");
        let e = check("identity", Some("Bob")).unwrap_err();
        assert!(e.contains("\"Bob\""), "{e}");
        let e = check("all", Some("PT3")).unwrap_err();
        assert!(e.contains("use fold = \"identity\""), "{e}");
        let e = check("known", None).unwrap_err();
        assert!(e.contains("\"identity\""), "{e}");
    }
}
