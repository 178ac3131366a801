//! The model over a list of windows, and the rMSE of corrected predictions, in raw units.

use dyad_calibration::{Correction, FEATURES};
use dyad_lstm::TrainedLstm;
use dyad_windows::WindowSet;

/// Windows per forward pass: the evaluation's batch.
const BATCH: usize = 1024;

/// Runs `model` over `windows` in batches and hands `each` every window's index, predictions
/// and targets (window × 8 values each, row-major, raw units).
pub fn each_window(
    model: &TrainedLstm,
    set: &WindowSet,
    windows: &[usize],
    mut each: impl FnMut(usize, &[f32], &[f32]),
) {
    let per = set.params.window * FEATURES;
    for chunk in windows.chunks(BATCH) {
        let (p, y) = model.predict_windows(set, chunk);
        let p: Vec<f32> = Vec::try_from(p.flatten(0, -1)).expect("f32 predictions");
        let y: Vec<f32> = Vec::try_from(y.flatten(0, -1)).expect("f32 targets");
        for ((&i, p), y) in chunk.iter().zip(p.chunks_exact(per)).zip(y.chunks_exact(per)) {
            each(i, p, y);
        }
    }
}

/// Squared errors per feature over every row of the windows added.
#[derive(Clone, Debug, Default)]
pub struct SquaredErrors {
    rows: usize,
    sum: [f64; FEATURES],
}

impl SquaredErrors {
    /// One window's rows, corrected by `c` first.
    pub fn add(&mut self, c: &Correction, predicted: &[f32], truth: &[f32]) {
        for (p, t) in predicted.chunks_exact(FEATURES).zip(truth.chunks_exact(FEATURES)) {
            let mut row: [f64; FEATURES] = std::array::from_fn(|f| f64::from(p[f]));
            c.apply(&mut row);
            self.add_row(&row, t);
        }
    }

    /// One predicted row against its truth.
    pub fn add_row(&mut self, row: &[f64; FEATURES], truth: &[f32]) {
        for f in 0..FEATURES {
            let e = row[f] - f64::from(truth[f]);
            self.sum[f] += e * e;
        }
        self.rows += 1;
    }

    /// rMSE per feature, raw units.
    pub fn rmse(&self) -> [f64; FEATURES] {
        self.sum.map(|s| (s / self.rows.max(1) as f64).sqrt())
    }
}
