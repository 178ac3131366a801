use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    #[error(transparent)]
    Lstm(#[from] dyad_lstm::LstmError),
    #[error(transparent)]
    Windows(#[from] dyad_windows::WindowError),
    #[error(transparent)]
    Bundle(#[from] dyad_bundle::BundleError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error(transparent)]
    Calibrate(#[from] dyad_calibrate::CalibrateError),
    #[error(
        "the calibrate stage fitted no {method} calibration for fold {fold}{}; set `package.calibration_method` to one of `calibrate.methods` and, for a leave-one-out fold, `package.calibration_seconds` to one of `calibrate.seconds` above 0",
        if fold == "all" || fold == "identity" { String::new() } else { format!(" at {seconds} s") }
    )]
    NoCalibration {
        fold: String,
        method: String,
        seconds: f64,
    },
    #[error("package.patient = {patient:?}: the identity model knows {known}; name one of them")]
    UnknownPatient { patient: String, known: String },
    #[error("fold {fold} has no test windows to take golden vectors from")]
    NoWindows { fold: String },
    /// The robot side refused the finished bundle: a file does not reproduce golden.json.
    #[error("the bundle in {dir} does not open as the robot node opens it: {message}")]
    Refused { dir: PathBuf, message: String },
}

impl PackageError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> PackageError {
        PackageError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}
