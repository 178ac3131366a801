use serde::{Deserialize, Serialize};

use crate::marginal::Marginal;
use crate::GmmError;

/// A Gaussian mixture with full covariances: Σₖ wₖ N(x; μₖ, Σₖ). Plain vectors so it saves as
/// JSON and loads in any language; `check` says whether a loaded one is usable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mixture {
    /// wₖ, one per component.
    pub weights: Vec<f64>,
    /// μₖ, components × dims.
    pub means: Vec<Vec<f64>>,
    /// Σₖ, components × dims × dims.
    pub covariances: Vec<Vec<Vec<f64>>>,
}

impl Mixture {
    pub fn dims(&self) -> usize {
        self.means.first().map_or(0, Vec::len)
    }

    pub fn components(&self) -> usize {
        self.weights.len()
    }

    /// Shapes agree, values are finite, weights are non-negative with a positive one, and each
    /// covariance is symmetric and positive definite.
    pub fn check(&self) -> Result<(), GmmError> {
        self.factored().map(|_| ())
    }

    /// `check`, keeping the factors it computes to prove positive definiteness.
    fn factored(&self) -> Result<Marginal, GmmError> {
        let (k, d) = (self.components(), self.dims());
        let bad = |msg: String| Err(GmmError::InvalidMixture(msg));
        if k == 0 || d == 0 {
            return bad(format!("{k} components of {d} dims: need at least 1 of each"));
        }
        if self.means.len() != k || self.covariances.len() != k {
            return bad(format!(
                "{k} weights but {} means and {} covariances",
                self.means.len(),
                self.covariances.len()
            ));
        }
        if self.weights.iter().any(|w| !(w.is_finite() && *w >= 0.0))
            || self.weights.iter().all(|w| *w == 0.0)
        {
            return bad(format!(
                "weights {:?}: need finite values >= 0, at least one > 0",
                self.weights
            ));
        }
        for (c, (mean, cov)) in self.means.iter().zip(&self.covariances).enumerate() {
            if mean.len() != d || cov.len() != d || cov.iter().any(|row| row.len() != d) {
                return bad(format!("component {c}: mean or covariance is not of {d} dims"));
            }
            if mean.iter().chain(cov.iter().flatten()).any(|v| !v.is_finite()) {
                return bad(format!("component {c}: non-finite mean or covariance"));
            }
            for i in 0..d {
                for j in 0..i {
                    // Round-off from the fit leaves ~1e-16 asymmetry; anything larger is a wrong matrix.
                    let scale = (cov[i][i] * cov[j][j]).abs().sqrt();
                    if (cov[i][j] - cov[j][i]).abs() > 1e-9 * scale {
                        return bad(format!(
                            "component {c}: covariance is not symmetric at ({i}, {j})"
                        ));
                    }
                }
            }
        }
        Marginal::new(self, &(0..d).collect::<Vec<_>>())
    }

    /// ln p(x), computed with Cholesky factors and log-sum-exp so that a point far from every
    /// component gives a large negative number, not -∞. NaN if the mixture fails `check`.
    ///
    /// # Panics
    /// If `x.len() != self.dims()`.
    pub fn log_density(&self, x: &[f64]) -> f64 {
        self.mean_log_likelihood(std::slice::from_ref(&x.to_vec()))
    }

    /// Mean of `log_density` over the points: what scikit-learn's `GaussianMixture.score` returns.
    /// NaN if `data` is empty or the mixture fails `check`.
    ///
    /// # Panics
    /// If a point's length is not `self.dims()`.
    pub fn mean_log_likelihood(&self, data: &[Vec<f64>]) -> f64 {
        let d = self.dims();
        let Ok(marginal) = self.factored() else {
            return f64::NAN;
        };
        if data.is_empty() {
            return f64::NAN;
        }
        let mut terms = vec![0.0; self.components()];
        let mut whitened = vec![0.0; d];
        let total: f64 = data
            .iter()
            .map(|x| {
                assert_eq!(
                    x.len(),
                    d,
                    "point of {} values for a mixture of {d} dims",
                    x.len()
                );
                marginal.log_density(x, &mut terms, &mut whitened)
            })
            .sum();
        total / data.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Component = (f64, Vec<f64>, Vec<Vec<f64>>);

    fn gaussian(w: f64, mean: [f64; 2], cov: [[f64; 2]; 2]) -> Component {
        (w, mean.to_vec(), cov.iter().map(|r| r.to_vec()).collect())
    }

    fn mixture(parts: &[Component]) -> Mixture {
        Mixture {
            weights: parts.iter().map(|p| p.0).collect(),
            means: parts.iter().map(|p| p.1.clone()).collect(),
            covariances: parts.iter().map(|p| p.2.clone()).collect(),
        }
    }

    /// ln N(x; μ, Σ) for 2-D, written out with the explicit 2×2 inverse.
    fn by_hand(mean: &[f64], cov: &[Vec<f64>], x: &[f64]) -> f64 {
        let (a, b, c) = (cov[0][0], cov[0][1], cov[1][1]);
        let det = a * c - b * b;
        let (dx, dy) = (x[0] - mean[0], x[1] - mean[1]);
        let quad = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
        -(2.0 * std::f64::consts::PI).ln() - 0.5 * det.ln() - 0.5 * quad
    }

    #[test]
    fn log_density_of_one_2d_gaussian_matches_hand_value() {
        let m = mixture(&[gaussian(1.0, [1.0, -1.0], [[2.0, 0.6], [0.6, 1.0]])]);
        // det = 1.64, quadratic form = 3.85 / 1.64.
        let want = -(2.0 * std::f64::consts::PI).ln() - 0.5 * 1.64f64.ln() - 0.5 * (3.85 / 1.64);
        assert!((m.log_density(&[0.5, 0.2]) - want).abs() < 1e-12);
        assert!(
            (m.log_density(&[0.5, 0.2]) - by_hand(&m.means[0], &m.covariances[0], &[0.5, 0.2])).abs() < 1e-12
        );
    }

    #[test]
    fn log_density_of_two_components_is_log_of_weighted_sum() {
        let m = mixture(&[
            gaussian(0.3, [0.0, 0.0], [[1.0, 0.2], [0.2, 0.5]]),
            gaussian(0.7, [2.0, 1.0], [[0.4, -0.1], [-0.1, 0.9]]),
        ]);
        for x in [[0.1, 0.2], [1.0, 0.5], [3.0, -1.0]] {
            let p = 0.3 * by_hand(&m.means[0], &m.covariances[0], &x).exp()
                + 0.7 * by_hand(&m.means[1], &m.covariances[1], &x).exp();
            assert!((m.log_density(&x) - p.ln()).abs() < 1e-12, "at {x:?}");
        }
        let data = vec![vec![0.1, 0.2], vec![3.0, -1.0]];
        let mean = (m.log_density(&data[0]) + m.log_density(&data[1])) / 2.0;
        assert!((m.mean_log_likelihood(&data) - mean).abs() < 1e-12);
    }

    #[test]
    fn log_density_far_away_is_finite_and_follows_the_widest_component() {
        let m = mixture(&[
            gaussian(0.5, [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]]),
            gaussian(0.5, [0.0, 0.0], [[4.0, 0.0], [0.0, 4.0]]),
        ]);
        let x = [300.0, -400.0];
        let got = m.log_density(&x);
        // exp() of either term underflows to 0 here, so a naive sum would give -inf.
        assert!(by_hand(&m.means[1], &m.covariances[1], &x) < -745.0);
        let want = 0.5f64.ln() + by_hand(&m.means[1], &m.covariances[1], &x);
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }

    #[test]
    fn check_rejects_malformed_mixtures() {
        let good = mixture(&[gaussian(1.0, [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]])]);
        assert!(good.check().is_ok());
        let mut m = good.clone();
        m.covariances[0][0][1] = 2.0;
        assert!(m.check().unwrap_err().to_string().contains("not symmetric"));
        m.covariances[0][1][0] = 2.0;
        assert!(m
            .check()
            .unwrap_err()
            .to_string()
            .contains("not positive definite"));
        assert!(m.log_density(&[0.0, 0.0]).is_nan());
        let mut m = good.clone();
        m.weights[0] = 0.0;
        assert!(m.check().is_err());
        let mut m = good;
        m.means[0].push(1.0);
        assert!(m.check().is_err());
    }

    #[test]
    fn mixture_round_trips_through_json() {
        let m = mixture(&[
            gaussian(0.3, [0.1, 1.0 / 3.0], [[1.0, 0.2], [0.2, 0.5]]),
            gaussian(0.7, [2.0, 1.0], [[0.4, -0.1], [-0.1, 0.9]]),
        ]);
        let back: Mixture = serde_json::from_str(&serde_json::to_string(&m).unwrap()).unwrap();
        assert_eq!(back, m);
    }
}
