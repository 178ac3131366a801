use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum VaeError {
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
    #[error("training data: {0}")]
    Data(String),
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error(transparent)]
    Strides(#[from] dyad_strides::StridesError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
}
