//! The package stage itself: every file of the bundle written, then the bundle opened the way
//! the robot node opens it (every module and the kernel against golden.json) before the stage
//! succeeds.

use crate::{PackageError, RobotSide};
use dyad_bundle::{text, FormatVersion, Golden, GoldenEntry, Horizon, Manifest, Metrics, Native, RowModules};
use dyad_bundle::{Heads, PatientCalibration, Training, Units, Windows, FEATURES, WINDOW};
use dyad_formats::ros2::JOINT_NAMES;
use dyad_lstm::{FoldEvaluation, TrainedLstm};
use dyad_params::{package::PackageParams, Valid};
use dyad_stage::{Folders, Metric, Sink};
use dyad_windows::{Fold, WindowParams, WindowSet};
use std::collections::BTreeMap;
use std::path::Path;

/// The version of the libtorch this crate links, read from its header at build time.
pub const LIBTORCH_VERSION: &str = env!("DYAD_LIBTORCH_VERSION");

const MODULE: &str = "model.pt";
const GOLDEN: &str = "golden.json";
const NATIVE_WEIGHTS: &str = "lstm.safetensors";
/// Golden windows: enough to pin the module's numbers, few enough to check at every start.
const GOLDEN_WINDOWS: usize = 4;

fn sha256_file(path: &Path) -> Result<String, PackageError> {
    dyad_files::sha256_file(path)
        .map(|(hex, _bytes)| hex)
        .map_err(|e| PackageError::io(path, e))
}

/// Inputs `model` (the fold's lstm output), `windows`, and `evaluate` (its table goes into
/// the manifest when there is one).
pub fn package_stage(
    params: &Valid<PackageParams>,
    io: &Folders,
    robot: &dyn RobotSide,
    sink: &mut dyn Sink,
) -> Result<Manifest, PackageError> {
    let model_dir = io.input("model")?;
    let set = dyad_windows::read_windows(io.input("windows")?)?;
    let model = match &params.get().patient {
        Some(patient) => own_model(&TrainedLstm::load(model_dir)?, &set, patient)?,
        None => TrainedLstm::load(model_dir)?,
    };
    let out = &io.output;
    std::fs::create_dir_all(out).map_err(|e| PackageError::io(out, e))?;
    let module_path = out.join(MODULE);
    model.trace(&module_path)?;
    let module_sha256 = sha256_file(&module_path)?;
    golden(&model, &set, &params.get().fold, &module_sha256)?.write(&out.join(GOLDEN))?;
    let row_modules = row_modules(&model, &set.params, out)?;
    let native = native_weights(&model, out, robot)?;
    let mut manifest = manifest(params, io, &model, &set, module_sha256, row_modules, native)?;
    manifest.write(&out.join(dyad_bundle::MANIFEST_FILE))?;
    if let Some(dir) = io.optional("calibrate") {
        for calibration in calibrations(params, dir)? {
            let entry = dyad_bundle::add_calibration(
                out,
                &calibration,
                Some(&mut |heads, input| heads_output(&model, heads, input)),
            )?;
            manifest.calibrations.insert(calibration.patient.clone(), entry);
        }
        sink.metric(Metric::new(
            "package_calibrations",
            manifest.calibrations.len() as f64,
        ));
    }
    let opened = robot.open(out).map_err(|message| PackageError::Refused {
        dir: out.clone(),
        message,
    })?;
    sink.metric(Metric::new(
        "package_golden_max_abs_diff",
        opened.module_max_abs_diff as f64,
    ));
    if let Some((diff, _)) = opened.native {
        sink.metric(Metric::new("package_native_max_abs_diff", diff as f64));
    }
    let bytes = std::fs::metadata(&module_path)
        .map_err(|e| PackageError::io(&module_path, e))?
        .len();
    sink.metric(Metric::new("package_bytes", bytes as f64));
    Ok(manifest)
}

/// Fold identity for one known patient, PTk (the k-th dyad of the windows): its biases folded
/// into the weights, a model like any other.
fn own_model(model: &TrainedLstm, set: &WindowSet, patient: &str) -> Result<TrainedLstm, PackageError> {
    let mut dyads = set.window_dyad.clone();
    dyads.sort_unstable();
    dyads.dedup();
    let known: Vec<String> = model
        .meta
        .patients
        .iter()
        .map(|d| Fold::LeaveOut(*d).name(&dyads))
        .collect();
    match Fold::from_name(patient, &dyads) {
        Some(Fold::LeaveOut(dyad)) if model.meta.patients.contains(&dyad) => Ok(model.for_patient(dyad)),
        _ => Err(PackageError::UnknownPatient {
            patient: patient.into(),
            known: if known.is_empty() {
                "no patient (it was trained without identity)".into()
            } else {
                known.join(", ")
            },
        }),
    }
}

/// The calibrations the bundle carries, from the calibrate stage's output: for the all-dyads
/// model one per known patient, for a leave-one-out fold the held-out patient's at
/// `package.calibration_seconds`; all of `package.calibration_method`.
fn calibrations(params: &Valid<PackageParams>, dir: &Path) -> Result<Vec<PatientCalibration>, PackageError> {
    let p = params.get();
    let all = dyad_calibrate::Calibrations::read(dir)?;
    let picked: Vec<PatientCalibration> = all
        .entries
        .into_iter()
        .filter(|e| e.fold == p.fold && e.correction.method == p.calibration_method)
        .filter(|e| e.seconds.is_none() || e.seconds == Some(p.calibration_seconds))
        .filter(|e| p.patient.as_ref().is_none_or(|own| *own == e.patient))
        .map(|e| {
            let source = match e.seconds {
                Some(s) => format!(
                    "the held-out patient's first {s} s ({} windows) with the therapist, fold {}",
                    e.windows, e.fold
                ),
                None => format!(
                    "the patient's {} training windows of the all-dyads model (fold {})",
                    e.windows, e.fold
                ),
            };
            PatientCalibration::new(&e.patient, (e.correction, e.heads), source, e.seconds, e.windows)
        })
        .collect();
    if picked.is_empty() {
        return Err(PackageError::NoCalibration {
            fold: p.fold.clone(),
            method: p.calibration_method.name().into(),
            seconds: p.calibration_seconds,
        });
    }
    Ok(picked)
}

/// A heads calibration's golden vectors: the trained model's hidden states on the golden input
/// through the patient's heads, the formula the calibrate stage scored (the node checks them
/// with its kernel on the patched weights).
fn heads_output(model: &TrainedLstm, heads: &Heads, input: &Windows) -> Result<Vec<f32>, String> {
    let v = input.values();
    let x = tch::Tensor::from_slice(v).view([
        (v.len() / (WINDOW * FEATURES)) as i64,
        WINDOW as i64,
        FEATURES as i64,
    ]);
    let h: Vec<f32> =
        Vec::try_from(model.hidden_raw(&x).flatten(0, -1)).map_err(|e: tch::TchError| e.to_string())?;
    let mut out = Vec::with_capacity(v.len());
    for h in h.chunks_exact(FEATURES * dyad_lstm::HIDDEN as usize) {
        let mut row = [0f64; FEATURES];
        heads.predict(h, &mut row);
        out.extend(row.map(|y| y as f32));
    }
    Ok(out)
}

/// Golden vectors: four held-out windows (the all-dyads test split) through our own
/// prediction; any real windows serve, they pin the module's numbers.
fn golden(
    model: &TrainedLstm,
    set: &WindowSet,
    fold: &str,
    module_sha256: &str,
) -> Result<Golden, PackageError> {
    let split = dyad_windows::fold_split(set, Fold::AllDyads);
    let step = (split.test.len() / GOLDEN_WINDOWS).max(1);
    let picks: Vec<usize> = split
        .test
        .iter()
        .step_by(step)
        .take(GOLDEN_WINDOWS)
        .copied()
        .collect();
    if picks.is_empty() {
        return Err(PackageError::NoWindows { fold: fold.into() });
    }
    let (x, _) = dyad_lstm::raw_batch(set, &picks);
    let y = model.predict_raw(&x);
    let entry = GoldenEntry {
        sha256: Some(module_sha256.into()),
        output: Windows::new(Vec::try_from(y.flatten(0, -1))?)?,
    };
    Ok(Golden {
        note: Some(text::GOLDEN_NOTE.into()),
        input: Windows::new(Vec::try_from(x.flatten(0, -1))?)?,
        models: BTreeMap::from([(MODULE.to_string(), entry)]),
    })
}

/// One row module per horizon the bundle offers (`rows/row_RR.pt`); output row -> file.
fn row_modules(model: &TrainedLstm, w: &WindowParams, out: &Path) -> Result<RowModules, PackageError> {
    let dir = out.join("rows");
    std::fs::create_dir_all(&dir).map_err(|e| PackageError::io(&dir, e))?;
    let newest = -w.target_offset;
    let mut files = BTreeMap::new();
    for row in (newest..=newest + w.lookahead()).filter(|r| (0..w.window as i64).contains(r)) {
        let rel = format!("rows/row_{row:02}.pt");
        model.trace_row(&out.join(&rel), row as usize)?;
        files.insert(row as usize, rel);
    }
    Ok(RowModules {
        files,
        signature: text::ROW_MODULE_SIGNATURE.into(),
        r#use: text::ROW_MODULES_USE.into(),
    })
}

/// The weights for the node's native kernel (`lstm.safetensors`).
fn native_weights(model: &TrainedLstm, out: &Path, robot: &dyn RobotSide) -> Result<Native, PackageError> {
    let path = out.join(NATIVE_WEIGHTS);
    robot
        .write_weights(&model.native_weights()?, &path)
        .map_err(|message| PackageError::Io {
            path: path.clone(),
            message,
        })?;
    Ok(Native {
        weights: NATIVE_WEIGHTS.into(),
        weights_sha256: sha256_file(&path)?,
        layout: text::NATIVE_LAYOUT.into(),
        r#use: text::native_use(dyad_tolerance::LSTM_OUTPUT),
    })
}

fn manifest(
    params: &Valid<PackageParams>,
    io: &Folders,
    model: &TrainedLstm,
    set: &WindowSet,
    module_sha256: String,
    row_modules: RowModules,
    native: Native,
) -> Result<Manifest, PackageError> {
    let model_dir = io.input("model")?;
    let test = FoldEvaluation::read(model_dir)?;
    // The table is informative: a run whose evaluate stage wrote none still packages.
    let table = io
        .optional("evaluate")
        .and_then(|dir| std::fs::read(dir.join("table.json")).ok())
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let w = &set.params;
    let units = || text::UNITS.map(String::from).to_vec();
    Ok(Manifest {
        format: FormatVersion::CURRENT,
        module: MODULE.into(),
        module_sha256,
        signature: text::MODULE_SIGNATURE.into(),
        inputs: set.inputs.clone(),
        outputs: set.targets.clone(),
        units: Units {
            inputs: units(),
            outputs: units(),
        },
        normalisation: text::NORMALISATION.into(),
        rate_hz: set.rate_hz,
        window: w.window,
        target_offsets: [w.target_offset, w.target_offset + w.window as i64 - 1],
        horizon: Horizon {
            output_index_of_newest_input: -w.target_offset,
            choices_samples: (0..=w.lookahead()).collect(),
            rule: text::HORIZON_RULE.into(),
        },
        mirroring: text::MIRRORING.into(),
        joints: JOINT_NAMES.map(String::from).to_vec(),
        libtorch: LIBTORCH_VERSION.into(),
        fold: params.get().fold.clone(),
        patient: params.get().patient.clone(),
        training: Training {
            params: serde_json::to_value(&model.meta.params).map_err(|e| PackageError::io(model_dir, e))?,
            epochs_run: model.meta.epochs_run,
            best_epoch: model.meta.best_epoch,
            windows_series_sha256: set.series_sha256.clone(),
            train_windows: model.meta.train_windows,
        },
        metrics: Metrics {
            test: serde_json::to_value(&test).map_err(|e| PackageError::io(model_dir, e))?,
            table,
        },
        golden: GOLDEN.into(),
        row_modules: Some(row_modules),
        native: Some(native),
        calibrations: Default::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_libtorch_version_comes_from_the_linked_library() {
        // torch-sys reports the libtorch it links; its header gives major.minor.patch.
        let parts: Vec<&str> = LIBTORCH_VERSION.split('.').collect();
        assert_eq!(parts.len(), 3, "{LIBTORCH_VERSION}");
        assert!(
            parts.iter().all(|p| p.parse::<u32>().is_ok()),
            "{LIBTORCH_VERSION}"
        );
        assert_eq!(parts[0], "2", "tch 0.26 links libtorch 2.x: {LIBTORCH_VERSION}");
    }
}
