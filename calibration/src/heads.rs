//! The richer calibration (issue 21): each output feature's linear head refit on the patient's
//! calibration rows, from the LSTM's hidden state, in closed form. Ridge regression toward the
//! trained head, its strength chosen on the last part of the span held back, then refit on the
//! whole span. The bundle carries the heads in raw units; the robot's kernel runs them in place
//! of the model's (`dyad_lstm_weights::LstmWeights::set_raw_heads`).

use crate::FEATURES;
use serde::{Deserialize, Serialize};

/// Heads that cannot replace a model's.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum HeadsError {
    #[error("{got} heads, expected one per output feature ({FEATURES}); refit them")]
    Count { got: usize },
    #[error("head {feature} has {got} weights, expected {expected} (one per hidden unit of the model, then the intercept); refit them on this model")]
    Length {
        feature: usize,
        got: usize,
        expected: usize,
    },
    #[error("head {feature} holds a non-finite weight at index {index}; refit it")]
    NonFinite { feature: usize, index: usize },
}

/// Ridge strengths tried, per calibration row (the hidden state's entries lie in [-1, 1]).
pub const RIDGE_PER_ROW: [f64; 5] = [1e-4, 1e-3, 1e-2, 1e-1, 1.0];

/// Sums of one feature's regression over some rows: XᵀX, Xᵀy, yᵀy and the count, X = [h, 1].
#[derive(Clone, Debug, PartialEq)]
struct Normal {
    xtx: Vec<f64>,
    xty: Vec<f64>,
    yty: f64,
    n: f64,
}

impl Normal {
    fn new(d: usize) -> Normal {
        Normal {
            xtx: vec![0.0; d * d],
            xty: vec![0.0; d],
            yty: 0.0,
            n: 0.0,
        }
    }

    /// One row: its products added to the sums' lower triangle, each sum's terms in row order.
    /// A row of the triangle at a time, so the additions vectorize (AVX2 where the CPU has it,
    /// the same additions only wider): the calibrate stage spent a third of its time here
    /// (BENCHMARKS.md, "Session 23").
    fn add(&mut self, h: &[f32], y: f64) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has the feature the function is compiled for.
            return unsafe { self.add_avx2(h, y) };
        }
        self.add_portable(h, y)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_avx2(&mut self, h: &[f32], y: f64) {
        self.add_portable(h, y)
    }

    /// x = [h, 1]: the hidden units' rows, then the intercept's (x_i = 1, so its products are
    /// the other entries themselves, exactly).
    #[inline(always)]
    fn add_portable(&mut self, h: &[f32], y: f64) {
        let d = self.xty.len();
        let units = &h[..d - 1];
        for (i, &hi) in units.iter().enumerate() {
            let xi = f64::from(hi);
            self.xty[i] += xi * y;
            let row = &mut self.xtx[i * d..i * d + i + 1];
            for (s, &hj) in row.iter_mut().zip(&units[..=i]) {
                *s += xi * f64::from(hj);
            }
        }
        self.xty[d - 1] += y;
        let last = &mut self.xtx[(d - 1) * d..d * d];
        for (s, &hj) in last.iter_mut().zip(units) {
            *s += f64::from(hj);
        }
        last[d - 1] += 1.0;
        self.yty += y * y;
        self.n += 1.0;
    }

    fn plus(&self, other: &Normal) -> Normal {
        let add = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a + b).collect();
        Normal {
            xtx: add(&self.xtx, &other.xtx),
            xty: add(&self.xty, &other.xty),
            yty: self.yty + other.yty,
            n: self.n + other.n,
        }
    }

    /// argmin ‖y − Xw‖² + λ‖w − prior‖² (the intercept included), by Cholesky.
    fn solve(&self, prior: &[f64], lambda: f64) -> Option<Vec<f64>> {
        let d = self.xty.len();
        let mut a = vec![0.0; d * d];
        for i in 0..d {
            for j in 0..=i {
                a[i * d + j] = self.xtx[i * d + j] + if i == j { lambda } else { 0.0 };
            }
        }
        let b: Vec<f64> = (0..d).map(|i| self.xty[i] + lambda * prior[i]).collect();
        cholesky_solve(&mut a, b, d)
    }

    /// ‖y − Xw‖² over these rows.
    fn squared_error(&self, w: &[f64]) -> f64 {
        let d = w.len();
        let mut quad = 0.0;
        for i in 0..d {
            for j in 0..d {
                let (r, c) = if j <= i { (i, j) } else { (j, i) };
                quad += w[i] * self.xtx[r * d + c] * w[j];
            }
        }
        let lin: f64 = w.iter().zip(&self.xty).map(|(w, b)| w * b).sum();
        (self.yty - 2.0 * lin + quad).max(0.0)
    }
}

/// Solves A x = b for symmetric positive definite A (lower triangle given, overwritten).
fn cholesky_solve(a: &mut [f64], mut b: Vec<f64>, d: usize) -> Option<Vec<f64>> {
    for j in 0..d {
        let mut s = a[j * d + j];
        for k in 0..j {
            s -= a[j * d + k] * a[j * d + k];
        }
        // Not positive (or NaN): not a positive definite system.
        if s.is_nan() || s <= 0.0 {
            return None;
        }
        let l = s.sqrt();
        a[j * d + j] = l;
        for i in j + 1..d {
            let mut s = a[i * d + j];
            for k in 0..j {
                s -= a[i * d + k] * a[j * d + k];
            }
            a[i * d + j] = s / l;
        }
    }
    for i in 0..d {
        let s: f64 = (0..i).map(|k| a[i * d + k] * b[k]).sum();
        b[i] = (b[i] - s) / a[i * d + i];
    }
    for i in (0..d).rev() {
        let s: f64 = (i + 1..d).map(|k| a[k * d + i] * b[k]).sum();
        b[i] = (b[i] - s) / a[i * d + i];
    }
    Some(b)
}

/// Per feature, the sums over the rows fitted on and over the rows held back.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadsFit {
    hidden: usize,
    fit: Vec<Normal>,
    held: Vec<Normal>,
}

/// Refit heads: per feature, the weights on its model's hidden state, then the intercept, in
/// raw units (rad, rad/s), and the ridge strength per row chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Heads {
    pub weights: Vec<Vec<f64>>,
    pub ridge_per_row: Vec<f64>,
}

impl HeadsFit {
    /// For hidden states of `hidden` units per feature's model.
    pub fn new(hidden: usize) -> HeadsFit {
        HeadsFit {
            hidden,
            fit: vec![Normal::new(hidden + 1); FEATURES],
            held: vec![Normal::new(hidden + 1); FEATURES],
        }
    }

    /// One output row: `hidden` (FEATURES × hidden, each feature's model's state) and the truth
    /// per feature; `held_back` rows choose the ridge strength.
    pub fn add(&mut self, hidden: &[f32], truth: &[f32], held_back: bool) {
        let sums = if held_back { &mut self.held } else { &mut self.fit };
        for (f, s) in sums.iter_mut().enumerate() {
            s.add(
                &hidden[f * self.hidden..(f + 1) * self.hidden],
                f64::from(truth[f]),
            );
        }
    }

    /// The heads: per feature the strength from [`RIDGE_PER_ROW`] that predicts the held-back
    /// rows best when fitted on the others, then the fit on every row with it. `prior` is the
    /// trained heads in raw units (the same layout as [`Heads::weights`]); a feature without
    /// rows keeps its prior.
    pub fn heads(&self, prior: &[Vec<f64>]) -> Heads {
        let mut out = Heads {
            weights: prior.to_vec(),
            ridge_per_row: vec![0.0; FEATURES],
        };
        for (f, ((fit, held), prior)) in self.fit.iter().zip(&self.held).zip(prior).enumerate() {
            let all = fit.plus(held);
            if all.n == 0.0 {
                continue;
            }
            let score = |per_row: f64| match fit.solve(prior, per_row * fit.n.max(1.0)) {
                Some(w) => held.squared_error(&w),
                None => f64::INFINITY,
            };
            let best = RIDGE_PER_ROW
                .into_iter()
                .min_by(|a, b| score(*a).total_cmp(&score(*b)))
                .expect("strengths to try");
            if let Some(w) = all.solve(prior, best * all.n) {
                out.weights[f] = w;
                out.ridge_per_row[f] = best;
            }
        }
        out
    }
}

impl Heads {
    /// One per feature, each with a weight per unit of the model's `hidden` state and the
    /// intercept, every one finite.
    pub fn check(&self, hidden: usize) -> Result<(), HeadsError> {
        if self.weights.len() != FEATURES {
            return Err(HeadsError::Count {
                got: self.weights.len(),
            });
        }
        for (feature, w) in self.weights.iter().enumerate() {
            if w.len() != hidden + 1 {
                return Err(HeadsError::Length {
                    feature,
                    got: w.len(),
                    expected: hidden + 1,
                });
            }
            if let Some(index) = w.iter().position(|v| !v.is_finite()) {
                return Err(HeadsError::NonFinite { feature, index });
            }
        }
        Ok(())
    }

    /// One output row from its hidden states (FEATURES × hidden).
    pub fn predict(&self, hidden: &[f32], row: &mut [f64; FEATURES]) {
        for (f, (w, y)) in self.weights.iter().zip(row.iter_mut()).enumerate() {
            let h = &hidden[f * (w.len() - 1)..(f + 1) * (w.len() - 1)];
            *y = w[w.len() - 1] + h.iter().zip(w).map(|(h, w)| f64::from(*h) * w).sum::<f64>();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sums a triangle row at a time are the plain double loop's over x = [h, 1], bit for
    /// bit, on both paths the CPU has.
    #[test]
    fn the_sums_by_rows_are_the_double_loops_bit_for_bit() {
        let units = 50;
        let rows: Vec<(Vec<f32>, f64)> = (0..40)
            .map(|r| {
                let h = (0..units)
                    .map(|k| (((r * 131 + k * 71) % 997) as f32 / 498.5 - 1.0) * 0.9)
                    .collect();
                (h, (r as f64 * 0.37).sin())
            })
            .collect();
        let d = units + 1;
        let mut want = Normal::new(d);
        for (h, y) in &rows {
            let x = |i: usize| if i + 1 == d { 1.0 } else { f64::from(h[i]) };
            for i in 0..d {
                want.xty[i] += x(i) * y;
                for j in 0..=i {
                    want.xtx[i * d + j] += x(i) * x(j);
                }
            }
            want.yty += y * y;
            want.n += 1.0;
        }
        let (mut fast, mut portable) = (Normal::new(d), Normal::new(d));
        for (h, y) in &rows {
            fast.add(h, *y);
            portable.add_portable(h, *y);
        }
        let bits = |n: &Normal| -> Vec<u64> { n.xtx.iter().chain(&n.xty).map(|v| v.to_bits()).collect() };
        assert_eq!(bits(&fast), bits(&want));
        assert_eq!(bits(&portable), bits(&want));
        assert_eq!((fast.yty, fast.n), (want.yty, want.n));
    }

    fn state(r: usize, f: usize, hidden: usize) -> Vec<f32> {
        (0..hidden)
            .map(|k| (((r * 31 + f * 7 + k * 13) % 97) as f32 / 48.5 - 1.0) * 0.9)
            .collect()
    }

    #[test]
    fn a_linear_map_of_the_hidden_state_is_recovered_and_an_empty_feature_keeps_its_prior() {
        let hidden = 4;
        // truth_f = 0.5·f + Σ_k (k − 1.5)·(f + 1)/4 · h_k, exactly linear.
        let want: Vec<Vec<f64>> = (0..FEATURES)
            .map(|f| {
                let mut w: Vec<f64> = (0..hidden)
                    .map(|k| (k as f64 - 1.5) * (f + 1) as f64 / 4.0)
                    .collect();
                w.push(0.5 * f as f64);
                w
            })
            .collect();
        let prior = vec![vec![0.0; hidden + 1]; FEATURES];
        let mut fit = HeadsFit::new(hidden);
        for r in 0..400 {
            let h: Vec<f32> = (0..FEATURES).flat_map(|f| state(r, f, hidden)).collect();
            let mut truth = [0f64; FEATURES];
            Heads {
                weights: want.clone(),
                ridge_per_row: vec![0.0; FEATURES],
            }
            .predict(&h, &mut truth);
            let t: Vec<f32> = truth.iter().map(|v| *v as f32).collect();
            fit.add(&h, &t, r % 5 == 4);
        }
        let heads = fit.heads(&prior);
        for f in 0..FEATURES {
            // The smallest ridge wins on exact data, and pulls little toward the zero prior.
            assert_eq!(heads.ridge_per_row[f], RIDGE_PER_ROW[0], "feature {f}");
            for (got, want) in heads.weights[f].iter().zip(&want[f]) {
                assert!((got - want).abs() < 1e-2, "feature {f}: {got} vs {want}");
            }
        }
        let empty = HeadsFit::new(hidden).heads(&want);
        assert_eq!(empty.weights, want);
    }

    #[test]
    fn heads_of_the_wrong_shape_or_not_finite_are_refused_naming_the_head() {
        let mut heads = Heads {
            weights: vec![vec![0.5; 4]; FEATURES],
            ridge_per_row: vec![0.0; FEATURES],
        };
        heads.check(3).unwrap();
        heads.weights[2].pop();
        assert_eq!(
            heads.check(3),
            Err(HeadsError::Length {
                feature: 2,
                got: 3,
                expected: 4
            })
        );
        heads.weights[2].push(f64::NAN);
        assert!(heads.check(3).unwrap_err().to_string().contains("head 2"));
        heads.weights.pop();
        assert_eq!(heads.check(3), Err(HeadsError::Count { got: FEATURES - 1 }));
    }

    #[test]
    fn held_back_rows_that_disagree_pull_the_fit_toward_the_prior() {
        let hidden = 3;
        let prior: Vec<Vec<f64>> = (0..FEATURES).map(|_| vec![0.0, 0.0, 0.0, 1.0]).collect();
        let mut fit = HeadsFit::new(hidden);
        // Fitted rows say truth = 1 + 2·h0; held-back rows say truth = 1 (the prior).
        for r in 0..300 {
            let h: Vec<f32> = (0..FEATURES).flat_map(|f| state(r, f, hidden)).collect();
            let held = r % 3 == 0;
            let t: Vec<f32> = (0..FEATURES)
                .map(|f| if held { 1.0 } else { 1.0 + 2.0 * h[f * hidden] })
                .collect();
            fit.add(&h, &t, held);
        }
        let heads = fit.heads(&prior);
        assert!(
            heads.ridge_per_row.iter().all(|r| *r == 1.0),
            "{:?}",
            heads.ridge_per_row
        );
    }
}
