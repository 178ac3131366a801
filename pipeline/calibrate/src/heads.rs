//! The richer calibration measured beside the corrections: a held-out patient's heads refit
//! on each span from the fold's hidden states (`dyad_calibration::HeadsFit`), scored on the
//! same test windows.

use crate::score::SquaredErrors;
use dyad_calibration::{Heads, HeadsFit, FEATURES};
use dyad_lstm::{TrainedLstm, HIDDEN};
use dyad_windows::WindowSet;
use std::collections::BTreeSet;

/// Windows per forward pass.
const BATCH: usize = 256;
/// The share of a span's windows, its last, held back to choose the ridge strength.
const HELD_BACK: f64 = 0.2;

/// Runs `model` over `windows` and hands `each` every window's index, hidden states (window ×
/// FEATURES × HIDDEN) and targets (window × FEATURES), row-major.
fn each_hidden(
    model: &TrainedLstm,
    set: &WindowSet,
    windows: &[usize],
    mut each: impl FnMut(usize, &[f32], &[f32]),
) {
    let (per_h, per_y) = (
        set.params.window * FEATURES * HIDDEN as usize,
        set.params.window * FEATURES,
    );
    for chunk in windows.chunks(BATCH) {
        let (h, y) = model.hidden_windows(set, chunk);
        let h: Vec<f32> = Vec::try_from(h.flatten(0, -1)).expect("f32 states");
        let y: Vec<f32> = Vec::try_from(y.flatten(0, -1)).expect("f32 targets");
        for ((&i, h), y) in chunk.iter().zip(h.chunks_exact(per_h)).zip(y.chunks_exact(per_y)) {
            each(i, h, y);
        }
    }
}

/// Per span of `spans` with seconds above 0: (seconds, errors on `test`, windows fitted on).
pub fn refit_heads(
    model: &TrainedLstm,
    set: &WindowSet,
    spans: &[(f64, BTreeSet<usize>)],
    test: &[usize],
) -> Vec<(f64, SquaredErrors, usize)> {
    let spans: Vec<&(f64, BTreeSet<usize>)> = spans.iter().filter(|(s, _)| *s > 0.0).collect();
    // A span's windows in time order (indices are chronological within a dyad): its last
    // fifth is held back.
    let held_from: Vec<usize> = spans
        .iter()
        .map(|(_, w)| {
            w.iter()
                .copied()
                .nth(((1.0 - HELD_BACK) * w.len() as f64) as usize)
                .unwrap_or(usize::MAX)
        })
        .collect();
    let mut fits = vec![HeadsFit::new(HIDDEN as usize); spans.len()];
    let all: Vec<usize> = spans
        .iter()
        .flat_map(|(_, w)| w.iter().copied())
        .collect::<BTreeSet<usize>>()
        .into_iter()
        .collect();
    let per_row = FEATURES * HIDDEN as usize;
    each_hidden(model, set, &all, |i, h, y| {
        for (((_, windows), fit), &from) in spans.iter().zip(fits.iter_mut()).zip(&held_from) {
            if windows.contains(&i) {
                for (h, y) in h.chunks_exact(per_row).zip(y.chunks_exact(FEATURES)) {
                    fit.add(h, y, i >= from);
                }
            }
        }
    });
    let prior = model.raw_heads();
    let heads: Vec<Heads> = fits.iter().map(|f| f.heads(&prior)).collect();
    let mut errors = vec![SquaredErrors::default(); heads.len()];
    each_hidden(model, set, test, |_, h, y| {
        for (heads, e) in heads.iter().zip(errors.iter_mut()) {
            for (h, y) in h.chunks_exact(per_row).zip(y.chunks_exact(FEATURES)) {
                let mut row = [0f64; FEATURES];
                heads.predict(h, &mut row);
                e.add_row(&row, y);
            }
        }
    });
    spans
        .iter()
        .zip(errors)
        .map(|((s, w), e)| (*s, e, w.len()))
        .collect()
}
