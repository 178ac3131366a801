//! Opening a model for the robot: a bundle folder written by `dyad` (`manifest.json`,
//! `model.pt`, `golden.json`) or a bare TorchScript file with the authors' layout. Either way
//! the module must reproduce its golden vectors before the node starts.

use crate::error::NodeError;
use crate::params::Kernel;
use dyad_bundle::{feature_names, BundleError, Heads, Manifest, MANIFEST_FILE};
use dyad_formats::ros2::JOINT_NAMES;
use dyad_kernel::{LstmWeights, NativeLstm};
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{GoldenFile, Model, WINDOW};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The largest horizon the node offers (75 ms at 333 Hz).
pub const MAX_FUTURE_DISTANCE: usize = 25;

/// What the node needs to know about a module's inputs and outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Joint names in feature order, for the patient's input and the therapist's output (each
    /// in its own exoskeleton's numbering).
    pub joints: [String; 4],
    pub rate_hz: f64,
    /// Output row predicting the newest input sample's time (horizon 0).
    pub newest_output_row: usize,
    /// Largest horizon (samples ahead) the output covers, at most [`MAX_FUTURE_DISTANCE`].
    pub max_future_distance: usize,
}

impl Layout {
    /// The authors' layout: CORC joint order, 333 Hz, output rows `t + target_offset ..`.
    pub fn authors(target_offset: i64) -> Result<Layout, NodeError> {
        let newest = -target_offset;
        let lookahead = target_offset + WINDOW as i64 - 1;
        if !(0..WINDOW as i64).contains(&newest) {
            return Err(NodeError::param(
                "target_offset",
                target_offset,
                "use -49..=0: -24 for stacked_future_model.pt (rows t-24..t+25), -48 for stacked_model.pt (rows t-48..t+1)",
            ));
        }
        Ok(Layout {
            joints: JOINT_NAMES.map(String::from),
            rate_hz: 333.0,
            newest_output_row: newest as usize,
            max_future_distance: (lookahead as usize).min(MAX_FUTURE_DISTANCE),
        })
    }

    /// Output row of the prediction `future_distance` samples after the newest input.
    pub fn row(&self, future_distance: usize) -> usize {
        self.newest_output_row + future_distance.min(self.max_future_distance)
    }
}

/// Where the model comes from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A bundle folder with `manifest.json`.
    Bundle(PathBuf),
    /// A bare TorchScript file; golden vectors from `golden` or `golden.json` beside it.
    Model {
        path: PathBuf,
        golden: Option<PathBuf>,
        target_offset: i64,
    },
}

/// The native kernel on the model's weights, after it reproduced the window module's golden
/// outputs (every row) to [`LSTM_OUTPUT`], the bound between two f32 implementations. With a
/// patient whose calibration refits the heads, `kernel` runs that patient's heads.
pub struct Native {
    pub kernel: NativeLstm,
    /// The weights file, or the authors' TorchScript file the weights were read from.
    pub source: PathBuf,
    pub max_abs_diff: f32,
    /// The model's own weights, as the file holds them.
    pub weights: LstmWeights,
    /// The patient whose heads `kernel` runs, when not the model's own.
    pub heads_of: Option<String>,
}

impl Native {
    /// A kernel of its own on the model's weights, with `heads` in place of the model's.
    pub fn kernel_with(&self, heads: Option<&Heads>) -> Result<NativeLstm, NodeError> {
        let bad = |message: String| NodeError::Bundle {
            path: self.source.clone(),
            message,
        };
        let mut w = self.weights.clone();
        if let Some(heads) = heads {
            w.set_raw_heads(&heads.weights)
                .map_err(|e| bad(format!("a patient's heads: {e}")))?;
        }
        NativeLstm::with_isa(&w, self.kernel.isa()).map_err(|e| bad(e.to_string()))
    }
}

pub struct Bundle {
    pub model: Model,
    /// `None` when the bundle carries no weights for it (bundles from before package stage 4)
    /// and the model is not in the authors' layout.
    pub native: Option<Native>,
    /// Row modules by output row (`rows/row_RR.pt`, one per horizon), each checked against
    /// its row of the window module's golden outputs; empty for the authors' bare models.
    pub rows: BTreeMap<usize, Model>,
    pub layout: Layout,
    pub model_path: PathBuf,
    pub golden_path: PathBuf,
    pub manifest_path: Option<PathBuf>,
    pub sha256: String,
    pub golden_max_abs_diff: f32,
    /// The calibrations the bundle holds, by patient id: file (absolute) and sha256.
    pub calibrations: BTreeMap<String, (PathBuf, String)>,
    /// The patient chosen with [`Bundle::select_patient`].
    pub patient: Option<Patient>,
    /// A bundle of fold identity: the one patient whose identity its weights hold.
    pub own_patient: Option<String>,
}

/// One patient's calibration, checked: its file's sha256 is the manifest's, and the window
/// module's outputs on the golden input, corrected, reproduce its golden vectors.
#[derive(Clone, Debug)]
pub struct Patient {
    pub id: String,
    /// The identity for a calibration of method `heads`.
    pub correction: dyad_bundle::Correction,
    /// Method `heads`: the heads the native kernel runs for this patient.
    pub heads: Option<Heads>,
    pub path: PathBuf,
    pub max_abs_diff: f32,
}

impl Bundle {
    pub fn open(source: &Source) -> Result<Bundle, NodeError> {
        let (mut calibrations, mut own_patient) = (BTreeMap::new(), None);
        let (model_path, golden_path, manifest_path, layout, row_files, weights) = match source {
            Source::Bundle(dir) => {
                let manifest_path = dir.join(MANIFEST_FILE);
                let m = read_manifest(&manifest_path)?;
                let rows = m.rows.iter().map(|(r, f)| (*r, dir.join(f))).collect();
                calibrations = m
                    .calibrations
                    .into_iter()
                    .map(|(id, c)| (id, (dir.join(c.file), c.sha256)))
                    .collect();
                own_patient = m.own_patient;
                (
                    dir.join(&m.module),
                    dir.join(&m.golden),
                    Some(manifest_path),
                    m.layout,
                    rows,
                    m.native_weights.map(|f| dir.join(f)),
                )
            }
            Source::Model {
                path,
                golden,
                target_offset,
            } => {
                let golden = match golden {
                    Some(g) => g.clone(),
                    None => path.with_file_name("golden.json"),
                };
                if !golden.exists() {
                    return Err(NodeError::Bundle {
                        path: path.clone(),
                        message: format!(
                            "no golden vectors at {}; pass --golden FILE (the node never runs an unchecked model)",
                            golden.display()
                        ),
                    });
                }
                (
                    path.clone(),
                    golden,
                    None,
                    Layout::authors(*target_offset)?,
                    BTreeMap::new(),
                    None,
                )
            }
        };
        let model = Model::load(&model_path)?;
        let weights = match (&weights, source) {
            (Some(file), _) => Some((dyad_torchscript::read_weights(file)?, file.clone())),
            // A bare file: its own parameters when it has the authors' layout, else TorchScript.
            (None, Source::Model { .. }) => dyad_torchscript::authors_weights(&model)
                .ok()
                .map(|w| (w, model_path.clone())),
            (None, Source::Bundle(_)) => None,
        };
        let golden = GoldenFile::read(&golden_path)?;
        let v = golden.verify(&model, LSTM_OUTPUT)?;
        if !v.passed() {
            return Err(refusal(model_path, golden_path, v));
        }
        let window_entry = model_path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut rows = BTreeMap::new();
        for (row, path) in row_files {
            let m = Model::load(&path)?;
            let r = golden.verify_row(&m, &window_entry, row, LSTM_OUTPUT)?;
            if !r.passed() {
                return Err(refusal(path, golden_path, r));
            }
            rows.insert(row, m);
        }
        let native = match weights {
            None => None,
            Some((w, source)) => {
                let mut kernel = NativeLstm::new(&w).map_err(|e| NodeError::Bundle {
                    path: source.clone(),
                    message: e.to_string(),
                })?;
                let v = golden.verify_native(&mut kernel, &window_entry, &source, LSTM_OUTPUT)?;
                if !v.passed() {
                    return Err(refusal(source, golden_path, v));
                }
                Some(Native {
                    kernel,
                    source,
                    max_abs_diff: v.max_abs_diff,
                    weights: w,
                    heads_of: None,
                })
            }
        };
        Ok(Bundle {
            model,
            native,
            rows,
            layout,
            model_path,
            golden_path,
            manifest_path,
            sha256: v.sha256,
            golden_max_abs_diff: v.max_abs_diff,
            calibrations,
            patient: None,
            own_patient,
        })
    }

    /// Every calibration the bundle holds, each checked as [`Bundle::select_patient`] checks
    /// one (the package stage and `dyad calibrate` run this); the choice is left as it was.
    pub fn check_calibrations(&mut self) -> Result<Vec<Patient>, NodeError> {
        let chosen = self.patient.take();
        let ids: Vec<String> = self.calibrations.keys().cloned().collect();
        let mut checked = Vec::new();
        let mut result = Ok(());
        for id in ids {
            result = self.select_patient(&id);
            if result.is_err() {
                break;
            }
            checked.extend(self.patient.take());
        }
        // The kernel back to the chosen patient's heads (it was built for them once already).
        let heads = chosen
            .as_ref()
            .and_then(|p| Some((p.id.clone(), p.heads.clone()?)));
        self.run_heads(heads.as_ref().map(|(id, h)| (id.as_str(), h)))?;
        self.patient = chosen;
        result.map(|()| checked)
    }

    /// The native kernel on the model's heads, or on `heads` of a patient; rebuilt only when
    /// that changes.
    fn run_heads(&mut self, heads: Option<(&str, &Heads)>) -> Result<(), NodeError> {
        let Some(native) = &mut self.native else {
            return Ok(());
        };
        let want = heads.map(|(id, _)| id.to_string());
        if native.heads_of != want {
            native.kernel = native.kernel_with(heads.map(|(_, h)| h))?;
            native.heads_of = want;
        }
        Ok(())
    }

    /// Chooses the patient `id` (empty: none): its calibration is read, its sha256 checked
    /// against the manifest and its golden vectors against the window module's outputs
    /// corrected. An id the bundle holds no calibration for is refused, naming the ones it has.
    /// A bundle of fold identity runs for its own patient only, with or without a calibration.
    pub fn select_patient(&mut self, id: &str) -> Result<(), NodeError> {
        if let Some(own) = self.own_patient.as_deref().filter(|own| *own != id) {
            return Err(NodeError::param(
                "patient",
                id,
                format!("this bundle's model holds {own}'s identity (fold identity): set patient = \"{own}\", or deploy the bundle packaged for {}", if id.is_empty() { "this patient" } else { id }),
            ));
        }
        if id.is_empty() || (self.own_patient.is_some() && !self.calibrations.contains_key(id)) {
            self.patient = None;
            return self.run_heads(None);
        }
        let Some((path, sha256)) = self.calibrations.get(id).cloned() else {
            let known: Vec<&str> = self.calibrations.keys().map(String::as_str).collect();
            let has = if known.is_empty() {
                "this bundle holds no calibration".to_string()
            } else {
                format!("this bundle calibrates {}", known.join(", "))
            };
            return Err(NodeError::param(
                "patient",
                id,
                format!("{has}; calibrate {id} with `dyad calibrate BUNDLE --session FILE --seconds 60 --patient {id}`, or set patient = \"\""),
            ));
        };
        let bad = |message: String| NodeError::Bundle {
            path: path.clone(),
            message,
        };
        let file_sha256 = dyad_torchscript::sha256_file(&path)?;
        if file_sha256 != sha256 {
            return Err(bad(format!(
                "sha256 {file_sha256}, but the manifest lists {sha256}: the file was changed after it was added; add it again with `dyad calibrate`"
            )));
        }
        let calibration = dyad_bundle::PatientCalibration::read(&path).map_err(NodeError::Manifest)?;
        if calibration.patient != id {
            return Err(bad(format!(
                "it calibrates patient {:?}, not {id:?}",
                calibration.patient
            )));
        }
        let golden = GoldenFile::read(&self.golden_path)?;
        let entry = dyad_bundle::calibration_file(id);
        let want = golden.models.get(&entry).ok_or_else(|| {
            bad(format!(
                "{} has no golden vectors for {entry}; add the calibration again with `dyad calibrate`",
                self.golden_path.display()
            ))
        })?;
        let got = match &calibration.heads {
            None => {
                let mut got = self.model.forward(&golden.input)?.values;
                calibration.correction.apply_f32(&mut got);
                got
            }
            Some(heads) => {
                let Some(native) = &self.native else {
                    return Err(bad(format!(
                        "it refits the model's heads, which only the native kernel runs, and {} has no weights for it; re-package the bundle, or calibrate {id} again with `dyad calibrate --method affine`",
                        self.model_path.display()
                    )));
                };
                native
                    .kernel_with(Some(heads))?
                    .forward(&golden.input.values)
                    .map_err(|e| bad(e.to_string()))?
            }
        };
        let max_abs_diff = dyad_torchscript::max_abs_diff(&got, &want.output.values);
        if max_abs_diff.is_nan() || max_abs_diff > LSTM_OUTPUT {
            return Err(NodeError::Golden {
                model: path,
                golden: self.golden_path.clone(),
                max_abs_diff,
                tolerance: LSTM_OUTPUT,
                sha256,
                expected_sha256: None,
            });
        }
        self.run_heads(calibration.heads.as_ref().map(|h| (id, h)))?;
        self.patient = Some(Patient {
            id: id.into(),
            correction: calibration.correction,
            heads: calibration.heads,
            path,
            max_abs_diff,
        });
        Ok(())
    }
}

impl Bundle {
    /// What `want` runs on this bundle: the native kernel or TorchScript.
    pub fn resolve_kernel(&self, want: Kernel) -> Result<Kernel, NodeError> {
        if let (Kernel::Torchscript, Some(p)) = (want, self.patient.as_ref().filter(|p| p.heads.is_some())) {
            return Err(NodeError::param(
                "kernel",
                "torchscript",
                format!(
                    "patient {}'s calibration ({}) refits the model's heads, which only the native kernel runs; use kernel = \"auto\" or \"native\"",
                    p.id,
                    p.path.display()
                ),
            ));
        }
        match (want, &self.native) {
            (Kernel::Torchscript, _) | (Kernel::Auto, None) => Ok(Kernel::Torchscript),
            (Kernel::Native | Kernel::Auto, Some(_)) => Ok(Kernel::Native),
            (Kernel::Native, None) => Err(NodeError::param(
                "kernel",
                "native",
                format!(
                    "{} has no weights for the native kernel (a bundle lists them as `native.weights` in \
                     its manifest since package stage 4; re-package it), and is not in the authors' layout; \
                     use kernel = \"auto\" or \"torchscript\"",
                    self.model_path.display()
                ),
            )),
        }
    }

    /// The engine that runs this bundle under `valid`: the native kernel, or the TorchScript
    /// modules (the row module of the horizon when there is one), as `kernel` resolves. The
    /// row modules are dropped when the native kernel runs: nothing would call them.
    pub fn into_engine(
        self,
        valid: &crate::params::Valid,
    ) -> Result<crate::engine::Engine<crate::engine::Modules>, NodeError> {
        let (native, rows) = match self.resolve_kernel(valid.params.kernel)? {
            Kernel::Native => (self.native.map(|n| n.kernel), BTreeMap::new()),
            _ => (None, self.rows),
        };
        let modules = crate::engine::Modules {
            window: self.model,
            rows,
            native,
        };
        let mut engine = crate::engine::Engine::new(modules, self.layout, valid);
        // A heads calibration is in the kernel's weights; its correction is the identity.
        engine.set_correction(self.patient.filter(|p| p.heads.is_none()).map(|p| p.correction));
        Ok(engine)
    }

    /// Runs `runs` forwards on a zero window through what `kernel` resolves to: TorchScript's
    /// profiling executor optimises the graph during the first calls (tens of ms each), which
    /// must not happen on the first live sample, and the native kernel's first call pages in
    /// its buffers. Only what will run is warmed (the 26 row modules cost seconds).
    pub fn warm_up(&mut self, kernel: Kernel, runs: usize) -> Result<(), NodeError> {
        let zeros = dyad_torchscript::Window::new(vec![0.0; WINDOW * dyad_torchscript::FEATURES])?;
        if let (Kernel::Native, Some(n)) = (self.resolve_kernel(kernel)?, &mut self.native) {
            for _ in 0..runs {
                n.kernel.forward(&zeros.values).map_err(|e| NodeError::Bundle {
                    path: n.source.clone(),
                    message: e.to_string(),
                })?;
            }
            return Ok(());
        }
        for row in self.rows.values() {
            for _ in 0..runs {
                row.forward_row(&zeros)?;
            }
        }
        for _ in 0..runs {
            self.model.forward(&zeros)?;
        }
        Ok(())
    }
}

/// Why `model` may not run: its check against `golden` failed.
fn refusal(model: PathBuf, golden: PathBuf, v: dyad_torchscript::Verification) -> NodeError {
    NodeError::Golden {
        model,
        golden,
        max_abs_diff: v.max_abs_diff,
        tolerance: v.tolerance,
        sha256: v.sha256,
        expected_sha256: v.expected_sha256,
    }
}

/// What the node takes from a bundle's manifest.
struct Contents {
    module: String,
    golden: String,
    layout: Layout,
    /// Output row -> row module file, relative to the bundle.
    rows: BTreeMap<usize, String>,
    /// The native kernel's weights file, relative to the bundle.
    native_weights: Option<String>,
    calibrations: BTreeMap<String, dyad_bundle::CalibrationRef>,
    own_patient: Option<String>,
}

/// The manifest as the bundle format reads and checks it, then what this node needs of it:
/// its window, its joints' feature order, and horizons it can publish.
fn read_manifest(path: &Path) -> Result<Contents, NodeError> {
    let bad = |message: String| NodeError::Bundle {
        path: path.into(),
        message,
    };
    let m = Manifest::read(path).map_err(|e| match e {
        BundleError::Read { source, .. } => bad(format!(
            "cannot read it ({source}); --bundle takes a folder written by `dyad` (manifest.json, model.pt, golden.json)"
        )),
        other => NodeError::Manifest(other),
    })?;
    m.check().map_err(|e| NodeError::Manifest(e.in_file(path)))?;
    if m.window != WINDOW {
        return Err(bad(format!(
            "field `window` is {}; the node keeps a {WINDOW}-sample window",
            m.window
        )));
    }
    let joints: [String; 4] = m
        .joints
        .clone()
        .try_into()
        .map_err(|_| bad("field `joints` must list 4 joints".into()))?;
    for (side, list, got) in [
        ("patient", "inputs", &m.inputs),
        ("therapist", "outputs", &m.outputs),
    ] {
        let expected = feature_names(side, &joints);
        if *got != expected {
            return Err(bad(format!(
                "field `{list}` is {got:?}; the node feeds features in the order {expected:?}"
            )));
        }
    }
    // `check` keeps the newest input's row inside the window and every horizon after it.
    let newest = m.horizon.output_index_of_newest_input as usize;
    let max = m.horizon.choices_samples.iter().copied().max().unwrap_or(0) as usize;
    Ok(Contents {
        rows: m.row_modules.map(|r| r.files).unwrap_or_default(),
        native_weights: m.native.map(|n| n.weights),
        calibrations: m.calibrations,
        own_patient: m.patient,
        module: m.module,
        golden: m.golden,
        layout: Layout {
            joints,
            rate_hz: m.rate_hz,
            newest_output_row: newest,
            max_future_distance: max.min(MAX_FUTURE_DISTANCE),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn authors_layouts_follow_their_target_windows() {
        let future = Layout::authors(-24).unwrap();
        assert_eq!((future.newest_output_row, future.max_future_distance), (24, 25));
        assert_eq!(future.row(1), 25, "the authors' node used index -26 + k = 24 + k");
        let next = Layout::authors(-48).unwrap();
        assert_eq!((next.newest_output_row, next.max_future_distance), (48, 1));
        assert_eq!(next.row(1), 49, "the last step, one sample ahead");
        assert!(Layout::authors(1).is_err() && Layout::authors(-50).is_err());
    }
}
