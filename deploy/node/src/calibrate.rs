//! A new patient calibrated on the day (issue 21.4): the bundle's model over a recording's
//! first seconds with the therapist, every row of every window against the therapist's
//! recorded state at that row's time, fitted in closed form (`dyad_calibration`). The rest of
//! the recording, when there is any, scores the correction on windows it never saw.

use crate::bundle::Layout;
use crate::engine::Predictor;
use crate::error::NodeError;
use crate::recording::Recording;
use crate::replay::{truth_at, Windows};
use dyad_bundle::{CalibrationMethod, Correction};
use dyad_calibration::{Fit, FEATURES};
use dyad_torchscript::WINDOW;
use std::time::Duration;

/// Windows per forward pass.
const BATCH: usize = 64;

/// What a calibration from a recording found.
#[derive(Clone, Debug)]
pub struct Fitted {
    pub correction: Correction,
    /// Windows wholly within the span, and their rows with a recorded therapist state.
    pub windows: usize,
    pub rows: usize,
    /// On the windows after the span (none when the recording ends with it): their count and
    /// the position rMSE (rad, mean of the four joints' squares) without and with the correction.
    pub after: Option<(usize, f64, f64)>,
}

/// Fits `method` on the windows of `rec` that lie wholly within its first `seconds` (from the
/// first input sample to the last row's target), and scores it on the windows that start after.
pub fn fit_recording(
    model: &mut dyn Predictor,
    layout: &Layout,
    rec: &Recording,
    seconds: f64,
    stale_timeout: Duration,
    method: CalibrationMethod,
) -> Result<Fitted, NodeError> {
    if rec.truth.is_none() {
        return Err(NodeError::Replay {
            path: rec.path.clone(),
            message: format!(
                "{}; a calibration needs the therapist's joint states beside the patient's",
                rec.no_truth_reason.as_deref().unwrap_or("no therapist data")
            ),
        });
    }
    let period_s = 1.0 / layout.rate_hz;
    let windows = Windows::of(rec, layout, stale_timeout);
    let t0 = rec.input.first().map_or(0.0, |s| s.0);
    let newest = layout.newest_output_row;
    let time = |i: usize| rec.input.get(i).map(|s| s.0 - t0);
    // A window reads inputs end-49..=end and rows predict end-newest..=end+49-newest; newest is
    // a row of the window, so the inputs start it and the last row (or the newest input) ends it.
    let first = |end: usize| end + 1 - WINDOW;
    let last = |end: usize| end.max(end + WINDOW - 1 - newest);
    let inside: Vec<usize> = windows
        .ends
        .iter()
        .copied()
        .filter(|&e| time(last(e)).is_some_and(|t| t < seconds))
        .collect();
    let after: Vec<usize> = windows
        .ends
        .iter()
        .copied()
        .filter(|&e| time(first(e)).is_some_and(|t| t >= seconds) && time(last(e)).is_some())
        .collect();
    // The newest input is row `newest`, so row r is input sample end + r − newest (end ≥ 49 ≥ newest).
    let rows_of = |end: usize| (0..WINDOW).map(move |r| (r, end + r - newest));
    let mut fit = Fit::default();
    for chunk in inside.chunks(BATCH) {
        let out = windows.predict(model, rec, chunk)?;
        for (b, &end) in chunk.iter().enumerate() {
            for (r, index) in rows_of(end) {
                if let Some(truth) = truth_at(rec, period_s, index) {
                    let at = (b * WINDOW + r) * FEATURES;
                    let truth: [f32; FEATURES] = truth.map(|v| v as f32);
                    fit.add(&out[at..at + FEATURES], &truth);
                }
            }
        }
    }
    if fit.rows() == 0 {
        return Err(NodeError::Replay {
            path: rec.path.clone(),
            message: format!(
                "its first {seconds} s hold no complete window with the therapist's state (a window spans {:.0} ms); raise --seconds or record longer",
                (2 * WINDOW - 1 - newest).max(WINDOW) as f64 * period_s * 1000.0
            ),
        });
    }
    let correction = fit.correction(method);
    let score = score(model, &windows, rec, period_s, newest, &after, &correction)?;
    Ok(Fitted {
        correction,
        windows: inside.len(),
        rows: fit.rows(),
        after: score.map(|(before, with)| (after.len(), before, with)),
    })
}

/// Position rMSE (rad) over every row of the windows `ends`, without and with `c`.
fn score(
    model: &mut dyn Predictor,
    windows: &Windows,
    rec: &Recording,
    period_s: f64,
    newest: usize,
    ends: &[usize],
    c: &Correction,
) -> Result<Option<(f64, f64)>, NodeError> {
    let (mut before, mut with, mut n) = (0.0, 0.0, 0usize);
    for chunk in ends.chunks(BATCH) {
        let out = windows.predict(model, rec, chunk)?;
        for (b, &end) in chunk.iter().enumerate() {
            for r in 0..WINDOW {
                let Some(truth) = truth_at(rec, period_s, end + r - newest) else {
                    continue;
                };
                let at = (b * WINDOW + r) * FEATURES;
                let mut row: [f64; FEATURES] = std::array::from_fn(|f| f64::from(out[at + f]));
                for j in 0..4 {
                    before += (row[j] - truth[j]).powi(2);
                }
                c.apply(&mut row);
                for j in 0..4 {
                    with += (row[j] - truth[j]).powi(2);
                }
                n += 4;
            }
        }
    }
    Ok((n > 0).then(|| ((before / n as f64).sqrt(), (with / n as f64).sqrt())))
}
