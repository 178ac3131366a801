//! Training settings of the Synthetic Therapist, validated before anything is trained.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    Constant,
    /// Cosine decay from the learning rate to zero over the epochs.
    Cosine,
}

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
}

impl Default for LstmParams {
    fn default() -> Self {
        LstmParams {
            epochs: 150,
            batch_size: 256,
            learning_rate: 1e-5,
            seed: 7,
            patience: 0,
            schedule: Schedule::Constant,
            normalise: false,
            device: "cpu".into(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LstmError {
    #[error("`{key}` = {value}: {fix}")]
    Param {
        key: &'static str,
        value: String,
        fix: &'static str,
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
}

#[derive(Clone, Debug)]
pub struct ValidLstmParams(pub(crate) LstmParams);

impl ValidLstmParams {
    pub fn get(&self) -> &LstmParams {
        &self.0
    }
}

impl LstmParams {
    pub fn validate(self) -> Result<ValidLstmParams, LstmError> {
        let bad = |key, value: String, fix| Err(LstmError::Param { key, value, fix });
        if self.epochs == 0 {
            return bad("epochs", "0".into(), "use 1 or more (the paper: 150)");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "0".into(), "use 1 or more (the paper: 256)");
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0) {
            return bad(
                "learning_rate",
                self.learning_rate.to_string(),
                "use a value in (0, 1) (the paper: 1e-5)",
            );
        }
        match self.device.as_str() {
            "cpu" => {}
            "cuda" if tch::Cuda::is_available() => {}
            "cuda" => return bad("device", "\"cuda\"".into(), "no CUDA device here: use \"cpu\""),
            other => return bad("device", format!("{other:?}"), "use \"cpu\" or \"cuda\""),
        }
        Ok(ValidLstmParams(self))
    }
}
