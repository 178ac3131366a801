use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("closedloop parameters: {0}")]
    Job(String),
    #[error("the closed-loop trials need fold `{fold}` (an lstm job's output) among the inputs: {why}")]
    MissingFold { fold: String, why: &'static str },
    #[error(transparent)]
    Param(#[from] dyad_params::ParamError),
    #[error(transparent)]
    Sim(#[from] dyad_sim::SimError),
    #[error(transparent)]
    Lstm(#[from] dyad_lstm::LstmError),
    #[error(transparent)]
    Calibrate(#[from] dyad_calibrate::CalibrateError),
    #[error(transparent)]
    Windows(#[from] dyad_windows::WindowError),
    #[error(transparent)]
    Node(#[from] dyad_node::NodeError),
    #[error("the native kernel: {0}")]
    Kernel(#[from] dyad_kernel::KernelError),
    #[error("a patient's heads: {0}")]
    Weights(#[from] dyad_kernel::WeightsError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
}

impl ClosedLoopError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> ClosedLoopError {
        ClosedLoopError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}
