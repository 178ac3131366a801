//! The Synthetic Therapist's windows. Input: 50 samples of the patient's joint positions and
//! velocities ending at t; target: the therapist's over [t − 24, t + 25] (the authors' "future"
//! layout), therapist joints in their own numbering (the coupling mirrors the legs). Windows
//! never cross an episode, a session, a dyad or a gap of the synced grid (the authors' did).
//!
//! Stored as `series.f32` (little-endian f32, 16 per row: the 8 inputs then the 8 targets, rows
//! of all segments one after another) and `windows.json` (parameters, feature names, segments,
//! and the window ends). Splits: per dyad chronological 70/20/10 for the all-dyads model; for
//! leave-one-out fold k, train and validation from the other dyads (their first 70 % and next
//! 20 %) and test on all of dyad k's windows.

mod baselines;
mod build;
mod folds;
mod stage;

pub use baselines::{
    mirrored_column, mirrored_copy_rmse, phase_bins, phase_mean_rmse, PhaseMean, PHASE_BINS,
};
pub use build::{
    build_windows, read_windows, Segment, WindowError, WindowParams, WindowSet, INPUTS, SERIES_FILE, TARGETS,
    WINDOWS_FILE,
};
pub use folds::{calibration_split, fold_split, CalibrationSplit, Fold, FoldSplit, Split};
pub use stage::windows_stage;
