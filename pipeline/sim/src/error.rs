use std::path::PathBuf;

/// Everything that can go wrong in `dyad simulate`.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("invalid simulation parameter `{field}` = {value}: {fix}")]
    InvalidParam {
        field: &'static str,
        value: String,
        fix: String,
    },

    #[error(
        "output folder {path} already holds other files (e.g. {example}); \
         choose an empty or new folder, or pass --overwrite to replace a previous `dyad simulate` output"
    )]
    OutputNotEmpty { path: PathBuf, example: String },

    #[error(
        "output folder {path} holds {example}, which `dyad simulate` did not write; \
         --overwrite only replaces a previous simulation's files: choose another folder"
    )]
    ForeignFiles { path: PathBuf, example: String },

    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("cannot write MCAP file {path}: {message}")]
    Mcap { path: PathBuf, message: String },
}

impl SimError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> SimError {
        let path = path.into();
        move |source| SimError::Io { path, source }
    }
}
