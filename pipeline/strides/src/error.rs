use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum StridesError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
    #[error(
        "no stride found in any session: check the foot sensors or set segment.heel_strikes = \"kinematics\""
    )]
    NoStride,
}
