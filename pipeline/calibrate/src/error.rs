use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum CalibrateError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("fold `{name}`: not `all` or PT1..PT{dyads} of this experiment")]
    Fold { name: String, dyads: usize },
    #[error("calibrate parameters: {0}")]
    Job(String),
    #[error(
        "fold {fold}: dyad {dyad} has {seconds:.1} s of windowed data, and the longest calibration span ({longest} s) leaves no test window after it; shorten `calibrate.seconds`"
    )]
    NoTestWindows {
        fold: String,
        dyad: u32,
        seconds: f64,
        longest: f64,
    },
    #[error("no fold among the inputs: the calibrate stage needs `fold_<name>` inputs (lstm jobs)")]
    NoFold,
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
    #[error(transparent)]
    Lstm(#[from] dyad_lstm::LstmError),
    #[error(transparent)]
    Windows(#[from] dyad_windows::WindowError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
}

impl CalibrateError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> CalibrateError {
        CalibrateError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}
