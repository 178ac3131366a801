//! A new patient calibrated on the day (issue 21.4): the bundle's model over a recording's
//! first seconds with the therapist, every row of every window against the therapist's
//! recorded state at that row's time. An output correction is fitted in closed form
//! (`dyad_calibration::Fit`); the heads are refit on the native kernel's hidden states
//! (`dyad_calibration::HeadsFit`, the last fifth of the span held back to choose the ridge).
//! The rest of the recording, when there is any, scores the calibration on windows it never saw.

use crate::bundle::{Bundle, Layout};
use crate::engine::Predictor;
use crate::error::NodeError;
use crate::recording::Recording;
use crate::replay::{truth_at, Windows};
use dyad_bundle::{CalibrationMethod, Correction, Heads};
use dyad_calibration::{Fit, HeadsFit, FEATURES};
use dyad_kernel::HIDDEN;
use dyad_torchscript::WINDOW;
use std::time::Duration;

/// Windows per forward pass.
const BATCH: usize = 64;
/// The share of the span's windows, its last, held back to choose the heads' ridge strength
/// (as the calibrate stage does).
const HELD_BACK: f64 = 0.2;

/// What a calibration from a recording found.
#[derive(Clone, Debug)]
pub struct Fitted {
    /// The identity for method `heads`.
    pub correction: Correction,
    pub heads: Option<Heads>,
    /// Windows wholly within the span, and their rows with a recorded therapist state.
    pub windows: usize,
    pub rows: usize,
    /// On the windows after the span (none when the recording ends with it): their count and
    /// the position rMSE (rad, mean of the four joints' squares) without and with the calibration.
    pub after: Option<(usize, f64, f64)>,
}

/// A recording's windows and which of them calibrate and which score.
struct Spans<'a> {
    rec: &'a Recording,
    windows: Windows,
    period_s: f64,
    newest: usize,
    inside: Vec<usize>,
    after: Vec<usize>,
}

impl<'a> Spans<'a> {
    fn new(rec: &'a Recording, layout: &Layout, seconds: f64, stale_timeout: Duration) -> Spans<'a> {
        let windows = Windows::of(rec, layout, stale_timeout);
        let t0 = rec.input.first().map_or(0.0, |s| s.0);
        let newest = layout.newest_output_row;
        let time = |i: usize| rec.input.get(i).map(|s| s.0 - t0);
        // A window reads inputs end-49..=end and rows predict end-newest..=end+49-newest;
        // newest is a row of the window, so the inputs start it and the last row (or the
        // newest input) ends it.
        let first = |end: usize| end + 1 - WINDOW;
        let last = |end: usize| end.max(end + WINDOW - 1 - newest);
        let inside = windows
            .ends
            .iter()
            .copied()
            .filter(|&e| time(last(e)).is_some_and(|t| t < seconds))
            .collect();
        let after = windows
            .ends
            .iter()
            .copied()
            .filter(|&e| time(first(e)).is_some_and(|t| t >= seconds) && time(last(e)).is_some())
            .collect();
        Spans {
            rec,
            windows,
            period_s: 1.0 / layout.rate_hz,
            newest,
            inside,
            after,
        }
    }

    /// Row r of the window ending at `end` and the therapist's recorded state at its time,
    /// for the rows that have one (the newest input is row `newest`, so row r is input sample
    /// end + r − newest; end ≥ 49 ≥ newest).
    fn truths(&self, end: usize) -> impl Iterator<Item = (usize, [f64; FEATURES])> + '_ {
        (0..WINDOW)
            .filter_map(move |r| truth_at(self.rec, self.period_s, end + r - self.newest).map(|t| (r, t)))
    }

    /// `each(window's position among ends, end, outputs)` for the windows `ends`, in batches.
    fn each_output(
        &self,
        model: &mut dyn Predictor,
        ends: &[usize],
        mut each: impl FnMut(usize, usize, &[f32]),
    ) -> Result<(), NodeError> {
        for (c, chunk) in ends.chunks(BATCH).enumerate() {
            let out = self.windows.predict(model, self.rec, chunk)?;
            for (b, (&end, out)) in chunk.iter().zip(out.chunks_exact(WINDOW * FEATURES)).enumerate() {
                each(c * BATCH + b, end, out);
            }
        }
        Ok(())
    }

    /// Position rMSE (rad) of `model`'s rows over the windows `ends`, once per correction in
    /// `cs`, in one pass of the model; `None` without a row to score.
    fn rmse(
        &self,
        model: &mut dyn Predictor,
        ends: &[usize],
        cs: &[&Correction],
    ) -> Result<Option<Vec<f64>>, NodeError> {
        let (mut sums, mut n) = (vec![0.0; cs.len()], 0usize);
        self.each_output(model, ends, |_, end, out| {
            for (r, truth) in self.truths(end) {
                for (c, sum) in cs.iter().zip(sums.iter_mut()) {
                    let mut row: [f64; FEATURES] = std::array::from_fn(|f| f64::from(out[r * FEATURES + f]));
                    c.apply(&mut row);
                    *sum += (0..4).map(|j| (row[j] - truth[j]).powi(2)).sum::<f64>();
                }
                n += 4;
            }
        })?;
        Ok((n > 0).then(|| sums.iter().map(|s| (s / n as f64).sqrt()).collect()))
    }

    fn no_rows(&self, seconds: f64) -> NodeError {
        NodeError::Replay {
            path: self.rec.path.clone(),
            message: format!(
                "its first {seconds} s hold no complete window with the therapist's state (a window spans {:.0} ms); raise --seconds or record longer",
                (2 * WINDOW - 1 - self.newest).max(WINDOW) as f64 * self.period_s * 1000.0
            ),
        }
    }
}

/// Fits `method` on the windows of `rec` that lie wholly within its first `seconds` (from the
/// first input sample to the last row's target), and scores it on the windows that start after.
/// An output correction runs the bundle's window module; the heads, its native kernel.
pub fn fit_recording(
    bundle: &mut Bundle,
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
    let spans = Spans::new(rec, &bundle.layout, seconds, stale_timeout);
    if method == CalibrationMethod::Heads {
        return fit_heads(bundle, &spans, seconds);
    }
    let model = &mut bundle.model;
    let mut fit = Fit::default();
    spans.each_output(model, &spans.inside, |_, end, out| {
        for (r, truth) in spans.truths(end) {
            let truth: [f32; FEATURES] = truth.map(|v| v as f32);
            fit.add(&out[r * FEATURES..(r + 1) * FEATURES], &truth);
        }
    })?;
    if fit.rows() == 0 {
        return Err(spans.no_rows(seconds));
    }
    let correction = fit.correction(method);
    let scores = spans.rmse(model, &spans.after, &[&Correction::identity(method), &correction])?;
    Ok(Fitted {
        after: scores.map(|s| (spans.after.len(), s[0], s[1])),
        correction,
        heads: None,
        windows: spans.inside.len(),
        rows: fit.rows(),
    })
}

/// The heads refit on the native kernel's hidden states, toward the model's own heads.
fn fit_heads(bundle: &Bundle, spans: &Spans, seconds: f64) -> Result<Fitted, NodeError> {
    let Some(native) = &bundle.native else {
        return Err(NodeError::param(
            "--method",
            "heads",
            format!(
                "{} has no weights for the native kernel, which runs a patient's heads; re-package the bundle, or use --method affine",
                bundle.model_path.display()
            ),
        ));
    };
    let mut kernel = native.kernel_with(None)?;
    let held_from = ((1.0 - HELD_BACK) * spans.inside.len() as f64) as usize;
    let mut fit = HeadsFit::new(HIDDEN);
    let mut rows = 0;
    for (c, chunk) in spans.inside.chunks(BATCH).enumerate() {
        let hidden = kernel
            .hidden(&spans.windows.values(chunk))
            .map_err(|e| NodeError::Replay {
                path: spans.rec.path.clone(),
                message: format!("the native kernel's hidden states: {e}"),
            })?;
        let per_row = FEATURES * HIDDEN;
        for (b, (&end, h)) in chunk
            .iter()
            .zip(hidden.chunks_exact(WINDOW * per_row))
            .enumerate()
        {
            for (r, truth) in spans.truths(end) {
                let truth: [f32; FEATURES] = truth.map(|v| v as f32);
                fit.add(
                    &h[r * per_row..(r + 1) * per_row],
                    &truth,
                    c * BATCH + b >= held_from,
                );
                rows += 1;
            }
        }
    }
    if rows == 0 {
        return Err(spans.no_rows(seconds));
    }
    let heads = fit.heads(&native.weights.raw_heads());
    let identity = Correction::identity(CalibrationMethod::Heads);
    // Two models (the model's heads, the patient's): one pass each.
    let before = spans.rmse(&mut kernel, &spans.after, &[&identity])?.map(|s| s[0]);
    let with = spans
        .rmse(&mut native.kernel_with(Some(&heads))?, &spans.after, &[&identity])?
        .map(|s| s[0]);
    Ok(Fitted {
        correction: identity,
        heads: Some(heads),
        windows: spans.inside.len(),
        rows,
        after: before.zip(with).map(|(b, w)| (spans.after.len(), b, w)),
    })
}
