//! The richer calibration (issue 21): each output feature's linear head refit on the patient's
//! calibration rows, from the LSTM's hidden state, in closed form. Ridge regression toward the
//! trained head, its strength chosen on the last part of the span held back, then refit on the
//! whole span. The bundle carries the heads in raw units; the robot's kernel runs them in place
//! of the model's ([`Heads::patch`]).

use crate::FEATURES;
use dyad_lstm_weights::{LstmWeights, HIDDEN};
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

    fn add(&mut self, h: &[f32], y: f64) {
        let d = self.xty.len();
        let x = |i: usize| if i + 1 == d { 1.0 } else { f64::from(h[i]) };
        for i in 0..d {
            let xi = x(i);
            self.xty[i] += xi * y;
            for j in 0..=i {
                self.xtx[i * d + j] += xi * x(j);
            }
        }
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
    /// The heads `weights` hold, in raw units: `std · w` on the hidden state and
    /// `std · b + mean` (what a refit starts from and is pulled toward).
    pub fn of_weights(weights: &LstmWeights) -> Vec<Vec<f64>> {
        (0..FEATURES)
            .map(|g| {
                let (mean, std) = (
                    f64::from(weights.output_mean[g]),
                    f64::from(weights.output_std[g]),
                );
                let w = &weights.head_w[g * HIDDEN..(g + 1) * HIDDEN];
                let mut raw: Vec<f64> = w.iter().map(|w| f64::from(*w) * std).collect();
                raw.push(f64::from(weights.head_b[g]) * std + mean);
                raw
            })
            .collect()
    }

    /// One per feature, each with a weight per hidden unit of the model and the intercept,
    /// every one finite.
    pub fn check(&self) -> Result<(), HeadsError> {
        if self.weights.len() != FEATURES {
            return Err(HeadsError::Count {
                got: self.weights.len(),
            });
        }
        for (feature, w) in self.weights.iter().enumerate() {
            if w.len() != HIDDEN + 1 {
                return Err(HeadsError::Length {
                    feature,
                    got: w.len(),
                    expected: HIDDEN + 1,
                });
            }
            if let Some(index) = w.iter().position(|v| !v.is_finite()) {
                return Err(HeadsError::NonFinite { feature, index });
            }
        }
        Ok(())
    }

    /// `weights` with these heads in place of theirs, in the normalised units the module and
    /// the kernel compute in (`w / std`, `(b − mean) / std`), the normalisation kept.
    pub fn patch(&self, weights: &mut LstmWeights) -> Result<(), HeadsError> {
        self.check()?;
        for (g, w) in self.weights.iter().enumerate() {
            let (mean, std) = (
                f64::from(weights.output_mean[g]),
                f64::from(weights.output_std[g]),
            );
            for (k, w) in w[..HIDDEN].iter().enumerate() {
                weights.head_w[g * HIDDEN + k] = (w / std) as f32;
            }
            weights.head_b[g] = ((w[HIDDEN] - mean) / std) as f32;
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
    fn heads_read_from_weights_patch_them_back_and_bad_ones_are_refused() {
        let mut w = LstmWeights {
            head_w: (0..FEATURES * HIDDEN).map(|i| (i % 17) as f32 * 0.01 - 0.08).collect(),
            head_b: (0..FEATURES).map(|g| g as f32 * 0.1).collect(),
            output_mean: (0..FEATURES).map(|g| g as f32 * 0.5 - 1.0).collect(),
            output_std: (0..FEATURES).map(|g| 0.25 + g as f32).collect(),
            ..Default::default()
        };
        let raw = Heads::of_weights(&w);
        // Raw unit: y = std · (w·h + b) + mean, so h = e_0 gives std·w_0 + std·b + mean.
        assert!((raw[3][0] - f64::from(w.output_std[3] * w.head_w[3 * HIDDEN])).abs() < 1e-6);
        let original = w.clone();
        let mut heads = Heads {
            weights: raw,
            ridge_per_row: vec![0.0; FEATURES],
        };
        heads.patch(&mut w).unwrap();
        for (a, b) in w.head_w.iter().chain(&w.head_b).zip(original.head_w.iter().chain(&original.head_b)) {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
        heads.weights[5][HIDDEN] += 2.0;
        heads.patch(&mut w).unwrap();
        let moved = f64::from(w.head_b[5] - original.head_b[5]) * f64::from(w.output_std[5]);
        assert!((moved - 2.0).abs() < 1e-5, "{moved}");
        heads.weights[2].pop();
        assert_eq!(
            heads.check(),
            Err(HeadsError::Length {
                feature: 2,
                got: HIDDEN,
                expected: HIDDEN + 1
            })
        );
        heads.weights[2].push(f64::NAN);
        assert!(heads.patch(&mut w).unwrap_err().to_string().contains("head 2"));
        heads.weights.pop();
        assert_eq!(heads.check(), Err(HeadsError::Count { got: FEATURES - 1 }));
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
