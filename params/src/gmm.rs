//! `[gmm]`: the force-field mixtures, full covariance on [z, F], per joint and owner.

use crate::error::{at_least_one, finite, ParamError};
use serde::{Deserialize, Serialize};

/// The most components a mixture may have.
pub const MAX_COMPONENTS: usize = 100;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GmmStage {
    #[serde(default = "default_components")]
    pub components: usize,
    /// When given, the number of components is chosen among these by validation
    /// log-likelihood (and `components` is ignored).
    #[serde(default)]
    pub candidates: Vec<usize>,
    #[serde(default = "default_max_iter")]
    pub max_iter: u64,
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    #[serde(default = "default_reg_covar")]
    pub reg_covar: f64,
    #[serde(default = "default_n_init")]
    pub n_init: u64,
    #[serde(default = "crate::default_seed")]
    pub seed: u64,
}

/// The paper's 10 components; the rest are scikit-learn's `GaussianMixture` defaults.
pub fn default_components() -> usize {
    10
}
pub fn default_max_iter() -> u64 {
    200
}
pub fn default_tolerance() -> f64 {
    1e-4
}
pub fn default_reg_covar() -> f64 {
    1e-6
}
pub fn default_n_init() -> u64 {
    1
}

impl GmmStage {
    pub fn check(&self) -> Result<(), ParamError> {
        check_fit(
            self.components,
            self.max_iter,
            self.tolerance,
            self.reg_covar,
            self.n_init,
        )?;
        if let Some(k) = self
            .candidates
            .iter()
            .find(|k| !(1..=MAX_COMPONENTS).contains(*k))
        {
            return Err(ParamError::new(
                "candidates",
                k,
                format!("list numbers of components in 1..={MAX_COMPONENTS}, e.g. [4, 6, 8, 10, 12]"),
            ));
        }
        Ok(())
    }
}

/// The ranges of one EM fit: what `dyad_gmm::GmmParams::validate` and the `[gmm]` table share.
pub fn check_fit(
    components: usize,
    max_iter: u64,
    tolerance: f64,
    reg_covar: f64,
    n_init: u64,
) -> Result<(), ParamError> {
    if !(1..=MAX_COMPONENTS).contains(&components) {
        return Err(ParamError::new(
            "components",
            components,
            format!("use 1..={MAX_COMPONENTS} (the paper uses 10)"),
        ));
    }
    at_least_one("max_iter", max_iter, "use 1 or more (the default is 200)")?;
    finite(
        "tolerance",
        tolerance,
        tolerance > 0.0,
        "use a finite value above 0 (the default is 1e-4)",
    )?;
    finite(
        "reg_covar",
        reg_covar,
        reg_covar >= 0.0,
        "use a finite value of 0 or more (the default is 1e-6)",
    )?;
    at_least_one("n_init", n_init, "use 1 or more (the default is 1)")
}
