//! The robot bundle's file format, defined once: `manifest.json` ([`Manifest`]) and
//! `golden.json` ([`Golden`]), with the format version every manifest names. The package
//! stage writes these types, and the robot node and the HTTP registry read them. A leaf
//! crate (serde only), so the training side, the robot side and the API share it without
//! linking each other or libtorch.
//!
//! Compatibility: a reader takes every manifest of its major version. A higher minor version
//! only adds fields, which a reader ignores. Another major version, or a required field that
//! is missing, is refused, and the message names the field.

mod check;
mod error;
mod file;
mod format;
mod golden;
mod manifest;
mod patient;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
#[cfg(test)]
mod tests;
pub mod text;

pub use error::BundleError;
pub use format::{FormatVersion, FORMAT_NAME};
pub use golden::{Golden, GoldenEntry, Windows};
pub use manifest::{feature_names, Horizon, Manifest, Metrics, Native, RowModules, Training, Units};
pub use patient::{
    add_calibration, calibration_file, check_patient, CalibrationMethod, CalibrationRef, Correction, Heads,
    HeadsOutput, PatientCalibration, CALIBRATION_DIR, CALIBRATION_FORMAT, HEADS_CALIBRATION_FORMAT,
};

/// Samples per window (150 ms at 333 Hz): every module in a bundle takes `[B][WINDOW][FEATURES]`.
pub const WINDOW: usize = 50;
/// Features per sample: joint positions 1..4 (rad) then velocities 1..4 (rad/s).
pub const FEATURES: usize = 8;
/// Joints per exoskeleton, in feature order.
pub const JOINTS: usize = 4;

/// The manifest's name in a bundle folder.
pub const MANIFEST_FILE: &str = "manifest.json";
