//! The few dense operations the mixture needs, on small row-major matrices. Hand-written so the
//! crate has no BLAS/LAPACK dependency; the matrices are at most a handful of rows.

/// Lower-triangular L with L Lᵀ = A.
#[derive(Debug, Clone)]
pub(crate) struct Cholesky {
    n: usize,
    l: Vec<f64>,
}

impl Cholesky {
    /// `None` when `a` (n×n, row-major, only the lower triangle is read) is not positive definite.
    pub(crate) fn new(a: &[f64], n: usize) -> Option<Self> {
        debug_assert_eq!(a.len(), n * n);
        let mut l = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let dot: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
                let s = a[i * n + j] - dot;
                if i == j {
                    // Written so that NaN is rejected too.
                    if s.is_nan() || s <= 0.0 {
                        return None;
                    }
                    l[i * n + i] = s.sqrt();
                } else {
                    l[i * n + j] = s / l[j * n + j];
                }
            }
        }
        Some(Self { n, l })
    }

    /// ln det A = 2 Σ ln Lᵢᵢ.
    pub(crate) fn log_det(&self) -> f64 {
        2.0 * (0..self.n).map(|i| self.l[i * self.n + i].ln()).sum::<f64>()
    }

    /// b ← L⁻¹ b.
    pub(crate) fn solve_lower(&self, b: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let dot: f64 = (0..i).map(|k| self.l[i * n + k] * b[k]).sum();
            b[i] = (b[i] - dot) / self.l[i * n + i];
        }
    }

    /// L⁻¹, row-major (lower triangular): whitening many points is then one product per point,
    /// with no divisions and no chain of dependent ones.
    pub(crate) fn inverse_lower(&self) -> Vec<f64> {
        let n = self.n;
        let mut inv = vec![0.0; n * n];
        let mut column = vec![0.0; n];
        for j in 0..n {
            column.fill(0.0);
            column[j] = 1.0;
            self.solve_lower(&mut column);
            for (i, v) in column.iter().enumerate() {
                inv[i * n + j] = *v;
            }
        }
        inv
    }

    /// b ← L⁻ᵀ b, so that `solve_lower` then `solve_upper_t` gives A⁻¹ b.
    pub(crate) fn solve_upper_t(&self, b: &mut [f64]) {
        let n = self.n;
        for i in (0..n).rev() {
            let dot: f64 = (i + 1..n).map(|k| self.l[k * n + i] * b[k]).sum();
            b[i] = (b[i] - dot) / self.l[i * n + i];
        }
    }
}

/// ln Σ exp(tᵢ), without overflow or underflow; -∞ when every term is -∞ (or there are none).
pub(crate) fn log_sum_exp(terms: &[f64]) -> f64 {
    let max = terms.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + terms.iter().map(|t| (t - max).exp()).sum::<f64>().ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_reconstructs_and_solves() {
        let a = [4.0, 2.0, 0.4, 2.0, 5.0, 1.0, 0.4, 1.0, 3.0];
        let c = Cholesky::new(&a, 3).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                let llt: f64 = (0..3).map(|k| c.l[i * 3 + k] * c.l[j * 3 + k]).sum();
                assert!((llt - a[i * 3 + j]).abs() < 1e-12);
            }
        }
        let mut x = [1.0, -2.0, 0.5];
        c.solve_lower(&mut x);
        c.solve_upper_t(&mut x);
        let b: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| a[i * 3 + j] * x[j]).sum())
            .collect();
        for (got, want) in b.iter().zip([1.0, -2.0, 0.5]) {
            assert!((got - want).abs() < 1e-12);
        }
        let inv = c.inverse_lower();
        for i in 0..3 {
            for j in 0..3 {
                let id: f64 = (0..3).map(|k| inv[i * 3 + k] * c.l[k * 3 + j]).sum();
                assert!(
                    (id - f64::from(u8::from(i == j))).abs() < 1e-12,
                    "({i}, {j}): {id}"
                );
            }
            assert!(inv[i * 3 + i + 1..(i + 1) * 3].iter().all(|v| *v == 0.0));
        }
        // det by cofactor expansion.
        let det = 4.0 * (5.0 * 3.0 - 1.0) - 2.0 * (2.0 * 3.0 - 0.4) + 0.4 * (2.0 - 5.0 * 0.4);
        assert!((c.log_det() - f64::ln(det)).abs() < 1e-12);
    }

    #[test]
    fn cholesky_rejects_indefinite_and_nan() {
        assert!(Cholesky::new(&[1.0, 2.0, 2.0, 1.0], 2).is_none());
        assert!(Cholesky::new(&[f64::NAN, 0.0, 0.0, 1.0], 2).is_none());
    }

    #[test]
    fn log_sum_exp_survives_extreme_terms() {
        assert!((log_sum_exp(&[-1000.0, -1000.0]) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert!((log_sum_exp(&[1000.0, f64::NEG_INFINITY]) - 1000.0).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY]), f64::NEG_INFINITY);
    }
}
