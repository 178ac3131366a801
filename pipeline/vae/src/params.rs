//! VAE hyper-parameters, validated before anything is trained.

use crate::error::VaeError;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeParams {
    /// Harmonics of the Fourier decoder (coefficients a_0, a_k, b_k for k = 1..n).
    pub harmonics: usize,
    /// Width of the dense layers.
    pub hidden: usize,
    /// Weight of the KL term against the reconstruction MSE (on normalised strides).
    pub kl_weight: f64,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_epochs: usize,
    /// Epochs without a better validation loss before training stops.
    pub patience: usize,
    /// Fraction of stride pairs held out for validation (the paper: 0.3).
    pub validation_fraction: f64,
    pub seed: u64,
}

impl Default for VaeParams {
    fn default() -> Self {
        VaeParams {
            harmonics: 8,
            hidden: 64,
            kl_weight: 1e-3,
            learning_rate: 1e-3,
            batch_size: 256,
            max_epochs: 1000,
            patience: 20,
            validation_fraction: 0.3,
            seed: 7,
        }
    }
}

#[derive(Clone, Debug)]
pub struct ValidVaeParams(pub(crate) VaeParams);

impl ValidVaeParams {
    pub fn get(&self) -> &VaeParams {
        &self.0
    }
}

impl VaeParams {
    pub fn validate(self) -> Result<ValidVaeParams, VaeError> {
        let bad = |key, value: String, fix| Err(VaeError::Param { key, value, fix });
        if !(1..=49).contains(&self.harmonics) {
            return bad(
                "harmonics",
                self.harmonics.to_string(),
                "use 1..=49 (100 samples per stride)",
            );
        }
        if !(4..=4096).contains(&self.hidden) {
            return bad("hidden", self.hidden.to_string(), "use 4..=4096");
        }
        if !(self.kl_weight.is_finite() && self.kl_weight >= 0.0) {
            return bad(
                "kl_weight",
                self.kl_weight.to_string(),
                "use 0 or a small positive weight (1e-3)",
            );
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0) {
            return bad(
                "learning_rate",
                self.learning_rate.to_string(),
                "use a value in (0, 1), e.g. 1e-3",
            );
        }
        if self.batch_size == 0 {
            return bad("batch_size", "0".into(), "use 1 or more (the paper: 256)");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", "0".into(), "use 1 or more (the paper: up to 1000)");
        }
        if self.patience == 0 {
            return bad("patience", "0".into(), "use 1 or more (the paper: 20)");
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return bad(
                "validation_fraction",
                self.validation_fraction.to_string(),
                "use a fraction in (0, 1) (the paper: 0.3)",
            );
        }
        Ok(ValidVaeParams(self))
    }
}
