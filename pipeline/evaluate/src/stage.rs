//! The evaluate stage itself: rows gathered from the folds, the windows and the truth, then
//! the table built from them by `dyad-table` (the same builder `dyad table` and the API use on
//! stored metrics, so the three agree).

use crate::{baselines::baselines, by_row, EvaluateError};
use dyad_lstm::{feature_metrics, FoldEvaluation, TrainedLstm};
use dyad_stage::{Folders, Metric, Sink};
use dyad_table::StTable;
use dyad_windows::Fold;
use rayon::prelude::*;
use serde::Deserialize;
use std::path::Path;

/// The table in three forms, file name and content.
pub const TABLE_FILES: [&str; 3] = ["table.md", "table.csv", "table.json"];

/// What the planner gives the stage: the experiment's dyads in order, which name the folds
/// (PTk is the k-th).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluateParams {
    pub dyads: Vec<u32>,
}

impl EvaluateParams {
    /// The planner lists each dyad once; PTk names the k-th.
    pub fn validate(self) -> Result<EvaluateParams, EvaluateError> {
        let mut seen = std::collections::BTreeSet::new();
        match self.dyads.iter().find(|d| !seen.insert(**d)) {
            Some(d) => Err(EvaluateError::DuplicateDyad { dyad: *d }),
            None => Ok(self),
        }
    }
}

/// A metric as a row of the table builder: (key, value, labels JSON).
type Row = (String, f64, String);

fn row(m: &Metric) -> Row {
    let labels = serde_json::to_string(&m.labels).expect("string labels serialise");
    (m.key.clone(), m.value, labels)
}

/// Inputs: `fold_<name>` (an lstm job's output) per fold, and optionally `windows` (for the
/// baselines and the by-row rMSE), `calibrate` (the per-patient rows) and `truth` (the
/// simulator's noise floor).
pub fn evaluate_stage(
    params: &EvaluateParams,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<StTable, EvaluateError> {
    let mut rows = fold_rows(io)?;
    std::fs::create_dir_all(&io.output).map_err(|e| EvaluateError::io(&io.output, e))?;
    if let Some(dir) = io.optional("windows") {
        rows.extend(window_rows(params, io, dir, sink)?);
    }
    if let Some(dir) = io.optional("calibrate") {
        rows.extend(dyad_calibrate::Calibrations::read(dir)?.metrics.iter().map(row));
    }
    if let Some(truth) = io.optional("truth") {
        rows.extend(noise_floor_rows(&truth.join(dyad_sim::TRUTH_FILE))?);
    }
    let table = dyad_table::st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str())))
        .ok_or(EvaluateError::NoFold)?;
    for (file, text) in TABLE_FILES
        .into_iter()
        .zip([table.markdown(), table.csv(), table.json()])
    {
        let path = io.output.join(file);
        dyad_files::write(&path, text.as_bytes()).map_err(|e| EvaluateError::io(&path, e))?;
    }
    for (quantity, unit, loo) in [
        ("position", "deg", table.loo_position),
        ("velocity", "deg/s", table.loo_velocity),
    ] {
        if let Some((mean, std)) = loo {
            sink.metric(Metric::new(&format!("st_loo_{quantity}_rmse_mean"), mean).label("unit", unit));
            sink.metric(Metric::new(&format!("st_loo_{quantity}_rmse_std"), std).label("unit", unit));
        }
    }
    Ok(table)
}

/// Each fold's test rMSE, from its `evaluation.json`.
fn fold_rows(io: &Folders) -> Result<Vec<Row>, EvaluateError> {
    let mut rows = Vec::new();
    for (fold, dir) in io.with_prefix("fold_") {
        let e = FoldEvaluation::read(dir)?;
        rows.extend(
            feature_metrics("st_rmse", e.rmse_raw)
                .into_iter()
                .map(|m| row(&m.label("fold", fold))),
        );
    }
    Ok(rows)
}

/// The baselines and the rMSE by output row of every fold, on the fold's test windows; writes
/// `rmse_by_row.csv`.
fn window_rows(
    params: &EvaluateParams,
    io: &Folders,
    windows: &Path,
    sink: &mut dyn Sink,
) -> Result<Vec<Row>, EvaluateError> {
    let set = dyad_windows::read_windows(windows)?;
    let folds: Vec<(String, Fold)> = io
        .with_prefix("fold_")
        .map(|(name, _)| {
            let fold = Fold::from_name(name, &params.dyads).ok_or_else(|| EvaluateError::Fold {
                name: name.into(),
                dyads: params.dyads.len(),
            })?;
            Ok((name.to_string(), fold))
        })
        .collect::<Result<_, EvaluateError>>()?;
    let mut rows = Vec::new();
    for (baseline, fold, rmse) in baselines(&set, &folds) {
        for m in feature_metrics("st_baseline_rmse", rmse) {
            let m = m.label("baseline", baseline).label("fold", &fold);
            rows.push(row(&m));
            sink.metric(m);
        }
    }
    let bands = by_row::bands(set.params.window, set.params.target_offset);
    // The folds side by side on the job's threads (rayon's pool, as the runner sized it), each
    // one's forward passes on one libtorch thread, the results in fold order: the same output
    // for any thread count.
    let threads = tch::get_num_threads();
    tch::set_num_threads(1);
    let by_rows: Vec<Result<_, EvaluateError>> = folds
        .par_iter()
        .map(|(name, fold)| {
            let model = TrainedLstm::load(io.input(&format!("fold_{name}"))?)?;
            Ok(model.rmse_by_row(&set, &dyad_windows::fold_split(&set, *fold).test))
        })
        .collect();
    tch::set_num_threads(threads);
    let mut profiles = Vec::new();
    for ((name, _), by_row) in folds.iter().zip(by_rows) {
        let by_row = by_row?;
        for m in by_row::metrics(name, &by_row, &bands) {
            rows.push(row(&m));
            sink.metric(m);
        }
        profiles.push((name.clone(), by_row));
    }
    let path = io.output.join(by_row::CSV_FILE);
    dyad_files::write(&path, by_row::csv(&profiles, set.params.target_offset).as_bytes())
        .map_err(|e| EvaluateError::io(&path, e))?;
    Ok(rows)
}

/// The simulator's noise floor per therapist joint, from `truth.json`.
fn noise_floor_rows(path: &Path) -> Result<Vec<Row>, EvaluateError> {
    let bytes = std::fs::read(path).map_err(|e| EvaluateError::io(path, e))?;
    let truth: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| EvaluateError::io(path, e))?;
    let mut rows = Vec::new();
    for (key, unit) in [("position_rad", "rad"), ("velocity_rad_s", "rad/s")] {
        for (j, v) in truth["noise_floor"][key]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
        {
            let labels = serde_json::json!({"joint": (j + 1).to_string(), "unit": unit});
            rows.push((
                "noise_floor".into(),
                v.as_f64().unwrap_or(f64::NAN),
                labels.to_string(),
            ));
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_stage::Collected;

    fn evaluation(dir: &Path, fold: &str, rmse_deg: f64) {
        std::fs::create_dir_all(dir).unwrap();
        let rmse_raw = [rmse_deg.to_radians(); 8];
        let e = serde_json::json!({
            "fold": fold, "rmse_raw": rmse_raw, "seconds": 1.0,
            "test_windows": 1, "train_windows": 1, "units": dyad_lstm::FEATURE_UNITS, "validation_windows": 1,
        });
        std::fs::write(dir.join(dyad_lstm::EVALUATION_FILE), e.to_string()).unwrap();
    }

    #[test]
    fn folds_alone_make_a_table_and_the_leave_one_out_summary() {
        let tmp = tempfile::tempdir().unwrap();
        let mut io = Folders {
            job: "evaluate".into(),
            inputs: Default::default(),
            output: tmp.path().join("out"),
            scratch: None,
        };
        for (name, deg) in [("all", 4.0), ("PT1", 5.0), ("PT2", 7.0)] {
            let dir = tmp.path().join(name);
            evaluation(&dir, name, deg);
            io.inputs.insert(format!("fold_{name}"), dir);
        }
        let mut sink = Collected::default();
        let table = evaluate_stage(&EvaluateParams { dyads: vec![3, 9] }, &io, &mut sink).unwrap();
        let (mean, std) = table.loo_position.unwrap();
        assert!(
            (mean - 6.0).abs() < 1e-9 && (std - 1.0).abs() < 1e-9,
            "{mean} ± {std}"
        );
        assert_eq!(sink.values("st_loo_position_rmse_mean"), [mean]);
        for file in TABLE_FILES {
            assert!(io.output.join(file).is_file(), "{file}");
        }
    }

    #[test]
    fn without_folds_the_stage_refuses_and_says_what_it_needs() {
        let tmp = tempfile::tempdir().unwrap();
        let io = Folders {
            job: "evaluate".into(),
            inputs: Default::default(),
            output: tmp.path().join("out"),
            scratch: None,
        };
        let e =
            evaluate_stage(&EvaluateParams { dyads: vec![] }, &io, &mut Collected::default()).unwrap_err();
        assert!(e.to_string().contains("fold_<name>"), "{e}");
    }
}
