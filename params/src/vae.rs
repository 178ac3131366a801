//! `[vae]`: the per-joint stride VAE (the paper: batch 256, up to 1000 epochs, patience 20,
//! 70/30 split).

use crate::error::{at_least_one, finite, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeParams {
    /// Harmonics of the Fourier decoder (coefficients a_0, a_k, b_k for k = 1..n).
    #[serde(default = "default_harmonics")]
    pub harmonics: usize,
    /// Width of the dense layers.
    #[serde(default = "default_hidden")]
    pub hidden: usize,
    /// Weight of the KL term against the reconstruction MSE (on normalised strides).
    #[serde(default = "default_kl")]
    pub kl_weight: f64,
    #[serde(default = "default_lr")]
    pub learning_rate: f64,
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    #[serde(default = "default_epochs")]
    pub max_epochs: usize,
    /// Epochs without a better validation loss before training stops.
    #[serde(default = "default_patience")]
    pub patience: usize,
    /// Fraction of stride pairs held out for validation (the paper: 0.3).
    #[serde(default = "default_validation_fraction")]
    pub validation_fraction: f64,
    #[serde(default = "crate::default_seed")]
    pub seed: u64,
}

fn default_harmonics() -> usize {
    8
}
fn default_hidden() -> usize {
    64
}
fn default_kl() -> f64 {
    1e-3
}
fn default_lr() -> f64 {
    1e-3
}
fn default_batch() -> usize {
    256
}
fn default_epochs() -> usize {
    1000
}
fn default_patience() -> usize {
    20
}
fn default_validation_fraction() -> f64 {
    0.3
}

impl Default for VaeParams {
    fn default() -> Self {
        VaeParams {
            harmonics: default_harmonics(),
            hidden: default_hidden(),
            kl_weight: default_kl(),
            learning_rate: default_lr(),
            batch_size: default_batch(),
            max_epochs: default_epochs(),
            patience: default_patience(),
            validation_fraction: default_validation_fraction(),
            seed: crate::DEFAULT_SEED,
        }
    }
}

impl VaeParams {
    pub fn check(&self) -> Result<(), ParamError> {
        if !(1..=49).contains(&self.harmonics) {
            return Err(ParamError::new(
                "harmonics",
                self.harmonics,
                "use 1..=49 (100 samples per stride)",
            ));
        }
        if !(4..=4096).contains(&self.hidden) {
            return Err(ParamError::new("hidden", self.hidden, "use 4..=4096"));
        }
        let kl = self.kl_weight;
        finite(
            "kl_weight",
            kl,
            kl >= 0.0,
            "use 0 or a small positive weight (1e-3)",
        )?;
        let lr = self.learning_rate;
        finite(
            "learning_rate",
            lr,
            lr > 0.0 && lr < 1.0,
            "use a value in (0, 1), e.g. 1e-3",
        )?;
        at_least_one(
            "batch_size",
            self.batch_size as u64,
            "use 1 or more (the paper: 256)",
        )?;
        at_least_one(
            "max_epochs",
            self.max_epochs as u64,
            "use 1 or more (the paper: up to 1000)",
        )?;
        at_least_one("patience", self.patience as u64, "use 1 or more (the paper: 20)")?;
        let v = self.validation_fraction;
        finite(
            "validation_fraction",
            v,
            v > 0.0 && v < 1.0,
            "use a fraction in (0, 1) (the paper: 0.3)",
        )
    }
}
