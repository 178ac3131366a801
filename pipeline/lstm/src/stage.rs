//! The lstm stage: one fold trained, evaluated on its test windows and saved, with the fold's
//! `evaluation.json` (what the evaluate and package stages read back).

use crate::{train, LstmError, LstmParams, Progress, ValidLstmParams};
use dyad_stage::{Folders, Metric, Sink};
use dyad_windows::Fold;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const EVALUATION_FILE: &str = "evaluation.json";

/// Feature units in the model's order: four joint positions, then four velocities.
pub const FEATURE_UNITS: [&str; 8] = ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"];

/// `evaluation.json`. Fields in alphabetical order: the file was first written from a JSON
/// object, whose keys serde_json sorts, and its bytes must not change.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FoldEvaluation {
    pub fold: String,
    /// Per feature, raw units ([`FEATURE_UNITS`]).
    pub rmse_raw: Vec<f64>,
    pub seconds: f64,
    pub test_windows: usize,
    pub train_windows: usize,
    pub units: Vec<String>,
    pub validation_windows: usize,
}

impl FoldEvaluation {
    pub fn read(dir: &Path) -> Result<FoldEvaluation, LstmError> {
        let path = dir.join(EVALUATION_FILE);
        let io = |message: String| LstmError::Io {
            path: path.clone(),
            message,
        };
        let bytes = std::fs::read(&path).map_err(|e| io(e.to_string()))?;
        serde_json::from_slice(&bytes)
            .map_err(|e| io(format!("not a fold evaluation: {e}; re-run the lstm stage")))
    }

    fn write(&self, dir: &Path) -> Result<(), LstmError> {
        let path = dir.join(EVALUATION_FILE);
        let bytes = serde_json::to_vec_pretty(self).map_err(|e| LstmError::Data(e.to_string()))?;
        std::fs::write(&path, bytes).map_err(|e| LstmError::Io {
            path,
            message: e.to_string(),
        })
    }
}

/// Per-feature rMSE (rad, rad/s in feature order) as metrics in deg and deg/s, labelled with
/// joint, quantity and unit; callers add the fold (and the baseline).
pub fn feature_metrics(key: &str, rmse_raw: impl IntoIterator<Item = f64>) -> Vec<Metric> {
    const QUANTITIES: [(&str, &str); 2] = [("position", "deg"), ("velocity", "deg/s")];
    rmse_raw
        .into_iter()
        .enumerate()
        .map(|(f, r)| {
            let (quantity, unit) = QUANTITIES[f / 4];
            Metric::new(key, r.to_degrees())
                .label("joint", f % 4 + 1)
                .label("quantity", quantity)
                .label("unit", unit)
        })
        .collect()
}

/// Which fold a job trains: the planner puts `fold` ("all" or the left-out dyad) and
/// `fold_name` (`all`, `PTk`) beside the `[lstm]` table in the job's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldJob {
    pub fold: Fold,
    pub name: String,
}

impl FoldJob {
    /// Splits a job's parameters into the fold and the training parameters.
    pub fn from_params(params: &serde_json::Value) -> Result<(FoldJob, LstmParams), LstmError> {
        let bad = |key: &'static str, value: String, fix: &str| LstmError::Param {
            key,
            value,
            fix: fix.into(),
        };
        let mut p = params.clone();
        let o = p.as_object_mut().ok_or_else(|| {
            bad(
                "params",
                params.to_string(),
                "the job's parameters must be a table",
            )
        })?;
        let name = match o.remove("fold_name") {
            Some(serde_json::Value::String(s)) => s,
            other => {
                return Err(bad(
                    "fold_name",
                    format!("{other:?}"),
                    "the planner names every fold: all or PT1..PTn",
                ))
            }
        };
        let fold = match o.remove("fold") {
            Some(serde_json::Value::String(s)) if s == "all" => Fold::AllDyads,
            Some(serde_json::Value::String(s)) if s == "identity" => Fold::Identity,
            Some(v) => Fold::LeaveOut(
                serde_json::from_value(v.clone())
                    .map_err(|_| bad("fold", v.to_string(), "\"all\", \"identity\" or a dyad id"))?,
            ),
            None => {
                return Err(bad(
                    "fold",
                    "missing".into(),
                    "\"all\", \"identity\" or a dyad id",
                ))
            }
        };
        let params: LstmParams =
            serde_json::from_value(p).map_err(|e| LstmError::Data(format!("lstm parameters: {e}")))?;
        if params.identity != (fold == Fold::Identity) {
            return Err(bad(
                "identity",
                params.identity.to_string(),
                "the patient's identity is an input of fold \"identity\" only",
            ));
        }
        Ok((FoldJob { fold, name }, params))
    }
}

/// An lstm job: the fold it trains and its validated training parameters.
#[derive(Clone, Debug)]
pub struct LstmJob {
    pub fold: FoldJob,
    pub params: ValidLstmParams,
}

impl LstmJob {
    /// The job's parameters: the `[lstm]` table beside `fold` and `fold_name`.
    pub fn validate(params: serde_json::Value) -> Result<LstmJob, LstmError> {
        let (fold, p) = FoldJob::from_params(&params)?;
        Ok(LstmJob {
            fold,
            params: p.validate()?,
        })
    }
}

/// Trains the fold on the `windows` input (resuming from checkpoints in the scratch folder),
/// saves the model and its evaluation on the test windows.
pub fn lstm_stage(lstm: &LstmJob, io: &Folders, sink: &mut dyn Sink) -> Result<FoldEvaluation, LstmError> {
    let (params, job) = (&lstm.params, &lstm.fold);
    let set = dyad_windows::read_windows(io.input("windows")?)?;
    let split = dyad_windows::fold_split(&set, job.fold);
    let epochs = params.get().epochs;
    let label = |m: Metric| m.label("fold", &job.name);
    let started = std::time::Instant::now();
    let granted = sink.granted_threads();
    let epoch_metrics = |sink: &mut dyn Sink, e: &crate::EpochReport| {
        for (key, v) in [
            ("st_train_loss", e.train_loss),
            ("st_validation_loss", e.validation_loss),
            ("st_learning_rate", e.learning_rate),
        ] {
            sink.metric(label(Metric::new(key, v)).at_step(e.epoch as i64));
        }
    };
    let model = train(
        &set,
        &split.train,
        &split.validation,
        params,
        io.scratch.as_deref(),
        granted.as_ref(),
        &mut |progress| {
            if let Progress::Epoch(e) = progress {
                epoch_metrics(&mut *sink, e);
                sink.progress(e.epoch, epochs, "epochs");
            }
        },
    )?;
    let meta = &model.meta;
    // The epochs of an attempt that was killed, from the checkpoint: their rows may never have
    // reached the runner (killed between the job printing them and the runner reading them);
    // the store keeps the first of equal rows, so the ones it has are not doubled.
    for e in &meta.history[..meta.resumed_after] {
        epoch_metrics(&mut *sink, e);
    }
    // Over every epoch the fold trained, whichever attempt trained it, so a fold resumed after
    // its last epoch still reports it.
    if !meta.history.is_empty() {
        let seconds: f64 = meta.history.iter().map(|e| e.seconds).sum();
        let windows_per_s = (split.train.len() * meta.history.len()) as f64 / seconds.max(1e-9);
        sink.metric(label(Metric::new("st_train_windows_per_s", windows_per_s)));
    }
    sink.metric(label(Metric::new("st_epochs", meta.epochs_run as f64)));
    sink.metric(label(Metric::new("st_best_epoch", meta.best_epoch as f64)));
    sink.metric(label(Metric::new(
        "st_resumed_after_epoch",
        meta.resumed_after as f64,
    )));
    sink.metric(label(Metric::new("st_test_windows", split.test.len() as f64)));
    std::fs::create_dir_all(&io.output).map_err(|e| LstmError::Io {
        path: io.output.clone(),
        message: e.to_string(),
    })?;
    model.save(&io.output)?;
    if split.test.is_empty() {
        return Err(LstmError::Data(format!("fold {} has no test windows", job.name)));
    }
    let rmse = model.rmse(&set, &split.test);
    for m in feature_metrics("st_rmse", rmse.iter().copied()) {
        sink.metric(label(m));
    }
    let evaluation = FoldEvaluation {
        fold: job.name.clone(),
        rmse_raw: rmse,
        seconds: started.elapsed().as_secs_f64(),
        test_windows: split.test.len(),
        train_windows: split.train.len(),
        units: FEATURE_UNITS.map(String::from).to_vec(),
        validation_windows: split.validation.len(),
    };
    evaluation.write(&io.output)?;
    Ok(evaluation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fold_parameters_split_from_the_training_table() {
        let mut v = serde_json::to_value(LstmParams::default()).unwrap();
        v["fold"] = serde_json::json!(7);
        v["fold_name"] = serde_json::json!("PT2");
        let (job, params) = FoldJob::from_params(&v).unwrap();
        assert_eq!(
            job,
            FoldJob {
                fold: Fold::LeaveOut(7),
                name: "PT2".into()
            }
        );
        assert_eq!(params, LstmParams::default());
        v["fold"] = serde_json::json!("all");
        assert_eq!(FoldJob::from_params(&v).unwrap().0.fold, Fold::AllDyads);
        v["fold"] = serde_json::json!("PT3");
        let e = FoldJob::from_params(&v).unwrap_err().to_string();
        assert!(e.contains("`fold` = \"PT3\""), "{e}");
    }

    #[test]
    fn the_identity_is_an_input_of_the_identity_fold_and_no_other() {
        let mut v = serde_json::to_value(LstmParams::default()).unwrap();
        assert!(v.get("identity").is_none(), "absent when off: the keys stay");
        v["fold"] = serde_json::json!("identity");
        v["fold_name"] = serde_json::json!("identity");
        let e = FoldJob::from_params(&v).unwrap_err().to_string();
        assert!(
            e.contains("`identity` = false") && e.contains("fold \"identity\""),
            "{e}"
        );
        v["identity"] = serde_json::json!(true);
        let (job, params) = FoldJob::from_params(&v).unwrap();
        assert_eq!((job.fold, params.identity), (Fold::Identity, true));
        v["fold"] = serde_json::json!("all");
        let e = FoldJob::from_params(&v).unwrap_err().to_string();
        assert!(e.contains("`identity` = true"), "{e}");
    }

    #[test]
    fn an_evaluation_writes_its_keys_sorted_like_the_json_object_it_replaced() {
        let e = FoldEvaluation {
            fold: "all".into(),
            rmse_raw: vec![0.5; 8],
            seconds: 1.5,
            test_windows: 3,
            train_windows: 10,
            units: FEATURE_UNITS.map(String::from).to_vec(),
            validation_windows: 2,
        };
        let old = serde_json::json!({
            "fold": "all",
            "rmse_raw": vec![0.5; 8],
            "units": FEATURE_UNITS,
            "test_windows": 3,
            "train_windows": 10,
            "validation_windows": 2,
            "seconds": 1.5,
        });
        assert_eq!(
            serde_json::to_vec_pretty(&e).unwrap(),
            serde_json::to_vec_pretty(&old).unwrap()
        );
        let dir = tempfile::tempdir().unwrap();
        e.write(dir.path()).unwrap();
        assert_eq!(FoldEvaluation::read(dir.path()).unwrap(), e);
    }

    #[test]
    fn feature_metrics_are_in_degrees_with_joint_and_quantity() {
        let m = feature_metrics("st_rmse", [std::f64::consts::PI; 8]);
        assert_eq!(m.len(), 8);
        assert!((m[5].value - 180.0).abs() < 1e-12);
        assert_eq!(
            (m[5].labels["joint"].as_str(), m[5].labels["quantity"].as_str()),
            ("2", "velocity")
        );
        assert_eq!(m[5].labels["unit"], "deg/s");
    }
}
