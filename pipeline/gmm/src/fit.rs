use ndarray::Array2;

use crate::columns::Columns;
use crate::data::check_rows;
use crate::em::run_em;
use crate::init::kmeans_labels;
use crate::mstep::Responsibilities;
use crate::{GmmError, GmmParams, Mixture, ValidGmmParams};

/// Fits a full-covariance mixture to the rows of `data` by EM, started from the best of
/// `kmeans_runs` k-means++ runs (linfa's k-means), as scikit-learn's `GaussianMixture` does. The
/// same data and parameters always give the same mixture.
///
/// Initialisation `r` of `n_init` uses seed `seed + r`, and the one with the best training mean
/// log-likelihood is kept.
pub fn fit(data: &[Vec<f64>], params: &ValidGmmParams) -> Result<Mixture, GmmError> {
    let p = params.params();
    let dims = check_rows(data, "data")?;
    if data.len() < p.components {
        return Err(GmmError::TooFewPoints {
            points: data.len(),
            components: p.components,
        });
    }
    let records = Array2::from_shape_vec((data.len(), dims), data.concat()).expect("rows were checked");
    let columns = Columns::from_rows(data);
    let mut best: Option<(f64, Mixture)> = None;
    for run in 0..p.n_init {
        let mixture = fit_once(&records, &columns, p, p.seed.wrapping_add(run))?;
        if p.n_init == 1 {
            return Ok(mixture);
        }
        let ll = mixture.mean_log_likelihood(data);
        if best.as_ref().is_none_or(|(best_ll, _)| ll > *best_ll) {
            best = Some((ll, mixture));
        }
    }
    Ok(best.expect("n_init >= 1").1)
}

/// The same points twice: rows for linfa's k-means, columns for our EM.
fn fit_once(records: &Array2<f64>, columns: &Columns, p: &GmmParams, seed: u64) -> Result<Mixture, GmmError> {
    let labels = kmeans_labels(records, p.components, p.kmeans_runs, seed)?;
    let start = Responsibilities::from_labels(&labels, p.components);
    let mixture = run_em(columns, start, p)?;
    // EM's last M-step is not factored by an E-step; a covariance that lost definiteness there
    // must not reach the caller.
    mixture.check().map_err(|e| GmmError::Fit {
        components: p.components,
        message: format!("EM returned an unusable mixture ({e})"),
        hint: "raise `reg_covar` or use fewer `components`",
    })?;
    Ok(mixture)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    fn data() -> Vec<Vec<f64>> {
        synthetic::truth().sample(3000, 1)
    }

    fn params(components: usize) -> ValidGmmParams {
        GmmParams {
            components,
            ..GmmParams::default()
        }
        .validate()
        .unwrap()
    }

    #[test]
    fn same_seed_gives_the_identical_mixture() {
        let data = data();
        let a = fit(&data, &params(4)).unwrap();
        assert_eq!(a, fit(&data, &params(4)).unwrap());
        assert_eq!((a.components(), a.dims()), (4, synthetic::DIMS));
    }

    #[test]
    fn fitted_mixture_is_at_least_as_likely_as_the_truth() {
        // EM maximises the training likelihood, so with the right K it should match or beat the
        // generating mixture; weights, means or covariances mixed up in the conversion would not.
        let data = data();
        let t = synthetic::truth();
        let truth = Mixture {
            weights: t.weights.clone(),
            means: t.means.clone(),
            covariances: t.covariances(),
        };
        let fitted = fit(&data, &params(4)).unwrap();
        let (ours, best) = (
            fitted.mean_log_likelihood(&data),
            truth.mean_log_likelihood(&data),
        );
        assert!(ours > best - 1e-3, "fitted {ours} vs truth {best}");
        assert!((fitted.weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn more_initialisations_never_lower_the_training_likelihood() {
        let data = data();
        let one = fit(&data, &params(6)).unwrap().mean_log_likelihood(&data);
        let p = GmmParams {
            components: 6,
            n_init: 3,
            ..GmmParams::default()
        }
        .validate()
        .unwrap();
        let three = fit(&data, &p).unwrap().mean_log_likelihood(&data);
        assert!(three >= one, "n_init 3: {three}, n_init 1: {one}");
    }

    #[test]
    fn non_finite_input_names_the_row_and_column() {
        let mut data = data();
        data[17][2] = f64::NAN;
        let err = fit(&data, &params(4)).unwrap_err();
        assert!(
            matches!(
                err,
                GmmError::NonFinite {
                    row: 17,
                    column: 2,
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(
            err.to_string(),
            "data: row 17, column 2 is NaN: drop or impute non-finite values first"
        );
        data[17][2] = f64::INFINITY;
        assert!(fit(&data, &params(4))
            .unwrap_err()
            .to_string()
            .contains("row 17, column 2 is inf"));
    }

    #[test]
    fn a_fit_that_does_not_converge_says_which_parameter_to_raise() {
        let p = GmmParams {
            components: 4,
            max_iter: 2,
            ..GmmParams::default()
        }
        .validate()
        .unwrap();
        let err = fit(&data(), &p).unwrap_err();
        assert!(matches!(err, GmmError::Fit { components: 4, .. }), "{err}");
        assert!(
            err.to_string().contains("did not converge") && err.to_string().contains("raise `max_iter`"),
            "{err}"
        );
    }

    #[test]
    fn too_few_points_and_ragged_rows_are_rejected() {
        let data = data();
        let err = fit(&data[..3], &params(4)).unwrap_err();
        assert_eq!(
            err.to_string(),
            "3 points are too few for 4 components: use at most 3 components or more points"
        );
        let mut ragged = data[..10].to_vec();
        ragged[5].pop();
        assert!(fit(&ragged, &params(2))
            .unwrap_err()
            .to_string()
            .contains("row 5 has 3"));
        assert!(matches!(
            fit(&[], &params(1)),
            Err(GmmError::Shape { what: "data", .. })
        ));
    }
}
