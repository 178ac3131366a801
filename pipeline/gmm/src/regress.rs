//! Gaussian Mixture Regression: E[y | x] = Σₖ hₖ(x) (μ_y,ₖ + Σ_yx,ₖ Σ_xx,ₖ⁻¹ (x − μ_x,ₖ)),
//! with hₖ(x) ∝ wₖ N(x; μ_x,ₖ, Σ_xx,ₖ) normalised in log space, so that an x far from every
//! component still gets weights that sum to 1 instead of 0/0.

use crate::data::check_finite;
use crate::linalg::log_sum_exp;
use crate::marginal::Marginal;
use crate::{GmmError, Mixture};

impl Mixture {
    /// E[y | x], where x holds the values of `input_dims` (in that order) and y is returned for
    /// `output_dims` (in that order). The two lists must be disjoint and within `dims()`;
    /// `input_dims` may be empty (then the result is the mixture mean of y).
    pub fn regress(
        &self,
        x: &[f64],
        input_dims: &[usize],
        output_dims: &[usize],
    ) -> Result<Vec<f64>, GmmError> {
        Regression::new(self, input_dims, output_dims)?.predict(x, 0)
    }

    /// `regress` for many points; factors the mixture once. Errors name the offending row.
    pub fn regress_many(
        &self,
        xs: &[Vec<f64>],
        input_dims: &[usize],
        output_dims: &[usize],
    ) -> Result<Vec<Vec<f64>>, GmmError> {
        let regression = Regression::new(self, input_dims, output_dims)?;
        xs.iter()
            .enumerate()
            .map(|(row, x)| regression.predict(x, row))
            .collect()
    }
}

struct Regression {
    inputs: Marginal,
    outputs: usize,
    /// Per component: μ_y, then Σ_yx row-major (outputs × inputs).
    mean_y: Vec<Vec<f64>>,
    cov_yx: Vec<Vec<f64>>,
}

impl Regression {
    fn new(mixture: &Mixture, input_dims: &[usize], output_dims: &[usize]) -> Result<Self, GmmError> {
        mixture.check()?;
        let d = mixture.dims();
        check_dims(input_dims, "input_dims", d)?;
        check_dims(output_dims, "output_dims", d)?;
        if output_dims.is_empty() {
            return Err(GmmError::Shape {
                what: "output_dims",
                problem: "empty: name at least one dim".into(),
            });
        }
        if let Some(i) = input_dims.iter().find(|i| output_dims.contains(i)) {
            return Err(GmmError::Shape {
                what: "output_dims",
                problem: format!("dim {i} is also an input: inputs and outputs must be disjoint"),
            });
        }
        let cov_yx = mixture
            .covariances
            .iter()
            .map(|cov| {
                output_dims
                    .iter()
                    .flat_map(|&o| input_dims.iter().map(move |&i| cov[o][i]))
                    .collect()
            })
            .collect();
        let mean_y = mixture
            .means
            .iter()
            .map(|m| output_dims.iter().map(|&o| m[o]).collect())
            .collect();
        Ok(Self {
            inputs: Marginal::new(mixture, input_dims)?,
            outputs: output_dims.len(),
            mean_y,
            cov_yx,
        })
    }

    fn predict(&self, x: &[f64], row: usize) -> Result<Vec<f64>, GmmError> {
        let n_in = self.inputs.dims();
        if x.len() != n_in {
            return Err(GmmError::Shape {
                what: "x",
                problem: format!("row {row} has {} values for {n_in} input dims", x.len()),
            });
        }
        check_finite(x, "x", row)?;
        let k_count = self.inputs.components();
        let mut log_h = vec![0.0; k_count];
        let mut conditional = vec![0.0; k_count * self.outputs];
        let mut v = vec![0.0; n_in];
        for k in 0..k_count {
            log_h[k] = self.inputs.log_term(k, x, &mut v);
            // v = L⁻¹ (x − μ_x) from the density; L⁻ᵀ turns it into Σ_xx⁻¹ (x − μ_x).
            self.inputs.chol(k).solve_upper_t(&mut v);
            let out = &mut conditional[k * self.outputs..(k + 1) * self.outputs];
            for (o, y) in out.iter_mut().enumerate() {
                let row = &self.cov_yx[k][o * n_in..(o + 1) * n_in];
                *y = self.mean_y[k][o] + row.iter().zip(&v).map(|(c, vi)| c * vi).sum::<f64>();
            }
        }
        let norm = log_sum_exp(&log_h);
        if !norm.is_finite() {
            return Err(GmmError::Shape {
                what: "x",
                problem: format!("row {row} is so far from every component that its density overflows f64"),
            });
        }
        let mut y = vec![0.0; self.outputs];
        for (k, lh) in log_h.iter().enumerate() {
            let h = (lh - norm).exp();
            for (yo, c) in y
                .iter_mut()
                .zip(&conditional[k * self.outputs..(k + 1) * self.outputs])
            {
                *yo += h * c;
            }
        }
        Ok(y)
    }
}

fn check_dims(dims: &[usize], what: &'static str, d: usize) -> Result<(), GmmError> {
    for (n, &i) in dims.iter().enumerate() {
        if i >= d {
            return Err(GmmError::Shape {
                what,
                problem: format!("dim {i} is out of range for {d} dims"),
            });
        }
        if dims[..n].contains(&i) {
            return Err(GmmError::Shape {
                what,
                problem: format!("dim {i} is listed twice"),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(w: f64, mean: &[f64], cov: &[&[f64]]) -> Mixture {
        Mixture {
            weights: vec![w],
            means: vec![mean.to_vec()],
            covariances: vec![cov.iter().map(|r| r.to_vec()).collect()],
        }
    }

    fn join(parts: &[Mixture]) -> Mixture {
        Mixture {
            weights: parts.iter().map(|m| m.weights[0]).collect(),
            means: parts.iter().map(|m| m.means[0].clone()).collect(),
            covariances: parts.iter().map(|m| m.covariances[0].clone()).collect(),
        }
    }

    /// μ_y + Σ_yx Σ_xx⁻¹ (x − μ_x) for 2 inputs, with the explicit 2×2 inverse.
    fn conditional_mean(m: &Mixture, k: usize, x: &[f64], inputs: [usize; 2], output: usize) -> f64 {
        let (c, mu) = (&m.covariances[k], &m.means[k]);
        let [i, j] = inputs;
        let (a, b, d) = (c[i][i], c[i][j], c[j][j]);
        let det = a * d - b * b;
        let (dx, dy) = (x[0] - mu[i], x[1] - mu[j]);
        let (s0, s1) = ((d * dx - b * dy) / det, (-b * dx + a * dy) / det);
        mu[output] + c[output][i] * s0 + c[output][j] * s1
    }

    const COV_A: [&[f64]; 3] = [&[2.0, 0.3, 0.8], &[0.3, 1.0, -0.4], &[0.8, -0.4, 1.5]];
    const COV_B: [&[f64]; 3] = [&[0.5, -0.1, 0.2], &[-0.1, 0.7, 0.3], &[0.2, 0.3, 0.9]];

    #[test]
    fn single_gaussian_gives_the_conditional_gaussian_mean() {
        let m = one(1.0, &[1.0, -2.0, 0.5], &COV_A);
        for x in [[0.0, 0.0], [1.0, 0.5], [-3.0, 4.0]] {
            let got = m.regress(&x, &[0, 2], &[1]).unwrap();
            let want = conditional_mean(&m, 0, &x, [0, 2], 1);
            assert!((got[0] - want).abs() < 1e-12, "at {x:?}: {got:?} vs {want}");
        }
        // The output order follows `output_dims`, the input order `input_dims`.
        let got = m.regress(&[0.5], &[1], &[2, 0]).unwrap();
        let s = (0.5 - -2.0) / 1.0;
        assert!((got[0] - (0.5 - 0.4 * s)).abs() < 1e-12 && (got[1] - (1.0 + 0.3 * s)).abs() < 1e-12);
    }

    #[test]
    fn near_a_well_separated_mean_the_result_is_that_components_conditional() {
        let a = one(0.4, &[0.0, 0.0, 1.0], &COV_A);
        let b = one(0.6, &[40.0, 30.0, -5.0], &COV_B);
        let m = join(&[a, b]);
        for (k, x) in [(0, [0.3, -0.2]), (1, [39.5, 30.4])] {
            let got = m.regress(&x, &[0, 1], &[2]).unwrap()[0];
            let want = conditional_mean(&m, k, &x, [0, 1], 2);
            assert!((got - want).abs() < 1e-9, "component {k}: {got} vs {want}");
        }
    }

    #[test]
    fn between_two_mirrored_components_the_result_is_their_average() {
        // Same covariance and weight, means mirrored: h = ½ each at the midpoint.
        let a = one(0.5, &[-1.0, 0.0, 2.0], &COV_B);
        let b = one(0.5, &[1.0, 0.0, -1.0], &COV_B);
        let m = join(&[a, b]);
        let x = [0.0, 0.0];
        let want = 0.5 * (conditional_mean(&m, 0, &x, [0, 1], 2) + conditional_mean(&m, 1, &x, [0, 1], 2));
        assert!((m.regress(&x, &[0, 1], &[2]).unwrap()[0] - want).abs() < 1e-12);
    }

    #[test]
    fn far_from_the_data_the_widest_component_takes_over_without_nan() {
        let narrow = one(0.9, &[0.0, 0.0, 0.0], &COV_B);
        let wide = one(
            0.1,
            &[1.0, 1.0, 1.0],
            &[&[8.0, 1.0, 2.0], &[1.0, 6.0, -1.0], &[2.0, -1.0, 5.0]],
        );
        let m = join(&[narrow, wide]);
        let x = [500.0, -700.0];
        let got = m.regress(&x, &[0, 1], &[2]).unwrap()[0];
        let want = conditional_mean(&m, 1, &x, [0, 1], 2);
        assert!(
            got.is_finite() && (got - want).abs() < 1e-9 * want.abs(),
            "{got} vs {want}"
        );
    }

    #[test]
    fn no_inputs_gives_the_mixture_mean_of_the_outputs() {
        let m = join(&[
            one(0.25, &[0.0, 0.0, 4.0], &COV_A),
            one(0.75, &[1.0, 1.0, 8.0], &COV_B),
        ]);
        assert!((m.regress(&[], &[], &[2]).unwrap()[0] - 7.0).abs() < 1e-12);
    }

    #[test]
    fn regress_many_matches_regress_and_names_the_bad_row() {
        let m = join(&[
            one(0.4, &[0.0, 0.0, 1.0], &COV_A),
            one(0.6, &[2.0, 1.0, -1.0], &COV_B),
        ]);
        let xs = vec![vec![0.0, 0.1], vec![1.0, 1.0], vec![5.0, -3.0]];
        let many = m.regress_many(&xs, &[0, 1], &[2]).unwrap();
        for (x, y) in xs.iter().zip(&many) {
            assert_eq!(&m.regress(x, &[0, 1], &[2]).unwrap(), y);
        }
        let bad = vec![vec![0.0, 0.1], vec![1.0, f64::NAN]];
        let err = m.regress_many(&bad, &[0, 1], &[2]).unwrap_err();
        assert!(
            matches!(
                err,
                GmmError::NonFinite {
                    row: 1,
                    column: 1,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("row 1, column 1"), "{err}");
    }

    #[test]
    fn bad_dims_are_rejected_with_the_reason() {
        let m = one(1.0, &[0.0, 0.0, 0.0], &COV_A);
        let msg = |i: &[usize], o: &[usize], x: &[f64]| m.regress(x, i, o).unwrap_err().to_string();
        assert!(msg(&[0, 3], &[1], &[0.0, 0.0]).contains("dim 3 is out of range for 3 dims"));
        assert!(msg(&[0, 0], &[1], &[0.0, 0.0]).contains("dim 0 is listed twice"));
        assert!(msg(&[0, 1], &[1], &[0.0, 0.0]).contains("dim 1 is also an input"));
        assert!(msg(&[0, 1], &[], &[0.0, 0.0]).contains("output_dims: empty"));
        assert!(msg(&[0, 1], &[2], &[0.0]).contains("1 values for 2 input dims"));
    }
}
