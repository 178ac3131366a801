use serde::{Deserialize, Serialize};

use crate::GmmError;

/// Settings of the EM fit. The defaults are scikit-learn's `GaussianMixture` defaults, except
/// `components` (the paper's 10) and `seed`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GmmParams {
    pub components: usize,
    pub max_iter: u64,
    /// EM stops when the mean log-likelihood changes by less than this between iterations.
    pub tolerance: f64,
    /// Added to every covariance diagonal so that no component collapses onto a point.
    pub reg_covar: f64,
    /// Independent k-means initialisations; the fit with the best training likelihood is kept.
    pub n_init: u64,
    /// k-means++ runs inside each initialisation; the one with the lowest inertia starts EM.
    /// 1 as in scikit-learn's `GaussianMixture`; linfa's `GaussianMixtureModel` hard-wires 10,
    /// which made the initialisation ~90 % of the fit's time (BENCHMARKS.md).
    pub kmeans_runs: u64,
    pub seed: u64,
}

impl Default for GmmParams {
    fn default() -> Self {
        Self {
            components: 10,
            max_iter: 200,
            tolerance: 1e-4,
            reg_covar: 1e-6,
            n_init: 1,
            kmeans_runs: 1,
            seed: 7,
        }
    }
}

impl GmmParams {
    pub fn validate(self) -> Result<ValidGmmParams, GmmError> {
        let invalid = |name, value: &dyn ToString, fix| {
            Err(GmmError::InvalidParameter {
                name,
                value: value.to_string(),
                fix,
            })
        };
        if self.components == 0 {
            return invalid(
                "components",
                &self.components,
                "use 1 or more (the paper uses 10)",
            );
        }
        if self.max_iter == 0 {
            return invalid("max_iter", &self.max_iter, "use 1 or more (the default is 200)");
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return invalid(
                "tolerance",
                &self.tolerance,
                "use a finite value above 0 (the default is 1e-4)",
            );
        }
        if !(self.reg_covar.is_finite() && self.reg_covar >= 0.0) {
            return invalid(
                "reg_covar",
                &self.reg_covar,
                "use a finite value of 0 or more (the default is 1e-6)",
            );
        }
        if self.n_init == 0 {
            return invalid("n_init", &self.n_init, "use 1 or more (the default is 1)");
        }
        if self.kmeans_runs == 0 {
            return invalid(
                "kmeans_runs",
                &self.kmeans_runs,
                "use 1 or more (the default is 1, as scikit-learn's GaussianMixture)",
            );
        }
        Ok(ValidGmmParams(self))
    }
}

/// `GmmParams` that passed `validate`; the only form `fit` accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidGmmParams(GmmParams);

impl ValidGmmParams {
    pub fn params(&self) -> &GmmParams {
        &self.0
    }

    pub(crate) fn with_components(self, components: usize) -> Result<Self, GmmError> {
        GmmParams { components, ..self.0 }.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_the_paper_and_sklearn() {
        let p = GmmParams::default().validate().unwrap();
        assert_eq!(p.params().components, 10);
        assert_eq!((p.params().max_iter, p.params().n_init), (200, 1));
        assert_eq!((p.params().tolerance, p.params().reg_covar), (1e-4, 1e-6));
    }

    #[test]
    fn validation_errors_name_the_key_and_the_fix() {
        let d = GmmParams::default();
        let cases = [
            (
                GmmParams { components: 0, ..d },
                "`components` = 0: use 1 or more (the paper uses 10)",
            ),
            (GmmParams { max_iter: 0, ..d }, "`max_iter` = 0: use 1 or more"),
            (
                GmmParams { tolerance: 0.0, ..d },
                "`tolerance` = 0: use a finite value above 0",
            ),
            (
                GmmParams {
                    tolerance: f64::NAN,
                    ..d
                },
                "`tolerance` = NaN",
            ),
            (
                GmmParams {
                    reg_covar: -1e-6,
                    ..d
                },
                "`reg_covar` = -0.000001: use a finite value of 0 or more",
            ),
            (GmmParams { n_init: 0, ..d }, "`n_init` = 0: use 1 or more"),
            (
                GmmParams { kmeans_runs: 0, ..d },
                "`kmeans_runs` = 0: use 1 or more (the default is 1, as scikit-learn's",
            ),
        ];
        for (params, want) in cases {
            let got = params.validate().unwrap_err().to_string();
            assert!(got.starts_with(want), "{got:?} should start with {want:?}");
        }
    }

    #[test]
    fn kmeans_runs_defaults_to_sklearns_single_run() {
        assert_eq!(GmmParams::default().validate().unwrap().params().kmeans_runs, 1);
    }

    #[test]
    fn params_read_from_json_fill_defaults_and_reject_typos() {
        let p: GmmParams = serde_json::from_str(r#"{"components": 4}"#).unwrap();
        assert_eq!(
            p,
            GmmParams {
                components: 4,
                ..GmmParams::default()
            }
        );
        assert!(serde_json::from_str::<GmmParams>(r#"{"component": 4}"#).is_err());
    }
}
