//! The Synthetic Therapist stages: windows, one lstm job per fold, evaluate (the rMSE table),
//! package (the TorchScript bundle for the robot).

use super::{by_row, emit, input, progress};
use anyhow::{bail, Context};
use dyad_runner::{JobSpec, Metric};
use dyad_windows::{Fold, WindowParams};

const QUANTITIES: [(&str, &str); 2] = [("position", "deg"), ("velocity", "deg/s")];

/// Per-feature rMSE (rad, rad/s in feature order) as metrics in deg and deg/s, labelled with
/// joint, quantity and unit; callers add the fold (and the baseline).
fn feature_metrics(key: &str, rmse_raw: impl IntoIterator<Item = f64>) -> Vec<Metric> {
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

/// A metric as a row of the table builder: (key, value, labels JSON).
fn table_row(m: &Metric) -> anyhow::Result<(String, f64, String)> {
    Ok((m.key.clone(), m.value, serde_json::to_string(&m.labels)?))
}
pub const EVALUATION_FILE: &str = "evaluation.json";

pub fn windows(spec: &JobSpec) -> anyhow::Result<()> {
    let params: WindowParams = serde_json::from_value(spec.params.clone()).context("windows parameters")?;
    let set = dyad_windows::build_windows(input(spec, "synced")?, &spec.output, &params)?;
    if set.is_empty() {
        bail!(
            "no window fits in any episode: episodes are shorter than {} samples",
            params.window as i64 + params.lookahead()
        );
    }
    let mut per_dyad = std::collections::BTreeMap::new();
    for d in &set.window_dyad {
        *per_dyad.entry(*d).or_insert(0usize) += 1;
    }
    for (d, n) in per_dyad {
        emit(Metric::new("windows", n as f64).label("dyad", d));
    }
    emit(Metric::new("segments", set.segments.len() as f64));
    Ok(())
}

/// Trains one fold, evaluates it on its test windows, saves the model and `evaluation.json`.
pub fn lstm(spec: &JobSpec) -> anyhow::Result<()> {
    let fold_name: String = super::param(spec, "fold_name")?;
    let fold = match spec.params.get("fold") {
        Some(serde_json::Value::String(s)) if s == "all" => Fold::AllDyads,
        Some(v) => Fold::LeaveOut(serde_json::from_value(v.clone()).context("lstm fold")?),
        None => bail!("job {}: missing parameter `fold`", spec.name),
    };
    let mut p = spec.params.clone();
    if let Some(o) = p.as_object_mut() {
        o.remove("fold");
        o.remove("fold_name");
    }
    let params: dyad_lstm::LstmParams = serde_json::from_value(p).context("lstm parameters")?;
    let params = params.validate()?;
    let set = dyad_windows::read_windows(input(spec, "windows")?)?;
    let split = dyad_windows::fold_split(&set, fold);
    let epochs = params.get().epochs;
    let label = |m: Metric| m.label("fold", &fold_name);
    let started = std::time::Instant::now();
    let model = dyad_lstm::train(
        &set,
        &split.train,
        &split.validation,
        &params,
        spec.scratch.as_deref(),
        &mut |e| {
            for (key, v) in [
                ("st_train_loss", e.train_loss),
                ("st_validation_loss", e.validation_loss),
                ("st_learning_rate", e.learning_rate),
            ] {
                let mut m = label(Metric::new(key, v));
                m.step = Some(e.epoch as i64);
                emit(m);
            }
            progress(e.epoch, epochs, "epochs");
        },
    )?;
    let trained_epochs = model.meta.epochs_run - model.meta.resumed_after;
    if trained_epochs > 0 {
        let windows_per_s = (split.train.len() * trained_epochs) as f64
            / model.meta.history[model.meta.resumed_after..]
                .iter()
                .map(|e| e.seconds)
                .sum::<f64>()
                .max(1e-9);
        emit(label(Metric::new("st_train_windows_per_s", windows_per_s)));
    }
    emit(label(Metric::new("st_epochs", model.meta.epochs_run as f64)));
    emit(label(Metric::new("st_best_epoch", model.meta.best_epoch as f64)));
    emit(label(Metric::new(
        "st_resumed_after_epoch",
        model.meta.resumed_after as f64,
    )));
    emit(label(Metric::new("st_test_windows", split.test.len() as f64)));
    std::fs::create_dir_all(&spec.output).with_context(|| format!("creating {}", spec.output.display()))?;
    model.save(&spec.output)?;
    if split.test.is_empty() {
        bail!("fold {fold_name} has no test windows");
    }
    let rmse = model.rmse(&set, &split.test);
    for m in feature_metrics("st_rmse", rmse.iter().copied()) {
        emit(label(m));
    }
    let evaluation = serde_json::json!({
        "fold": fold_name,
        "rmse_raw": rmse,
        "units": ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"],
        "test_windows": split.test.len(),
        "train_windows": split.train.len(),
        "validation_windows": split.validation.len(),
        "seconds": started.elapsed().as_secs_f64(),
    });
    let path = spec.output.join(EVALUATION_FILE);
    std::fs::write(&path, serde_json::to_vec_pretty(&evaluation)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The Table-I-shaped table from every fold's evaluation and the simulator's noise floor.
pub fn evaluate(spec: &JobSpec) -> anyhow::Result<()> {
    let mut rows: Vec<(String, f64, String)> = Vec::new();
    for (name, dir) in spec.inputs.iter().filter(|(n, _)| n.starts_with("fold_")) {
        let path = dir.join(EVALUATION_FILE);
        let e: serde_json::Value = serde_json::from_slice(
            &std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?,
        )
        .with_context(|| format!("parsing {}", path.display()))?;
        let fold = name.trim_start_matches("fold_");
        let rmse_raw = e["rmse_raw"].as_array().into_iter().flatten();
        for m in feature_metrics("st_rmse", rmse_raw.map(|r| r.as_f64().unwrap_or(f64::NAN))) {
            rows.push(table_row(&m.label("fold", fold))?);
        }
    }
    if let Some(dir) = spec.inputs.get("windows") {
        let set = dyad_windows::read_windows(dir)?;
        let dyads: Vec<u32> = super::param(spec, "dyads")?;
        let folds: Vec<(String, Fold)> = spec
            .inputs
            .keys()
            .filter_map(|n| n.strip_prefix("fold_"))
            .map(|name| Ok((name.to_string(), fold_of(name, &dyads)?)))
            .collect::<anyhow::Result<_>>()?;
        for (baseline, fold, rmse) in baselines(&set, &folds) {
            for m in feature_metrics("st_baseline_rmse", rmse) {
                let m = m.label("baseline", baseline).label("fold", &fold);
                rows.push(table_row(&m)?);
                emit(m);
            }
        }
        let bands = by_row::bands(set.params.window, set.params.target_offset);
        let mut profiles = Vec::new();
        for (name, fold) in &folds {
            let dir = input(spec, &format!("fold_{name}"))?;
            let model = dyad_lstm::TrainedLstm::load(dir).with_context(|| format!("fold {name}"))?;
            let by_row = model.rmse_by_row(&set, &dyad_windows::fold_split(&set, *fold).test);
            for m in by_row::metrics(name, &by_row, &bands) {
                rows.push(table_row(&m)?);
                emit(m);
            }
            profiles.push((name.clone(), by_row));
        }
        std::fs::create_dir_all(&spec.output)?;
        let path = spec.output.join(by_row::CSV_FILE);
        std::fs::write(&path, by_row::csv(&profiles, set.params.target_offset))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(truth) = spec.inputs.get("truth") {
        let path = truth.join("truth.json");
        let t: serde_json::Value = serde_json::from_slice(
            &std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?,
        )?;
        for (key, unit) in [("position_rad", "rad"), ("velocity_rad_s", "rad/s")] {
            for (j, v) in t["noise_floor"][key].as_array().into_iter().flatten().enumerate() {
                let labels = serde_json::json!({"joint": (j + 1).to_string(), "unit": unit});
                rows.push((
                    "noise_floor".into(),
                    v.as_f64().unwrap_or(f64::NAN),
                    labels.to_string(),
                ));
            }
        }
    }
    let table = dyad_runner::st_table(rows.iter().map(|(k, v, l)| (k.as_str(), *v, l.as_str())))
        .context("no fold evaluation among the inputs")?;
    std::fs::create_dir_all(&spec.output)?;
    for (file, text) in [
        ("table.md", table.markdown()),
        ("table.csv", table.csv()),
        ("table.json", table.json()),
    ] {
        std::fs::write(spec.output.join(file), text).with_context(|| format!("writing {file}"))?;
    }
    if let Some((m, s)) = table.loo_position {
        emit(Metric::new("st_loo_position_rmse_mean", m).label("unit", "deg"));
        emit(Metric::new("st_loo_position_rmse_std", s).label("unit", "deg"));
    }
    if let Some((m, s)) = table.loo_velocity {
        emit(Metric::new("st_loo_velocity_rmse_mean", m).label("unit", "deg/s"));
        emit(Metric::new("st_loo_velocity_rmse_std", s).label("unit", "deg/s"));
    }
    Ok(())
}

/// The fold a fold name stands for: `all`, or PTk, the k-th dyad of the experiment.
fn fold_of(name: &str, dyads: &[u32]) -> anyhow::Result<Fold> {
    Fold::from_name(name, dyads).with_context(|| {
        format!(
            "fold `{name}`: not `all` or PT1..PT{} of this experiment",
            dyads.len()
        )
    })
}

/// Both baselines on every fold's test windows (the per-phase mean fitted on the fold's own
/// training windows), raw units.
fn baselines(
    set: &dyad_windows::WindowSet,
    folds: &[(String, Fold)],
) -> Vec<(&'static str, String, [f64; 8])> {
    let bins = dyad_windows::phase_bins(set);
    let mut out = Vec::new();
    for (name, fold) in folds {
        let split = dyad_windows::fold_split(set, *fold);
        out.push((
            "mirrored_copy",
            name.clone(),
            dyad_windows::mirrored_copy_rmse(set, &split.test),
        ));
        let phase = dyad_windows::PhaseMean::fit(set, &bins, &split.train);
        out.push(("phase_mean", name.clone(), phase.rmse(set, &bins, &split.test)));
    }
    out
}

fn nested(values: &[f32], batch: usize) -> serde_json::Value {
    serde_json::Value::Array(
        values
            .chunks(50 * 8)
            .take(batch)
            .map(|w| serde_json::Value::Array(w.chunks(8).map(|r| serde_json::json!(r)).collect()))
            .collect(),
    )
}

/// One row module per horizon the bundle offers (`rows/row_RR.pt`), each checked against its
/// row of model.pt's golden outputs; returns output row -> file.
fn row_modules(
    model: &dyad_lstm::TrainedLstm,
    w: &dyad_windows::WindowParams,
    out: &std::path::Path,
    golden_path: &std::path::Path,
) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    let golden = dyad_torchscript::GoldenFile::read(golden_path)?;
    std::fs::create_dir_all(out.join("rows"))?;
    let newest = -w.target_offset;
    let mut files = serde_json::Map::new();
    for row in (newest..=newest + w.lookahead()).filter(|r| (0..w.window as i64).contains(r)) {
        let rel = format!("rows/row_{row:02}.pt");
        let path = out.join(&rel);
        model.trace_row(&path, row as usize)?;
        let v = golden.verify_row(
            &dyad_torchscript::Model::load(&path)?,
            "model.pt",
            row as usize,
            dyad_tolerance::LSTM_OUTPUT,
        )?;
        if !v.passed() {
            bail!(
                "row module {rel} does not reproduce row {row} of model.pt: max |diff| {}",
                v.max_abs_diff
            );
        }
        files.insert(row.to_string(), serde_json::json!(rel));
    }
    Ok(files)
}

/// The weights for the node's native kernel (`lstm.safetensors`), checked like a row module:
/// the kernel on these weights must reproduce model.pt's golden outputs, every row.
fn native_weights(
    model: &dyad_lstm::TrainedLstm,
    out: &std::path::Path,
    golden_path: &std::path::Path,
) -> anyhow::Result<serde_json::Value> {
    let weights = model.native_weights()?;
    let path = out.join(NATIVE_WEIGHTS);
    dyad_torchscript::write_weights(&weights, &path)?;
    // What the node will read back, not what is in memory.
    let mut kernel = dyad_kernel::NativeLstm::new(&dyad_torchscript::read_weights(&path)?)?;
    let v = dyad_torchscript::GoldenFile::read(golden_path)?.verify_native(
        &mut kernel,
        "model.pt",
        &path,
        dyad_tolerance::LSTM_OUTPUT,
    )?;
    if !v.passed() {
        bail!(
            "the native kernel ({}) on {NATIVE_WEIGHTS} does not reproduce model.pt: max |diff| {}",
            kernel.isa().name(),
            v.max_abs_diff
        );
    }
    emit(Metric::new("package_native_max_abs_diff", v.max_abs_diff as f64));
    Ok(serde_json::json!({
        "weights": NATIVE_WEIGHTS,
        "weights_sha256": v.sha256,
        "layout": "safetensors, float32: w_ih (8, 200, 8), w_hh (8, 200, 50), b_ih and b_hh (8, 200), head_w (8, 50), head_b (8): PyTorch's nn.LSTM / nn.Linear parameters of the eight models stacked, gates in the order input, forget, cell, output; input_mean, input_std (8) and output_mean, output_std (8): y = head(LSTM((x - input_mean) / input_std)) * output_std + output_mean",
        "use": format!("the same numbers as model.pt (its golden outputs reproduce to {:e}); the node runs them with its own kernel instead of the TorchScript interpreter", dyad_tolerance::LSTM_OUTPUT),
    }))
}

const NATIVE_WEIGHTS: &str = "lstm.safetensors";

/// The robot bundle: one TorchScript module in raw units, its row modules, its manifest and
/// golden vectors, checked by running the saved modules before the job succeeds.
pub fn package(spec: &JobSpec) -> anyhow::Result<()> {
    let fold: String = super::param(spec, "fold")?;
    let model_dir = input(spec, "model")?;
    let model = dyad_lstm::TrainedLstm::load(model_dir)?;
    let set = dyad_windows::read_windows(input(spec, "windows")?)?;
    std::fs::create_dir_all(&spec.output)?;
    let module_path = spec.output.join("model.pt");
    model.trace(&module_path)?;
    // Golden vectors: four held-out windows (the all-dyads test split), run through our own
    // prediction; any real windows serve, they pin the module's numbers.
    let split = dyad_windows::fold_split(&set, Fold::AllDyads);
    let picks: Vec<usize> = split
        .test
        .iter()
        .step_by((split.test.len() / 4).max(1))
        .take(4)
        .copied()
        .collect();
    let (x, _) = dyad_lstm::raw_batch(&set, &picks);
    let y = model.predict_raw(&x);
    let xv: Vec<f32> = Vec::try_from(x.flatten(0, -1))?;
    let yv: Vec<f32> = Vec::try_from(y.flatten(0, -1))?;
    let sha = dyad_torchscript::sha256_file(&module_path)?;
    let golden = serde_json::json!({
        "note": "Outputs of model.pt on the input below (raw units, float32, CPU), written by dyad package.",
        "input": nested(&xv, picks.len()),
        "models": {"model.pt": {"sha256": sha, "output": nested(&yv, picks.len())}},
    });
    let golden_path = spec.output.join("golden.json");
    std::fs::write(&golden_path, serde_json::to_vec_pretty(&golden)?)?;
    let verified = dyad_torchscript::GoldenFile::read(&golden_path)?.verify(
        &dyad_torchscript::Model::load(&module_path)?,
        dyad_tolerance::LSTM_OUTPUT,
    )?;
    if !verified.passed() {
        bail!(
            "the traced module does not reproduce the model: max |diff| {}",
            verified.max_abs_diff
        );
    }
    emit(Metric::new(
        "package_golden_max_abs_diff",
        verified.max_abs_diff as f64,
    ));
    let row_files = row_modules(&model, &set.params, &spec.output, &golden_path)?;
    let native = native_weights(&model, &spec.output, &golden_path)?;
    let evaluation: serde_json::Value =
        serde_json::from_slice(&std::fs::read(model_dir.join(EVALUATION_FILE))?)?;
    let table: serde_json::Value = std::fs::read(input(spec, "evaluate")?.join("table.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_default();
    let w = &set.params;
    let manifest = serde_json::json!({
        "format": "dyad synthetic-therapist bundle 1",
        "module": "model.pt",
        "module_sha256": sha,
        "signature": "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 50, 8] float32",
        "inputs": set.inputs,
        "outputs": set.targets,
        "units": {"inputs": ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"], "outputs": ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"]},
        "normalisation": "inside the module (training-split statistics)",
        "rate_hz": set.rate_hz,
        "window": w.window,
        "target_offsets": [w.target_offset, w.target_offset + w.window as i64 - 1],
        "horizon": {
            "output_index_of_newest_input": -w.target_offset,
            "choices_samples": (0..=w.lookahead()).collect::<Vec<_>>(),
            "rule": "the prediction k samples (k * 1000 / rate_hz ms) ahead is output row (newest-input index + k)",
        },
        "mirroring": "outputs are the therapist's joints in their own numbering: therapist joint 1 pairs with patient joint 3, 2 with 4, 3 with 1, 4 with 2",
        "joints": ["left_hip", "left_knee", "right_hip", "right_knee"],
        "libtorch": "2.13.0 (tch 0.26)",
        "fold": fold,
        "training": {
            "params": model.meta.params,
            "epochs_run": model.meta.epochs_run,
            "best_epoch": model.meta.best_epoch,
            "windows_series_sha256": set.series_sha256,
            "train_windows": model.meta.train_windows,
        },
        "metrics": {"test": evaluation, "table": table},
        "golden": "golden.json",
        "row_modules": {
            "files": row_files,
            "signature": "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 8] float32: output row r of model.pt, computing steps 0..=r only",
            "use": "a node that publishes one horizon k runs the module of row (newest-input index + k): the LSTM is causal, so it skips the later steps",
        },
        "native": native,
    });
    std::fs::write(
        spec.output.join("manifest.json"),
        serde_json::to_vec_pretty(&manifest)?,
    )?;
    emit(Metric::new(
        "package_bytes",
        std::fs::metadata(&module_path)?.len() as f64,
    ));
    Ok(())
}
