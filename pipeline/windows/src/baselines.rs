//! Two baselines for the Synthetic Therapist, scored like the model (rMSE over whole target
//! windows, per feature, raw units) on the same windows, so the table says what the LSTM adds.
//!
//! - **Mirrored copy**: the therapist's joint j is predicted as the patient's mirrored joint
//!   (therapist left ↔ patient right) at the same sample. It reads the patient at every target
//!   sample, future ones included, which only favours the baseline.
//! - **Per-phase mean**: the mean therapist state of the fold's training windows in each of
//!   [`PHASE_BINS`] bins of the patient's gait phase, looked up at each target sample. The phase
//!   is the angle of the patient's left hip in its (position, velocity) plane, each scaled by
//!   its own mean and standard deviation within the segment: a phase estimate that needs no
//!   heel strikes and advances once per stride.

use crate::build::{WindowSet, COLUMNS};

/// Phase bins of the per-phase mean (about 1 % of a stride each).
pub const PHASE_BINS: usize = 100;

/// Patient column of each therapist target (positions then velocities): therapist joint 1
/// (left hip) pairs with patient joint 3 (right hip), 2 with 4, 3 with 1, 4 with 2.
pub fn mirrored_column(target: usize) -> usize {
    let (quantity, joint) = (target / 4, target % 4);
    quantity * 4 + (joint + 2) % 4
}

/// Per-feature rMSE of predicting `predict(row, feature)` for every target sample of `windows`.
fn rmse_of(set: &WindowSet, windows: &[usize], predict: impl Fn(usize, usize) -> f64) -> [f64; 8] {
    let mut sq = [0.0f64; 8];
    let mut n = 0usize;
    for &i in windows {
        let t0 = set.target_start(i);
        for r in t0..t0 + set.params.window {
            for (f, s) in sq.iter_mut().enumerate() {
                let e = predict(r, f) - set.at(r, 8 + f) as f64;
                *s += e * e;
            }
            n += 1;
        }
    }
    sq.map(|s| (s / n.max(1) as f64).sqrt())
}

/// rMSE of the mirrored patient copy on `windows`.
pub fn mirrored_copy_rmse(set: &WindowSet, windows: &[usize]) -> [f64; 8] {
    rmse_of(set, windows, |r, f| set.at(r, mirrored_column(f)) as f64)
}

/// Gait phase bin of every row of the series (see the module docs).
pub fn phase_bins(set: &WindowSet) -> Vec<usize> {
    let rows = set.series.len() / COLUMNS;
    let mut bins = vec![0usize; rows];
    for seg in &set.segments {
        let range = seg.first_row..seg.first_row + seg.rows;
        let stats = |c: usize| {
            let n = seg.rows as f64;
            let m = range.clone().map(|r| set.at(r, c) as f64).sum::<f64>() / n;
            let v = range
                .clone()
                .map(|r| (set.at(r, c) as f64 - m).powi(2))
                .sum::<f64>()
                / n;
            (m, v.sqrt().max(1e-9))
        };
        let ((mq, sq), (mv, sv)) = (stats(0), stats(4));
        for r in range.clone() {
            let q = (set.at(r, 0) as f64 - mq) / sq;
            let v = (set.at(r, 4) as f64 - mv) / sv;
            // Hip flexion rises in swing: angle of (q, -v) turns one way once per stride.
            let turn = (-v).atan2(q).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU;
            bins[r] = ((turn * PHASE_BINS as f64) as usize).min(PHASE_BINS - 1);
        }
    }
    bins
}

/// The mean therapist state per phase bin over the target samples of `train` windows; a bin no
/// training sample reached falls back to the overall training mean.
pub struct PhaseMean {
    means: Vec<[f64; 8]>,
}

impl PhaseMean {
    pub fn fit(set: &WindowSet, bins: &[usize], train: &[usize]) -> PhaseMean {
        let mut sums = vec![[0.0f64; 8]; PHASE_BINS];
        let mut counts = vec![0usize; PHASE_BINS];
        let mut total = [0.0f64; 8];
        let mut n = 0usize;
        for &i in train {
            let t0 = set.target_start(i);
            for (r, &b) in bins.iter().enumerate().skip(t0).take(set.params.window) {
                for f in 0..8 {
                    let y = set.at(r, 8 + f) as f64;
                    sums[b][f] += y;
                    total[f] += y;
                }
                counts[b] += 1;
                n += 1;
            }
        }
        let overall = total.map(|s| s / n.max(1) as f64);
        let means = sums
            .iter()
            .zip(&counts)
            .map(|(s, &c)| if c == 0 { overall } else { s.map(|v| v / c as f64) })
            .collect();
        PhaseMean { means }
    }

    pub fn predict(&self, bin: usize, feature: usize) -> f64 {
        self.means[bin][feature]
    }

    /// rMSE on `windows`, with `bins` from [`phase_bins`] of the same set.
    pub fn rmse(&self, set: &WindowSet, bins: &[usize], windows: &[usize]) -> [f64; 8] {
        rmse_of(set, windows, |r, f| self.predict(bins[r], f))
    }
}

/// rMSE on `test` of the per-phase mean fitted on `train`.
pub fn phase_mean_rmse(set: &WindowSet, train: &[usize], test: &[usize]) -> [f64; 8] {
    let bins = phase_bins(set);
    PhaseMean::fit(set, &bins, train).rmse(set, &bins, test)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::build::WindowParams;

    /// One segment of sinusoidal gait: patient hip sin(2π t/T), therapist = mirrored copy + 0.1
    /// on every position feature.
    fn gait(rows: usize, period: f64, offset: f32) -> WindowSet {
        let mut series = Vec::new();
        for r in 0..rows {
            let w = std::f64::consts::TAU / period;
            let ph = w * r as f64;
            let mut row = [0f32; COLUMNS];
            for j in 0..4 {
                let shift = if j >= 2 { std::f64::consts::PI } else { 0.0 };
                row[j] = (ph + shift).sin() as f32;
                row[4 + j] = (w * (ph + shift).cos()) as f32;
            }
            for f in 0..8 {
                row[8 + f] = row[mirrored_column(f)] + if f < 4 { offset } else { 0.0 };
            }
            series.extend(row);
        }
        let params = WindowParams {
            window: 50,
            shift: 10,
            target_offset: -24,
        };
        WindowSet::single_segment(params, 333.0, series)
    }

    #[test]
    fn mirrored_columns_swap_legs() {
        assert_eq!(
            (0..8).map(mirrored_column).collect::<Vec<_>>(),
            [2, 3, 0, 1, 6, 7, 4, 5]
        );
    }

    #[test]
    fn mirrored_copy_misses_by_the_offset() {
        let set = gait(2000, 333.0, 0.1);
        let all: Vec<usize> = (0..set.len()).collect();
        let r = mirrored_copy_rmse(&set, &all);
        for f in 0..4 {
            assert!((r[f] - 0.1).abs() < 1e-6, "{r:?}");
        }
        for f in 4..8 {
            assert!(r[f] < 1e-6, "{r:?}");
        }
    }

    #[test]
    fn phase_mean_learns_a_periodic_therapist() {
        // A strictly periodic therapist is a function of phase: the per-phase mean fitted on
        // the first windows predicts the later ones to within a bin's width of the curve.
        let set = gait(6000, 333.0, 0.1);
        let n = set.len();
        let (train, test): (Vec<usize>, Vec<usize>) = (0..n).partition(|i| *i < n * 7 / 10);
        let r = phase_mean_rmse(&set, &train, &test);
        let bin_width = std::f64::consts::TAU / PHASE_BINS as f64;
        for f in 0..4 {
            assert!(r[f] < bin_width, "position feature {f}: {r:?}");
        }
        // And far better than predicting the mean (sine rms ≈ 0.71).
        assert!(r[0] < 0.1, "{r:?}");
    }

    #[test]
    fn phase_advances_once_per_stride() {
        let set = gait(3330, 333.0, 0.0);
        let bins = phase_bins(&set);
        let wraps = bins.windows(2).filter(|w| w[1] + PHASE_BINS / 2 < w[0]).count();
        assert_eq!(wraps, 10, "ten strides, ten wraps of the phase");
    }
}
