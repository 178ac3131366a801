use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SilError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Experiment { path: PathBuf, message: String },
    #[error("--patient {id}: {fix}")]
    Patient { id: String, fix: String },
    #[error("--seconds {0}: use more than 1 second (the window alone takes 150 ms to fill)")]
    Seconds(f64),
    #[error("the node's flags (after --): {0}")]
    NodeArgs(String),
    #[error("DDS: {0}")]
    Dds(String),
    #[error("no node answered on domain {domain} within {waited_s} s: {what}")]
    NoNode {
        domain: u16,
        waited_s: f64,
        what: String,
    },
    #[error(transparent)]
    Node(#[from] dyad_node::NodeError),
    #[error(transparent)]
    ClosedLoop(#[from] dyad_closedloop::ClosedLoopError),
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
}

impl SilError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> SilError {
        SilError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}
