use crate::linalg::{log_sum_exp, Cholesky};
use crate::{GmmError, Mixture};

/// The mixture restricted to some dimensions, wₖ N(x; μₖ[dims], Σₖ[dims, dims]), factored once
/// so that many points cost only triangular solves.
pub(crate) struct Marginal {
    dims: Vec<usize>,
    parts: Vec<Part>,
}

struct Part {
    /// ln wₖ − ½ d ln 2π − ½ ln det Σₖ: everything in ln wₖ N(x) that does not depend on x.
    log_norm: f64,
    mean: Vec<f64>,
    chol: Cholesky,
}

impl Marginal {
    /// `mixture` must have passed `Mixture::check`; `dims` must be in range.
    pub(crate) fn new(mixture: &Mixture, dims: &[usize]) -> Result<Self, GmmError> {
        let d = dims.len();
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let parts = (0..mixture.components())
            .map(|k| {
                let cov = &mixture.covariances[k];
                let sub: Vec<f64> = dims
                    .iter()
                    .flat_map(|&i| dims.iter().map(move |&j| cov[i][j]))
                    .collect();
                let chol = Cholesky::new(&sub, d).ok_or_else(|| {
                    GmmError::InvalidMixture(format!(
                        "component {k}: covariance over dims {dims:?} is not positive definite \
                         (fit with a larger `reg_covar`)"
                    ))
                })?;
                Ok(Part {
                    log_norm: mixture.weights[k].ln() - d as f64 * half_log_2pi - 0.5 * chol.log_det(),
                    mean: dims.iter().map(|&i| mixture.means[k][i]).collect(),
                    chol,
                })
            })
            .collect::<Result<_, GmmError>>()?;
        Ok(Self {
            dims: dims.to_vec(),
            parts,
        })
    }

    pub(crate) fn dims(&self) -> usize {
        self.dims.len()
    }

    pub(crate) fn components(&self) -> usize {
        self.parts.len()
    }

    pub(crate) fn chol(&self, k: usize) -> &Cholesky {
        &self.parts[k].chol
    }

    /// ln wₖ N(x; μₖ, Σₖ), leaving Lₖ⁻¹ (x − μₖ) in `whitened` for callers that need Σₖ⁻¹ (x − μₖ).
    /// `x` holds only the marginal's dimensions.
    pub(crate) fn log_term(&self, k: usize, x: &[f64], whitened: &mut [f64]) -> f64 {
        let part = &self.parts[k];
        for ((w, xi), mi) in whitened.iter_mut().zip(x).zip(&part.mean) {
            *w = xi - mi;
        }
        part.chol.solve_lower(whitened);
        let sq: f64 = whitened.iter().map(|w| w * w).sum();
        part.log_norm - 0.5 * sq
    }

    /// ln Σₖ wₖ N(x; μₖ, Σₖ). `terms` has one slot per component, `whitened` one per dimension.
    pub(crate) fn log_density(&self, x: &[f64], terms: &mut [f64], whitened: &mut [f64]) -> f64 {
        for (k, t) in terms.iter_mut().enumerate() {
            *t = self.log_term(k, x, whitened);
        }
        log_sum_exp(terms)
    }
}
