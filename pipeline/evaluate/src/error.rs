use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("fold `{name}`: not `all` or PT1..PT{dyads} of this experiment")]
    Fold { name: String, dyads: usize },
    #[error("`dyads` lists dyad {dyad} twice: fold names PTk would be ambiguous; list each dyad once")]
    DuplicateDyad { dyad: u32 },
    #[error(
        "no fold evaluation among the inputs: the evaluate stage needs at least one `fold_<name>` input"
    )]
    NoFold,
    #[error(transparent)]
    Calibrate(#[from] dyad_calibrate::CalibrateError),
    #[error(transparent)]
    Lstm(#[from] dyad_lstm::LstmError),
    #[error(transparent)]
    Windows(#[from] dyad_windows::WindowError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
}

impl EvaluateError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> EvaluateError {
        EvaluateError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}
