//! Expectation-maximisation for a full-covariance mixture from a given start. Ours rather than
//! linfa's `GaussianMixtureModel`, which cannot start from given responsibilities and so forces
//! its own 10-run k-means on every fit.

use crate::columns::Columns;
use crate::linalg::Cholesky;
use crate::mstep::{m_step, Responsibilities};
use crate::{GmmError, GmmParams, Mixture};

/// Runs EM from `resp` until the mean log-likelihood (EM's lower bound, measured in the E-step
/// before each M-step) changes by less than `tolerance`: scikit-learn's and linfa's rule, so
/// `max_iter` and `tolerance` mean what they mean there.
pub(crate) fn run_em(data: &Columns, mut resp: Responsibilities, p: &GmmParams) -> Result<Mixture, GmmError> {
    let mut mixture = m_step(data, &resp, p.reg_covar)?;
    let mut lower_bound = f64::NEG_INFINITY;
    let mut change = f64::INFINITY;
    for _ in 0..p.max_iter {
        let previous = lower_bound;
        lower_bound = e_step(&mixture, data, &mut resp)?;
        mixture = m_step(data, &resp, p.reg_covar)?;
        change = lower_bound - previous;
        if change.abs() < p.tolerance {
            return Ok(mixture);
        }
    }
    Err(GmmError::Fit {
        components: p.components,
        message: format!(
            "EM did not converge in {} iterations (the mean log-likelihood last changed by {change:.3e})",
            p.max_iter
        ),
        hint: "raise `max_iter` or `tolerance`: this crate returns no model where scikit-learn only warns",
    })
}

/// Fills `resp` with p(component | x) for every point and returns the mean ln p(x).
/// Log-sum-exp keeps both finite for a point far from every component (linfa's E-step summed
/// exp() directly, underflowed to ln 0 and let NaN into the parameters).
pub(crate) fn e_step(
    mixture: &Mixture,
    data: &Columns,
    resp: &mut Responsibilities,
) -> Result<f64, GmmError> {
    let (n, d) = (data.points(), data.dims());
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let mut whitened = vec![0.0; n];
    // First ln wₖ N(x; μₖ, Σₖ) for every component and point, in place of the responsibilities.
    for (k, terms) in resp.values.chunks_exact_mut(n).enumerate() {
        let cov: Vec<f64> = mixture.covariances[k].concat();
        let chol = Cholesky::new(&cov, d).ok_or_else(|| GmmError::Fit {
            components: mixture.components(),
            message: format!("EM made component {k}'s covariance not positive definite"),
            hint: "raise `reg_covar` or use fewer `components`",
        })?;
        let log_norm = mixture.weights[k].ln() - d as f64 * half_log_2pi - 0.5 * chol.log_det();
        // L⁻¹ (x − μ) = L⁻¹ x − L⁻¹ μ, a row of L⁻¹ at a time, down whole columns.
        let inverse = chol.inverse_lower();
        let mut shifted = mixture.means[k].clone();
        chol.solve_lower(&mut shifted);
        terms.fill(0.0);
        for (i, row) in inverse.chunks_exact(d).enumerate() {
            whitened.fill(-shifted[i]);
            for (j, &l) in row[..=i].iter().enumerate() {
                for (w, x) in whitened.iter_mut().zip(data.column(j)) {
                    *w += l * x;
                }
            }
            for (t, w) in terms.iter_mut().zip(&whitened) {
                *t += w * w;
            }
        }
        terms.iter_mut().for_each(|t| *t = log_norm - 0.5 * *t);
    }
    // Then ln p(x) = m + ln Σₖ exp(termₖ − m), m the largest term, one exp() per term.
    let mut max = vec![f64::NEG_INFINITY; n];
    for terms in resp.values.chunks_exact(n) {
        for (m, t) in max.iter_mut().zip(terms) {
            *m = m.max(*t);
        }
    }
    let mut sum = vec![0.0; n];
    for terms in resp.values.chunks_exact_mut(n) {
        for ((t, m), s) in terms.iter_mut().zip(&max).zip(&mut sum) {
            *t = (*t - m).exp();
            *s += *t;
        }
    }
    for terms in resp.values.chunks_exact_mut(n) {
        for (t, s) in terms.iter_mut().zip(&sum) {
            *t /= s;
        }
    }
    let total: f64 = max.iter().zip(&sum).map(|(m, s)| m + s.ln()).sum();
    Ok(total / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::kmeans_labels;
    use crate::synthetic;
    use ndarray::Array2;

    fn data() -> Vec<Vec<f64>> {
        synthetic::truth().sample(2000, 5)
    }

    fn start(data: &[Vec<f64>], k: usize) -> Responsibilities {
        let x = Array2::from_shape_vec((data.len(), data[0].len()), data.concat()).unwrap();
        Responsibilities::from_labels(&kmeans_labels(&x, k, 1, 7).unwrap(), k)
    }

    #[test]
    fn e_step_returns_the_mean_log_likelihood_and_responsibilities_that_sum_to_one() {
        let data = data();
        let mut resp = start(&data, 4);
        let columns = Columns::from_rows(&data);
        let mixture = m_step(&columns, &resp, 1e-6).unwrap();
        let ll = e_step(&mixture, &columns, &mut resp).unwrap();
        // Mixture's own density (per point, through Marginal) is the independent check.
        assert!((ll - mixture.mean_log_likelihood(&data)).abs() < 1e-12);
        for p in [0, 17, 1999] {
            let total: f64 = (0..4).map(|k| resp.component(k)[p]).sum();
            assert!((total - 1.0).abs() < 1e-12, "point {p}: {total}");
        }
    }

    #[test]
    fn e_step_is_finite_for_a_point_far_from_every_component() {
        let data = data();
        let mixture = m_step(&Columns::from_rows(&data), &start(&data, 4), 1e-6).unwrap();
        let far = vec![vec![1e4, -1e4, 1e4, 1e4]];
        let mut one = Responsibilities {
            points: 1,
            values: vec![0.0; 4],
        };
        let ll = e_step(&mixture, &Columns::from_rows(&far), &mut one).unwrap();
        assert!(ll.is_finite() && (ll - mixture.mean_log_likelihood(&far)).abs() < 1e-9 * ll.abs());
        assert!(
            (one.values.iter().sum::<f64>() - 1.0).abs() < 1e-12,
            "{:?}",
            one.values
        );
    }

    #[test]
    fn em_raises_the_likelihood_of_its_start() {
        let data = data();
        let (columns, resp) = (Columns::from_rows(&data), start(&data, 6));
        let initial = m_step(&columns, &resp, 1e-6).unwrap().mean_log_likelihood(&data);
        let fitted = run_em(&columns, resp, &GmmParams::default()).unwrap();
        let ll = fitted.mean_log_likelihood(&data);
        assert!(ll > initial, "EM {ll} vs its k-means start {initial}");
        assert!(fitted.check().is_ok());
    }

    #[test]
    fn stopping_follows_the_tolerance_on_the_lower_bound() {
        let data = data();
        let columns = Columns::from_rows(&data);
        let p = |max_iter, tolerance| GmmParams {
            components: 4,
            max_iter,
            tolerance,
            ..GmmParams::default()
        };
        // A huge tolerance stops after the second E-step: the first change is from -inf.
        assert!(run_em(&columns, start(&data, 4), &p(2, 1e9)).is_ok());
        let err = run_em(&columns, start(&data, 4), &p(1, 1e9)).unwrap_err();
        assert!(
            err.to_string().contains("EM did not converge in 1 iterations"),
            "{err}"
        );
    }
}
