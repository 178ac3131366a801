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
        use dyad_params::gmm as table;
        Self {
            components: table::default_components(),
            max_iter: table::default_max_iter(),
            tolerance: table::default_tolerance(),
            reg_covar: table::default_reg_covar(),
            n_init: table::default_n_init(),
            kmeans_runs: 1,
            seed: dyad_params::DEFAULT_SEED,
        }
    }
}

/// The fit's settings of the `[gmm]` table (the table adds `candidates`; `kmeans_runs` is not
/// an experiment key and keeps its default).
impl From<&dyad_params::gmm::GmmStage> for GmmParams {
    fn from(t: &dyad_params::gmm::GmmStage) -> Self {
        GmmParams {
            components: t.components,
            max_iter: t.max_iter,
            tolerance: t.tolerance,
            reg_covar: t.reg_covar,
            n_init: t.n_init,
            seed: t.seed,
            ..GmmParams::default()
        }
    }
}

impl GmmParams {
    /// The fit's ranges are `dyad_params::gmm::check_fit`, the ones the `[gmm]` table of an
    /// experiment is checked against too; `kmeans_runs` is this crate's own.
    pub fn validate(self) -> Result<ValidGmmParams, GmmError> {
        let p = &self;
        dyad_params::gmm::check_fit(p.components, p.max_iter, p.tolerance, p.reg_covar, p.n_init)?;
        if self.kmeans_runs == 0 {
            return Err(dyad_params::ParamError::new(
                "kmeans_runs",
                self.kmeans_runs,
                "use 1 or more (the default is 1, as scikit-learn's GaussianMixture)",
            )
            .into());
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
                "`components` = 0: use 1..=100 (the paper uses 10)",
            ),
            (
                GmmParams { components: 101, ..d },
                "`components` = 101: use 1..=100 (the paper uses 10)",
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
