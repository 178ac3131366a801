//! `[calibrate]`: per-patient calibration of the Synthetic Therapist (issue 21). For every
//! leave-one-out fold, the held-out patient's first `seconds` fit a correction of the fold's
//! outputs; the test windows start after the longest span, the same for every span.

use crate::error::{finite, ParamError};
pub use dyad_calibration::Method as CalibrationMethod;
use serde::{Deserialize, Serialize};

/// The longest span one may ask for: a session is 10 minutes in the paper.
pub const MAX_SECONDS: f64 = 3600.0;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrateParams {
    /// Calibration spans, seconds of the patient's data with the therapist; 0 is the model as
    /// trained. The test windows start after the longest.
    #[serde(default = "default_seconds")]
    pub seconds: Vec<f64>,
    /// Calibrations fitted on each span (and per known patient), each reported: `offset` (per
    /// output feature), `affine` (offset and scale per feature) and `heads` (every output's
    /// linear head refit from the LSTM's hidden state, ridge toward the trained head, its
    /// strength chosen on the span's last fifth).
    #[serde(default = "default_methods")]
    pub methods: Vec<CalibrationMethod>,
}

fn default_seconds() -> Vec<f64> {
    vec![0.0, 30.0, 60.0, 120.0]
}

fn default_methods() -> Vec<CalibrationMethod> {
    CalibrationMethod::ALL.to_vec()
}

impl Default for CalibrateParams {
    fn default() -> Self {
        CalibrateParams {
            seconds: default_seconds(),
            methods: default_methods(),
        }
    }
}

impl CalibrateParams {
    pub fn check(&self) -> Result<(), ParamError> {
        if self.seconds.is_empty() {
            return Err(ParamError::new(
                "seconds",
                "[]",
                "list at least one span, e.g. [0, 30, 60, 120]",
            ));
        }
        for &s in &self.seconds {
            finite(
                "seconds",
                s,
                (0.0..=MAX_SECONDS).contains(&s),
                "use spans of 0 to 3600 seconds, e.g. [0, 30, 60, 120]",
            )?;
        }
        let mut sorted = self.seconds.clone();
        sorted.sort_by(f64::total_cmp);
        if sorted.windows(2).any(|w| w[0] == w[1]) {
            return Err(ParamError::new(
                "seconds",
                format!("{:?}", self.seconds),
                "list each span once",
            ));
        }
        if self.methods.is_empty() {
            return Err(ParamError::new(
                "methods",
                "[]",
                "list at least one of \"offset\", \"affine\", \"heads\"",
            ));
        }
        let mut methods = self.methods.clone();
        methods.sort();
        if methods.windows(2).any(|w| w[0] == w[1]) {
            return Err(ParamError::new(
                "methods",
                format!("{:?}", self.methods.iter().map(|m| m.name()).collect::<Vec<_>>()),
                "list each method once",
            ));
        }
        Ok(())
    }
}
