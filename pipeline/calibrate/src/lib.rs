//! The calibrate stage (issue 21): how much a Synthetic Therapist gains from knowing whom it
//! serves. For each leave-one-out fold, a correction of the fold's outputs is fitted on the
//! held-out (novel) patient's first seconds with the therapist and scored on that patient's
//! later windows, the same windows for every span; for the all-dyads model, one correction per
//! known patient is fitted on that patient's training windows and scored on the test windows.
//! The corrections are `dyad_calibration`'s, the formula the robot node applies.

mod error;
mod heads;
mod job;
mod score;
mod stage;

pub use error::CalibrateError;
pub use job::CalibrateJob;
pub use stage::{
    calibrate_stage, Calibrations, Entry, CALIBRATED_BASELINE_KEY, CALIBRATED_KEY, CALIBRATIONS_FILE,
    IDENTITY_KEY,
};
