//! The calibrate stage itself: the corrections, their scores beside the uncorrected model's and
//! the baselines' on the same windows, and `calibrations.json` (every correction fitted).

use crate::score::{each_window, SquaredErrors};
use crate::{CalibrateError, CalibrateJob};
use dyad_calibration::{Correction, Fit as CalibrationFit, Heads, Method};
use dyad_lstm::{feature_metrics, TrainedLstm};
use dyad_stage::{Folders, Metric, Shared, Sink};
use dyad_windows::{Fold, WindowSet};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Every correction the stage fitted, in the stage's output folder.
pub const CALIBRATIONS_FILE: &str = "calibrations.json";

/// The held-out patient's rMSE per span and method (fold PTk; method `none` at 0 s).
pub const CALIBRATED_KEY: &str = "st_calibrated_rmse";
/// The baselines on the same test windows as [`CALIBRATED_KEY`].
pub const CALIBRATED_BASELINE_KEY: &str = "st_calibrated_baseline_rmse";
/// The all-dyads model with a correction per known patient (method `none`: without).
pub const IDENTITY_KEY: &str = "st_identity_rmse";

/// One correction: for a novel patient (fold PTk) fitted on its first `seconds`, for a known
/// one (fold `all`) on its training windows (`seconds` = None).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub fold: String,
    pub dyad: u32,
    /// The patient's id in a bundle: PTk for the k-th dyad of the experiment.
    pub patient: String,
    pub seconds: Option<f64>,
    pub windows: usize,
    pub test_windows: usize,
    /// Method `heads`: the identity, the heads carry the calibration.
    pub correction: Correction,
    /// Method `heads`: the patient's refit heads, in raw units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heads: Option<Heads>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Calibrations {
    pub entries: Vec<Entry>,
    /// The scores, as the stage reported them (what the evaluate stage's table reads).
    pub metrics: Vec<Metric>,
}

impl Calibrations {
    /// `dir/calibrations.json`, as the stage wrote it.
    pub fn read(dir: &Path) -> Result<Calibrations, CalibrateError> {
        let path = dir.join(CALIBRATIONS_FILE);
        let bytes = std::fs::read(&path).map_err(|e| CalibrateError::io(&path, e))?;
        serde_json::from_slice(&bytes)
            .map_err(|e| CalibrateError::io(&path, format!("not the calibrate stage's file: {e}; re-run it")))
    }
}

/// A span as a metric label: `60`, or `7.5`.
fn seconds_label(s: f64) -> String {
    if s.fract() == 0.0 {
        format!("{}", s as i64)
    } else {
        format!("{s}")
    }
}

/// Inputs: `fold_<name>` per fold (the lstm jobs' outputs) and `windows`. The folds are
/// independent: they run side by side on the job's threads, and their results are put
/// together in fold order, so the output is the same for any thread count.
pub fn calibrate_stage(
    job: &CalibrateJob,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<Calibrations, CalibrateError> {
    let set = dyad_windows::read_windows(io.input("windows")?)?;
    let folds = folds(job, io)?;
    let bins = dyad_windows::phase_bins(&set);
    sink.progress(0, folds.len(), "folds");
    // The job's threads (rayon's and libtorch's pools, as the runner sized them) go to the
    // folds, and each fold's forward passes run on one: a fold computes the same for any
    // thread count, and the folds' results are put together in fold order.
    let threads = tch::get_num_threads();
    tch::set_num_threads(1);
    let (done, shared) = (AtomicUsize::new(0), Shared::new(&mut *sink));
    let results: Vec<_> = folds
        .par_iter()
        .map(|(name, fold, dir)| {
            let r = calibrate_fold(job, (&set, &bins), (name, *fold, dir));
            shared.progress(done.fetch_add(1, Ordering::SeqCst) + 1, folds.len(), "folds");
            r
        })
        .collect();
    tch::set_num_threads(threads);
    let mut out = Calibrations::default();
    for result in results {
        let (metrics, entries) = result?;
        for m in metrics {
            sink.metric(m.clone());
            out.metrics.push(m);
        }
        out.entries.extend(entries);
    }
    std::fs::create_dir_all(&io.output).map_err(|e| CalibrateError::io(&io.output, e))?;
    let path = io.output.join(CALIBRATIONS_FILE);
    let bytes = serde_json::to_vec_pretty(&out).map_err(|e| CalibrateError::io(&path, e))?;
    dyad_files::write(&path, &bytes).map_err(|e| CalibrateError::io(&path, e))?;
    Ok(out)
}

/// One fold's scores (labelled with the fold) and corrections.
fn calibrate_fold(
    job: &CalibrateJob,
    (set, bins): (&WindowSet, &[usize]),
    (name, fold, dir): (&str, Fold, &Path),
) -> Result<(Vec<Metric>, Vec<Entry>), CalibrateError> {
    let model = TrainedLstm::load(dir)?;
    let mut metrics = Vec::new();
    let mut out = Calibrations::default();
    let mut emit = |m: Metric| metrics.push(m.label("fold", name));
    match fold {
        Fold::LeaveOut(dyad) => {
            let test = novel(job, set, &model, name, dyad, &mut emit, &mut out)?;
            let train = dyad_windows::fold_split(set, fold).train;
            let phase = dyad_windows::PhaseMean::fit(set, bins, &train);
            for (baseline, rmse) in [
                ("mirrored_copy", dyad_windows::mirrored_copy_rmse(set, &test)),
                ("phase_mean", phase.rmse(set, bins, &test)),
            ] {
                for m in feature_metrics(CALIBRATED_BASELINE_KEY, rmse) {
                    emit(m.label("baseline", baseline));
                }
            }
        }
        Fold::AllDyads | Fold::Identity => known(job, (set, &model, name), &mut emit, &mut out)?,
    }
    Ok((metrics, out.entries))
}

/// The folds among the inputs, in fold order (all, PT1, PT2, ...).
fn folds<'a>(job: &CalibrateJob, io: &'a Folders) -> Result<Vec<(String, Fold, &'a Path)>, CalibrateError> {
    let mut folds = io
        .with_prefix("fold_")
        .map(|(name, dir)| {
            let fold = Fold::from_name(name, &job.dyads).ok_or_else(|| CalibrateError::Fold {
                name: name.into(),
                dyads: job.dyads.len(),
            })?;
            Ok((name.to_string(), fold, dir))
        })
        .collect::<Result<Vec<_>, CalibrateError>>()?;
    if folds.is_empty() {
        return Err(CalibrateError::NoFold);
    }
    folds.sort_by_key(|(_, fold, _)| *fold);
    Ok(folds)
}

/// A novel patient: a correction per span and method, fitted on the span's windows, scored on
/// the test windows after the longest span; returns those test windows.
fn novel(
    job: &CalibrateJob,
    set: &WindowSet,
    model: &TrainedLstm,
    fold: &str,
    dyad: u32,
    emit: &mut dyn FnMut(Metric),
    out: &mut Calibrations,
) -> Result<Vec<usize>, CalibrateError> {
    let split = dyad_windows::calibration_split(set, dyad, &job.params.seconds);
    if split.test.is_empty() {
        let samples: usize = set
            .segments
            .iter()
            .filter(|s| s.dyad == dyad)
            .map(|s| s.rows)
            .sum();
        return Err(CalibrateError::NoTestWindows {
            fold: fold.into(),
            dyad,
            seconds: samples as f64 / set.rate_hz,
            longest: job.longest_s(),
        });
    }
    // Every span's windows are among the longest span's: one pass fits them all.
    let spans: Vec<(f64, std::collections::BTreeSet<usize>)> = split
        .spans
        .iter()
        .map(|(s, w)| (*s, w.iter().copied().collect()))
        .collect();
    let all: std::collections::BTreeSet<usize> = spans.iter().flat_map(|(_, w)| w.iter().copied()).collect();
    let all: Vec<usize> = all.into_iter().collect();
    let mut fits = vec![CalibrationFit::default(); spans.len()];
    each_window(model, set, &all, |i, p, y| {
        for ((_, windows), fit) in spans.iter().zip(fits.iter_mut()) {
            if windows.contains(&i) {
                fit.add(p, y);
            }
        }
    });
    // (seconds, method label, correction, calibration windows)
    let mut corrections: Vec<(f64, &str, Correction, usize)> = Vec::new();
    for ((seconds, windows), fit) in spans.iter().zip(&fits) {
        if *seconds == 0.0 {
            corrections.push((0.0, "none", Correction::identity(Method::Offset), 0));
            continue;
        }
        for m in job.params.methods.iter().filter(|m| m.is_output_correction()) {
            corrections.push((*seconds, m.name(), fit.correction(*m), windows.len()));
        }
    }
    let mut errors = vec![SquaredErrors::default(); corrections.len()];
    each_window(model, set, &split.test, |_, p, y| {
        for ((_, _, c, _), e) in corrections.iter().zip(errors.iter_mut()) {
            e.add(c, p, y);
        }
    });
    for ((seconds, method, correction, windows), e) in corrections.into_iter().zip(&errors) {
        for m in feature_metrics(CALIBRATED_KEY, e.rmse()) {
            emit(m.label("seconds", seconds_label(seconds)).label("method", method));
        }
        if method != "none" {
            out.entries.push(Entry {
                fold: fold.into(),
                dyad,
                patient: fold.into(),
                seconds: Some(seconds),
                windows,
                test_windows: split.test.len(),
                correction,
                heads: None,
            });
        }
    }
    if job.params.methods.contains(&Method::Heads) {
        novel_heads(set, (model, fold, dyad), &spans, &split.test, emit, out)?;
    }
    Ok(split.test)
}

/// A novel patient's heads refit on each span above 0 s, scored on the test windows.
fn novel_heads(
    set: &WindowSet,
    (model, fold, dyad): (&TrainedLstm, &str, u32),
    spans: &[(f64, std::collections::BTreeSet<usize>)],
    test: &[usize],
    emit: &mut dyn FnMut(Metric),
    out: &mut Calibrations,
) -> Result<(), CalibrateError> {
    let spans: Vec<&(f64, std::collections::BTreeSet<usize>)> =
        spans.iter().filter(|(s, _)| *s > 0.0).collect();
    let groups: Vec<&std::collections::BTreeSet<usize>> = spans.iter().map(|(_, w)| w).collect();
    let prior = crate::heads::prior(model, dyad)?;
    let heads = crate::heads::fit_heads(model, set, &groups, &vec![prior; groups.len()]);
    let mut errors = vec![SquaredErrors::default(); heads.len()];
    crate::heads::each_hidden(model, set, test, |_, h, y| {
        for (heads, e) in heads.iter().zip(errors.iter_mut()) {
            crate::heads::add_window(heads, h, y, e);
        }
    });
    for (((seconds, windows), heads), e) in spans.into_iter().zip(heads).zip(&errors) {
        for m in feature_metrics(CALIBRATED_KEY, e.rmse()) {
            emit(
                m.label("seconds", seconds_label(*seconds))
                    .label("method", Method::Heads.name()),
            );
        }
        out.entries.push(Entry {
            fold: fold.into(),
            dyad,
            patient: fold.into(),
            seconds: Some(*seconds),
            windows: windows.len(),
            test_windows: test.len(),
            correction: Correction::identity(Method::Heads),
            heads: Some(heads),
        });
    }
    Ok(())
}

/// Known patients: per dyad and method a correction fitted on the all-dyads model's (fold
/// `all` or `identity`) own training windows of that dyad, scored on the test windows (each
/// with its dyad's).
fn known(
    job: &CalibrateJob,
    (set, model, fold): (&WindowSet, &TrainedLstm, &str),
    emit: &mut dyn FnMut(Metric),
    out: &mut Calibrations,
) -> Result<(), CalibrateError> {
    let split = dyad_windows::fold_split(set, Fold::AllDyads);
    let mut fits: BTreeMap<u32, (CalibrationFit, usize)> = BTreeMap::new();
    each_window(model, set, &split.train, |i, p, y| {
        let fit = fits.entry(set.window_dyad[i]).or_default();
        fit.0.add(p, y);
        fit.1 += 1;
    });
    let none = Correction::identity(Method::Offset);
    let corrections = job.params.methods.iter().filter(|m| m.is_output_correction());
    let methods: Vec<(&str, BTreeMap<u32, Correction>)> = std::iter::once(("none", BTreeMap::new()))
        .chain(corrections.map(|&m| {
            let per_dyad = fits.iter().map(|(d, (fit, _))| (*d, fit.correction(m))).collect();
            (m.name(), per_dyad)
        }))
        .collect();
    let mut errors = vec![SquaredErrors::default(); methods.len()];
    each_window(model, set, &split.test, |i, p, y| {
        let dyad = set.window_dyad[i];
        for ((_, per_dyad), e) in methods.iter().zip(errors.iter_mut()) {
            e.add(per_dyad.get(&dyad).unwrap_or(&none), p, y);
        }
    });
    for ((method, per_dyad), e) in methods.into_iter().zip(&errors) {
        for m in feature_metrics(IDENTITY_KEY, e.rmse()) {
            emit(m.label("method", method));
        }
        for (dyad, correction) in per_dyad {
            let test_windows = split.test.iter().filter(|&&i| set.window_dyad[i] == dyad).count();
            out.entries.push(Entry {
                fold: fold.into(),
                dyad,
                patient: Fold::LeaveOut(dyad).name(&job.dyads),
                seconds: None,
                windows: fits[&dyad].1,
                test_windows,
                correction,
                heads: None,
            });
        }
    }
    if job.params.methods.contains(&Method::Heads) {
        known_heads(job, (set, model, fold), &split, emit, out)?;
    }
    Ok(())
}

/// Known patients' heads, each refit on its own training windows, scored on the test windows
/// (each with its dyad's heads).
fn known_heads(
    job: &CalibrateJob,
    (set, model, fold): (&WindowSet, &TrainedLstm, &str),
    split: &dyad_windows::FoldSplit,
    emit: &mut dyn FnMut(Metric),
    out: &mut Calibrations,
) -> Result<(), CalibrateError> {
    let mut by_dyad: BTreeMap<u32, std::collections::BTreeSet<usize>> = BTreeMap::new();
    for &i in &split.train {
        by_dyad.entry(set.window_dyad[i]).or_default().insert(i);
    }
    let priors = by_dyad
        .keys()
        .map(|d| crate::heads::prior(model, *d))
        .collect::<Result<Vec<_>, _>>()?;
    let groups: Vec<&std::collections::BTreeSet<usize>> = by_dyad.values().collect();
    let heads: BTreeMap<u32, Heads> = by_dyad
        .keys()
        .copied()
        .zip(crate::heads::fit_heads(model, set, &groups, &priors))
        .collect();
    let mut errors = SquaredErrors::default();
    crate::heads::each_hidden(model, set, &split.test, |i, h, y| {
        if let Some(heads) = heads.get(&set.window_dyad[i]) {
            crate::heads::add_window(heads, h, y, &mut errors);
        }
    });
    for m in feature_metrics(IDENTITY_KEY, errors.rmse()) {
        emit(m.label("method", Method::Heads.name()));
    }
    for (dyad, heads) in heads {
        out.entries.push(Entry {
            fold: fold.into(),
            dyad,
            patient: Fold::LeaveOut(dyad).name(&job.dyads),
            seconds: None,
            windows: by_dyad[&dyad].len(),
            test_windows: split.test.iter().filter(|&&i| set.window_dyad[i] == dyad).count(),
            correction: Correction::identity(Method::Heads),
            heads: Some(heads),
        });
    }
    Ok(())
}
