//! Training settings of the Synthetic Therapist, validated before anything is trained.

use serde::{Deserialize, Serialize};

pub use dyad_params::lstm::{Engine, Schedule};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LstmParams {
    pub epochs: usize,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub seed: u64,
    /// Epochs without a better validation loss before stopping; 0 trains every epoch (the paper).
    pub patience: usize,
    pub schedule: Schedule,
    /// Inputs and targets scaled by their training-split mean and std (the authors used none;
    /// the packaged module takes raw units either way).
    pub normalise: bool,
    /// "cpu" or "cuda".
    pub device: String,
    /// What computes the training steps (the planner always says; see [`Engine`]).
    pub engine: Engine,
    /// The patient's identity as an input (fold `identity`): a learnt bias per patient on every
    /// gate of every model and on every output. Absent from the job's parameters when off, so
    /// the other folds' cache keys do not change.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub identity: bool,
}

impl Default for LstmParams {
    fn default() -> Self {
        use dyad_params::lstm as table;
        let device = table::default_device();
        LstmParams {
            epochs: table::default_epochs(),
            batch_size: table::default_batch(),
            learning_rate: table::default_lr(),
            seed: dyad_params::DEFAULT_SEED,
            patience: 0,
            schedule: table::default_schedule(),
            normalise: false,
            engine: Engine::default_for(&device),
            device,
            identity: false,
        }
    }
}

impl From<dyad_params::ParamError> for LstmError {
    fn from(e: dyad_params::ParamError) -> Self {
        LstmError::Param {
            key: e.key,
            value: e.value,
            fix: e.fix,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LstmError {
    #[error("`{key}` = {value}: {fix}")]
    Param {
        key: &'static str,
        value: String,
        fix: String,
    },
    #[error("{0}")]
    Data(String),
    #[error("{path}: {message}")]
    Io {
        path: std::path::PathBuf,
        message: String,
    },
    #[error("libtorch: {0}")]
    Torch(#[from] tch::TchError),
    #[error("native engine: {0}")]
    Bptt(#[from] dyad_bptt::BpttError),
    #[error(transparent)]
    Windows(#[from] dyad_windows::WindowError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
}

#[derive(Clone, Debug)]
pub struct ValidLstmParams(pub(crate) LstmParams);

impl ValidLstmParams {
    pub fn get(&self) -> &LstmParams {
        &self.0
    }
}

impl LstmParams {
    /// The ranges are `dyad_params::lstm::check_training`, the ones the `[lstm]` table of an
    /// experiment is checked against too; whether CUDA is present is checked here.
    pub fn validate(self) -> Result<ValidLstmParams, LstmError> {
        let p = &self;
        dyad_params::lstm::check_training(p.epochs, p.batch_size, p.learning_rate, &p.device, p.engine)?;
        if self.device == "cuda" && !tch::Cuda::is_available() {
            return Err(dyad_params::ParamError::new(
                "device",
                "\"cuda\"",
                "no CUDA device here: use \"cpu\"",
            )
            .into());
        }
        Ok(ValidLstmParams(self))
    }
}
