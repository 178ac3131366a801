//! EM's M-step: the mixture that maximises the expected log-likelihood for given
//! responsibilities. Also builds EM's starting mixture from the k-means labels.

use crate::columns::Columns;
use crate::{GmmError, Mixture};

/// p(component | point), component-major (components × points) so that each component's
/// responsibilities are one contiguous run, like the data's columns.
pub(crate) struct Responsibilities {
    pub(crate) points: usize,
    pub(crate) values: Vec<f64>,
}

impl Responsibilities {
    /// One-hot: each point belongs wholly to its k-means cluster.
    pub(crate) fn from_labels(labels: &[usize], components: usize) -> Self {
        let points = labels.len();
        let mut values = vec![0.0; components * points];
        for (p, &label) in labels.iter().enumerate() {
            values[label * points + p] = 1.0;
        }
        Self { points, values }
    }

    pub(crate) fn components(&self) -> usize {
        self.values.len() / self.points
    }

    /// Component `k`'s responsibility for every point.
    pub(crate) fn component(&self, k: usize) -> &[f64] {
        &self.values[k * self.points..(k + 1) * self.points]
    }
}

/// wₖ = Nₖ / N, μₖ = Σᵢ rᵢₖ xᵢ / Nₖ, Σₖ = Σᵢ rᵢₖ (xᵢ − μₖ)(xᵢ − μₖ)ᵀ / Nₖ + `reg_covar` I, with
/// Nₖ = Σᵢ rᵢₖ: scikit-learn's `_estimate_gaussian_parameters` for full covariances.
pub(crate) fn m_step(data: &Columns, resp: &Responsibilities, reg_covar: f64) -> Result<Mixture, GmmError> {
    let (k, d) = (resp.components(), data.dims());
    let mut mixture = Mixture {
        weights: Vec::with_capacity(k),
        means: Vec::with_capacity(k),
        covariances: Vec::with_capacity(k),
    };
    let mut diffs = vec![vec![0.0; data.points()]; d];
    let mut weighted = vec![vec![0.0; data.points()]; d];
    let ones = vec![1.0; data.points()];
    for c in 0..k {
        let r = resp.component(c);
        let nk = dot(r, &ones);
        // linfa's threshold. scikit-learn instead adds 10 ε to every Nₖ and keeps a component
        // with no points (mean 0, covariance reg_covar I); an error says what to change instead.
        if nk.is_nan() || nk < 10.0 * f64::EPSILON {
            return Err(GmmError::Fit {
                components: k,
                message: format!("EM left component {c} with no points"),
                hint: "use fewer `components` or another `seed`",
            });
        }
        let mean: Vec<f64> = (0..d).map(|j| dot(r, data.column(j)) / nk).collect();
        for j in 0..d {
            for (((di, wi), x), ri) in diffs[j]
                .iter_mut()
                .zip(&mut weighted[j])
                .zip(data.column(j))
                .zip(r)
            {
                *di = x - mean[j];
                *wi = ri * *di;
            }
        }
        let mut cov = vec![vec![0.0; d]; d];
        // Lower triangle, mirrored: Σₖ comes out exactly symmetric.
        for i in 0..d {
            for j in 0..=i {
                cov[i][j] = dot(&weighted[i], &diffs[j]) / nk;
                cov[j][i] = cov[i][j];
            }
            cov[i][i] += reg_covar;
        }
        mixture.weights.push(nk / data.points() as f64);
        mixture.means.push(mean);
        mixture.covariances.push(cov);
    }
    Ok(mixture)
}

/// Σ aᵢ bᵢ over eight running sums: one sum is a chain of dependent additions that the compiler
/// may not reorder, and it made this M-step several times slower than its arithmetic.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut sums = [0.0; LANES];
    let (a_body, b_body) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f64 = a_body
        .remainder()
        .iter()
        .zip(b_body.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in a_body.zip(b_body) {
        for ((s, a), b) in sums.iter_mut().zip(a).zip(b) {
            *s += a * b;
        }
    }
    sums.iter().sum::<f64>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points() -> Columns {
        Columns::from_rows(&[vec![0.0, 0.0], vec![2.0, 0.0], vec![0.0, 4.0], vec![10.0, 10.0]])
    }

    #[test]
    fn hard_labels_give_each_clusters_sample_mean_and_biased_covariance() {
        let resp = Responsibilities::from_labels(&[0, 0, 0, 1], 2);
        let m = m_step(&points(), &resp, 0.5).unwrap();
        assert_eq!(m.weights, vec![0.75, 0.25]);
        assert_eq!(m.means, vec![vec![2.0 / 3.0, 4.0 / 3.0], vec![10.0, 10.0]]);
        // By hand: deviations (-2/3, -4/3), (4/3, -4/3), (-2/3, 8/3), divided by 3, not 2.
        let c = &m.covariances[0];
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(c[0][0], 8.0 / 9.0 + 0.5), "{c:?}");
        assert!(close(c[1][1], 32.0 / 9.0 + 0.5), "{c:?}");
        assert!(close(c[0][1], -8.0 / 9.0) && c[0][1] == c[1][0], "{c:?}");
        // A single point: only the regularisation is left.
        assert_eq!(m.covariances[1], vec![vec![0.5, 0.0], vec![0.0, 0.5]]);
    }

    #[test]
    fn soft_responsibilities_weight_the_points() {
        // Component-major: component 0 holds (0.75, 0.25) of the two points, component 1 the rest.
        let resp = Responsibilities {
            points: 2,
            values: vec![0.75, 0.25, 0.25, 0.75],
        };
        let m = m_step(&Columns::from_rows(&[vec![0.0], vec![4.0]]), &resp, 0.0).unwrap();
        assert_eq!(m.weights, vec![0.5, 0.5]);
        assert_eq!(m.means, vec![vec![1.0], vec![3.0]]);
        // 0.75·1² + 0.25·3² over 1.
        assert_eq!(m.covariances[0], vec![vec![3.0]]);
    }

    #[test]
    fn dot_adds_every_product_including_the_tail() {
        let a: Vec<f64> = (1..=19).map(f64::from).collect();
        let ones = vec![1.0; 19];
        assert_eq!(dot(&a, &ones), 190.0);
        assert_eq!(dot(&a[..3], &a[..3]), 14.0);
    }

    #[test]
    fn a_component_with_no_points_names_the_parameters_to_change() {
        let resp = Responsibilities::from_labels(&[0, 0, 0, 0], 2);
        let err = m_step(&points(), &resp, 1e-6).unwrap_err();
        assert_eq!(
            err.to_string(),
            "could not fit 2 components: EM left component 1 with no points; use fewer \
             `components` or another `seed`"
        );
    }
}
