//! The k-means start of EM: hard labels that become the first responsibilities, as in
//! scikit-learn's `GaussianMixture(init_params="kmeans")`.

use linfa::traits::{Fit, Predict};
use linfa::DatasetBase;
use linfa_clustering::KMeans;
use ndarray::Array2;
use rand_xoshiro::rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256Plus;

use crate::GmmError;

/// linfa's defaults, which are also scikit-learn's `KMeans` iteration cap (its tolerance is
/// relative to the data's variance, linfa's absolute; both stop long before the cap here).
const MAX_ITER: u64 = 300;
const TOLERANCE: f64 = 1e-4;

/// The k-means cluster of each row of `records` (rows × dims): the best of `runs` k-means++ runs
/// by inertia, seeded by `seed`, so the same inputs always give the same labels.
pub(crate) fn kmeans_labels(
    records: &Array2<f64>,
    components: usize,
    runs: u64,
    seed: u64,
) -> Result<Vec<usize>, GmmError> {
    let dataset = DatasetBase::from(records.view());
    let model = KMeans::params_with_rng(components, Xoshiro256Plus::seed_from_u64(seed))
        .n_runs(usize::try_from(runs).unwrap_or(usize::MAX))
        .max_n_iterations(MAX_ITER)
        .tolerance(TOLERANCE)
        .fit(&dataset)
        .map_err(|e| GmmError::Fit {
            components,
            message: format!("linfa's k-means initialisation failed ({e})"),
            hint: "use fewer `components` or another `seed`",
        })?;
    Ok(model.predict(records).to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    fn records() -> Array2<f64> {
        let rows = synthetic::truth().sample(2000, 4);
        Array2::from_shape_vec((rows.len(), rows[0].len()), rows.concat()).unwrap()
    }

    #[test]
    fn labels_are_in_range_and_reproducible() {
        let x = records();
        let labels = kmeans_labels(&x, 4, 1, 7).unwrap();
        assert_eq!(labels.len(), x.nrows());
        assert!(labels.iter().all(|&l| l < 4));
        assert_eq!(labels, kmeans_labels(&x, 4, 1, 7).unwrap());
    }

    #[test]
    fn every_cluster_of_the_four_component_truth_gets_points() {
        // A start that left a cluster empty would make EM fail on its first M-step.
        let labels = kmeans_labels(&records(), 4, 1, 7).unwrap();
        for c in 0..4 {
            assert!(labels.iter().filter(|&&l| l == c).count() > 100, "cluster {c}");
        }
    }

    #[test]
    fn several_runs_are_accepted() {
        let x = records();
        assert_eq!(kmeans_labels(&x, 3, 3, 7).unwrap().len(), x.nrows());
    }
}
