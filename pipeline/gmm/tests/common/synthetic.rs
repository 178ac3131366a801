//! Seeded synthetic 4-D data from a known 4-component full-covariance mixture. Shared by the unit
//! tests (through `#[path]`) and the integration tests, so it only uses plain vectors.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

pub const DIMS: usize = 4;

pub struct Truth {
    pub weights: Vec<f64>,
    pub means: Vec<Vec<f64>>,
    /// Lower-triangular L with Σ = L Lᵀ, so that sampling needs no factorisation.
    pub factors: Vec<[[f64; DIMS]; DIMS]>,
}

impl Truth {
    pub fn covariances(&self) -> Vec<Vec<Vec<f64>>> {
        self.factors
            .iter()
            .map(|l| {
                (0..DIMS)
                    .map(|i| {
                        (0..DIMS)
                            .map(|j| (0..DIMS).map(|k| l[i][k] * l[j][k]).sum())
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    pub fn sample(&self, n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        (0..n)
            .map(|_| {
                let u = uniform();
                let mut k = 0;
                let mut acc = self.weights[0];
                while u >= acc && k + 1 < self.weights.len() {
                    k += 1;
                    acc += self.weights[k];
                }
                // Box-Muller; 1 - u keeps the logarithm's argument in (0, 1].
                let z: Vec<f64> = (0..DIMS)
                    .map(|_| {
                        let (u1, u2) = (1.0 - uniform(), uniform());
                        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
                    })
                    .collect();
                let l = &self.factors[k];
                (0..DIMS)
                    .map(|i| self.means[k][i] + (0..=i).map(|j| l[i][j] * z[j]).sum::<f64>())
                    .collect()
            })
            .collect()
    }
}

/// Four overlapping, correlated components: a stand-in for [z_p, F] points.
pub fn truth() -> Truth {
    Truth {
        weights: vec![0.35, 0.25, 0.25, 0.15],
        means: vec![
            vec![0.0, 0.0, 0.0, 0.0],
            vec![3.0, 1.0, -2.0, 1.0],
            vec![-2.0, 3.0, 1.0, -1.0],
            vec![1.0, -3.0, 2.0, 2.0],
        ],
        factors: vec![
            [
                [1.0, 0.0, 0.0, 0.0],
                [0.5, 0.8, 0.0, 0.0],
                [-0.3, 0.2, 0.6, 0.0],
                [0.1, -0.4, 0.3, 0.5],
            ],
            [
                [0.7, 0.0, 0.0, 0.0],
                [-0.2, 0.6, 0.0, 0.0],
                [0.4, 0.3, 0.9, 0.0],
                [0.0, 0.2, -0.5, 0.4],
            ],
            [
                [1.2, 0.0, 0.0, 0.0],
                [0.6, 0.5, 0.0, 0.0],
                [0.0, -0.3, 0.7, 0.0],
                [-0.5, 0.1, 0.2, 0.6],
            ],
            [
                [0.5, 0.0, 0.0, 0.0],
                [0.1, 0.9, 0.0, 0.0],
                [0.2, 0.0, 0.4, 0.0],
                [0.3, 0.3, 0.1, 0.8],
            ],
        ],
    }
}
