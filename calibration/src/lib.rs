//! Per-patient calibration of the Synthetic Therapist's outputs (issue 21): a correction per
//! output feature, fitted in closed form on a patient's first seconds with the therapist, and
//! applied to every row the model predicts for that patient, or the model's eight linear heads
//! refit on the patient's rows (`heads`). A leaf crate (serde and thiserror): the
//! experiment file names its methods, the training side fits them, the bundle carries them and
//! the robot applies them, all with these formulas.

use serde::{Deserialize, Serialize};

mod heads;
pub use heads::{Heads, HeadsError, HeadsFit, RIDGE_PER_ROW};

/// Features per output row: joint positions 1..4 (rad) then velocities 1..4 (rad/s).
pub const FEATURES: usize = 8;

/// How the model's output `y` is corrected, per feature `f`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// `y + offset[f]`: the mean residual on the calibration windows.
    Offset,
    /// `offset[f] + scale[f] · y`: the least-squares line of the therapist on the model.
    Affine,
    /// Each feature's linear head refit on its LSTM's hidden state ([`Heads`]); its
    /// [`Correction`] is the identity, the heads carry it.
    Heads,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Offset, Method::Affine, Method::Heads];

    pub fn name(self) -> &'static str {
        match self {
            Method::Offset => "offset",
            Method::Affine => "affine",
            Method::Heads => "heads",
        }
    }

    /// Whether it corrects the model's outputs (a [`Correction`] fitted by [`Fit`]) rather than
    /// refitting its heads from the hidden state.
    pub fn is_output_correction(self) -> bool {
        self != Method::Heads
    }

    /// The inverse of [`Method::name`].
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// A fitted correction: `offset` and `scale` per feature, in the model's feature order and raw
/// units (rad, rad/s). The identity (offset 0, scale 1) changes nothing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    pub method: Method,
    pub offset: [f64; FEATURES],
    pub scale: [f64; FEATURES],
}

impl Correction {
    pub fn identity(method: Method) -> Correction {
        Correction {
            method,
            offset: [0.0; FEATURES],
            scale: [1.0; FEATURES],
        }
    }

    /// One output row corrected in place.
    pub fn apply(&self, row: &mut [f64; FEATURES]) {
        for ((y, a), b) in row.iter_mut().zip(&self.offset).zip(&self.scale) {
            *y = a + b * *y;
        }
    }

    /// Whole rows of `FEATURES` values (f32, as a model returns them) corrected in place.
    pub fn apply_f32(&self, rows: &mut [f32]) {
        for row in rows.chunks_exact_mut(FEATURES) {
            for ((y, a), b) in row.iter_mut().zip(&self.offset).zip(&self.scale) {
                *y = (a + b * f64::from(*y)) as f32;
            }
        }
    }
}

/// Sums over (prediction, truth) pairs per feature, from which every [`Method`] is fitted in
/// closed form.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Fit {
    n: f64,
    sum_p: [f64; FEATURES],
    sum_t: [f64; FEATURES],
    sum_pp: [f64; FEATURES],
    sum_pt: [f64; FEATURES],
}

impl Fit {
    /// Rows of `FEATURES` predictions and the truths they predict, in the same layout.
    pub fn add(&mut self, predicted: &[f32], truth: &[f32]) {
        for (p, t) in predicted.chunks_exact(FEATURES).zip(truth.chunks_exact(FEATURES)) {
            self.n += 1.0;
            for f in 0..FEATURES {
                let (p, t) = (f64::from(p[f]), f64::from(t[f]));
                self.sum_p[f] += p;
                self.sum_t[f] += t;
                self.sum_pp[f] += p * p;
                self.sum_pt[f] += p * t;
            }
        }
    }

    /// Rows added.
    pub fn rows(&self) -> usize {
        self.n as usize
    }

    /// The correction that `method` fits; the identity when no row was added, or for
    /// [`Method::Heads`], which [`HeadsFit`] fits from hidden states. An affine fit
    /// whose predictions barely vary (a feature's spread under 1e-9 of its scale) keeps scale 1
    /// and fits the offset alone.
    pub fn correction(&self, method: Method) -> Correction {
        let mut c = Correction::identity(method);
        if self.n == 0.0 || !method.is_output_correction() {
            return c;
        }
        for f in 0..FEATURES {
            let (mp, mt) = (self.sum_p[f] / self.n, self.sum_t[f] / self.n);
            let var = self.sum_pp[f] / self.n - mp * mp;
            let cov = self.sum_pt[f] / self.n - mp * mt;
            let scale = match method {
                Method::Affine if var > 1e-9 * (1.0 + mp * mp) => cov / var,
                _ => 1.0,
            };
            c.scale[f] = scale;
            c.offset[f] = mt - scale * mp;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(n: usize, f: impl Fn(usize, usize) -> f32) -> Vec<f32> {
        (0..n * FEATURES).map(|i| f(i / FEATURES, i % FEATURES)).collect()
    }

    #[test]
    fn an_offset_and_a_line_are_recovered_exactly() {
        let pred = rows(200, |r, f| ((r * 7 + f * 3) % 23) as f32 * 0.1 - 1.0);
        // truth = 0.25·f − 0.5 + (1 + f/10)·pred, exactly representable steps.
        let truth: Vec<f32> = pred
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let f = (i % FEATURES) as f32;
                0.25 * f - 0.5 + (1.0 + f / 10.0) * p
            })
            .collect();
        let mut fit = Fit::default();
        fit.add(&pred, &truth);
        assert_eq!(fit.rows(), 200);
        let affine = fit.correction(Method::Affine);
        for f in 0..FEATURES {
            assert!(
                (affine.scale[f] - (1.0 + f as f64 / 10.0)).abs() < 1e-6,
                "{affine:?}"
            );
            assert!(
                (affine.offset[f] - (0.25 * f as f64 - 0.5)).abs() < 1e-6,
                "{affine:?}"
            );
        }
        let mut y = pred[..FEATURES].to_vec();
        affine.apply_f32(&mut y);
        for (a, b) in y.iter().zip(&truth[..FEATURES]) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
        // The offset alone is the mean residual, and it leaves the scale at 1.
        let offset = fit.correction(Method::Offset);
        let mean_residual = |f: usize| {
            (0..200)
                .map(|r| f64::from(truth[r * FEATURES + f]) - f64::from(pred[r * FEATURES + f]))
                .sum::<f64>()
                / 200.0
        };
        for f in 0..FEATURES {
            assert_eq!(offset.scale[f], 1.0);
            assert!((offset.offset[f] - mean_residual(f)).abs() < 1e-9);
        }
    }

    #[test]
    fn nothing_to_fit_is_the_identity_and_a_constant_prediction_keeps_scale_one() {
        assert_eq!(
            Fit::default().correction(Method::Affine),
            Correction::identity(Method::Affine)
        );
        let pred = rows(10, |_, _| 0.5);
        let truth = rows(10, |r, _| r as f32);
        let mut fit = Fit::default();
        fit.add(&pred, &truth);
        let c = fit.correction(Method::Affine);
        assert_eq!(c.scale, [1.0; FEATURES]);
        assert!(c.offset.iter().all(|a| (a - 4.0).abs() < 1e-12), "{c:?}");
        let mut row = [0.5; FEATURES];
        c.apply(&mut row);
        assert!(row.iter().all(|y| (y - 4.5).abs() < 1e-12));
        assert_eq!(Method::from_name("affine"), Some(Method::Affine));
        assert_eq!(Method::from_name("scale"), None);
        assert_eq!(Method::from_name("heads"), Some(Method::Heads));
        let mut fit = Fit::default();
        fit.add(&pred, &truth);
        assert_eq!(
            fit.correction(Method::Heads),
            Correction::identity(Method::Heads),
            "the heads are fitted from hidden states"
        );
    }
}
