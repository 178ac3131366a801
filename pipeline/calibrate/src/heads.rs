//! The richer calibration (method `heads`): a patient's eight output heads refit on its windows
//! from the model's hidden states (`dyad_calibration::HeadsFit`), ridge toward the model's own
//! heads, and scored on the test windows.

use crate::score::SquaredErrors;
use crate::CalibrateError;
use dyad_calibration::{Heads, HeadsFit, FEATURES};
use dyad_lstm::{TrainedLstm, HIDDEN};
use dyad_windows::WindowSet;
use std::collections::BTreeSet;

/// Windows per forward pass.
const BATCH: usize = 256;
/// The share of a group's windows, its last, held back to choose the ridge strength.
const HELD_BACK: f64 = 0.2;

/// Runs `model` over `windows` and hands `each` every window's index, hidden states (window ×
/// FEATURES × HIDDEN) and targets (window × FEATURES), row-major.
pub fn each_hidden(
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

/// The heads of `model` in raw units, for the patient `dyad` when the model holds identities
/// (its per-patient output biases in them): what a refit is pulled toward.
pub fn prior(model: &TrainedLstm, dyad: u32) -> Result<Vec<Vec<f64>>, CalibrateError> {
    let weights = if model.meta.patients.contains(&dyad) {
        model.for_patient(dyad).native_weights()?
    } else {
        model.native_weights()?
    };
    Ok(weights.raw_heads())
}

/// Heads per group of windows (each a patient's, in time order: indices are chronological
/// within a dyad), each fitted on its group with its last fifth held back to choose the ridge,
/// toward `priors` (one per group).
pub fn fit_heads(
    model: &TrainedLstm,
    set: &WindowSet,
    groups: &[&BTreeSet<usize>],
    priors: &[Vec<Vec<f64>>],
) -> Vec<Heads> {
    let held_from: Vec<usize> = groups
        .iter()
        .map(|w| {
            w.iter()
                .copied()
                .nth(((1.0 - HELD_BACK) * w.len() as f64) as usize)
                .unwrap_or(usize::MAX)
        })
        .collect();
    let mut fits = vec![HeadsFit::new(HIDDEN as usize); groups.len()];
    let all: Vec<usize> = groups
        .iter()
        .flat_map(|w| w.iter().copied())
        .collect::<BTreeSet<usize>>()
        .into_iter()
        .collect();
    each_hidden(model, set, &all, |i, h, y| {
        for ((windows, fit), &from) in groups.iter().zip(fits.iter_mut()).zip(&held_from) {
            if windows.contains(&i) {
                for (h, y) in h
                    .chunks_exact(FEATURES * HIDDEN as usize)
                    .zip(y.chunks_exact(FEATURES))
                {
                    fit.add(h, y, i >= from);
                }
            }
        }
    });
    fits.iter().zip(priors).map(|(f, p)| f.heads(p)).collect()
}

/// One window's rows (its hidden states and targets, as [`each_hidden`] hands them) predicted
/// by `heads` into `errors`.
pub fn add_window(heads: &Heads, hidden: &[f32], truth: &[f32], errors: &mut SquaredErrors) {
    for (h, y) in hidden
        .chunks_exact(FEATURES * HIDDEN as usize)
        .zip(truth.chunks_exact(FEATURES))
    {
        let mut row = [0f64; FEATURES];
        heads.predict(h, &mut row);
        errors.add_row(&row, y);
    }
}
