//! Golden vectors: a fixed input window and the outputs PyTorch computed for it, in the
//! bundle format's `golden.json` (`dyad_bundle::Golden`), which also reads the layout of
//! `shared/models/authors/golden.json` (input `[50][8]` or `[1][50][8]`).

use crate::model::{Model, ModelError, Window, FEATURES, WINDOW};
use dyad_bundle::{BundleError, Golden};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct GoldenEntry {
    pub sha256: Option<String>,
    pub output: Window,
}

#[derive(Clone, Debug)]
pub struct GoldenFile {
    pub path: PathBuf,
    pub input: Window,
    pub models: BTreeMap<String, GoldenEntry>,
}

/// The result of running a model on the golden input.
#[derive(Clone, Debug)]
pub struct Verification {
    pub max_abs_diff: f32,
    pub tolerance: f32,
    pub sha256: String,
    pub expected_sha256: Option<String>,
}

impl Verification {
    pub fn passed(&self) -> bool {
        self.max_abs_diff <= self.tolerance && self.expected_sha256.as_ref().is_none_or(|h| *h == self.sha256)
    }
}

pub fn sha256_file(path: &Path) -> Result<String, ModelError> {
    dyad_files::sha256_file(path)
        .map(|(hex, _bytes)| hex)
        .map_err(|source| ModelError::Io {
            path: path.into(),
            source,
        })
}

impl GoldenFile {
    pub fn read(path: &Path) -> Result<GoldenFile, ModelError> {
        let golden = Golden::read(path).map_err(|e| match e {
            BundleError::Read { path, source } => ModelError::Io { path, source },
            other => ModelError::GoldenFormat(other),
        })?;
        // `Golden` holds whole windows only, which is all `Window::new` asks.
        let window = |w: dyad_bundle::Windows| Window::new(w.into_values());
        let models = golden
            .models
            .into_iter()
            .map(|(name, e)| {
                let entry = GoldenEntry {
                    sha256: e.sha256,
                    output: window(e.output)?,
                };
                Ok((name, entry))
            })
            .collect::<Result<_, ModelError>>()?;
        Ok(GoldenFile {
            path: path.into(),
            input: window(golden.input)?,
            models,
        })
    }

    pub(crate) fn entry(&self, name: &str) -> Result<&GoldenEntry, ModelError> {
        self.models.get(name).ok_or_else(|| ModelError::Golden {
            path: self.path.clone(),
            message: format!(
                "no entry for `{name}`; entries: {}",
                self.models.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })
    }

    /// Runs `model` on the golden input and compares with the entry named like the model's file.
    pub fn verify(&self, model: &Model, tolerance: f32) -> Result<Verification, ModelError> {
        let name = model
            .path()
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let entry = self.entry(&name)?;
        let mut diff = 0.0f32;
        for _ in 0..RUNS {
            diff = diff.max(max_abs_diff(
                &model.forward(&self.input)?.values,
                &entry.output.values,
            ));
        }
        Ok(Verification {
            max_abs_diff: diff,
            tolerance,
            sha256: sha256_file(model.path())?,
            expected_sha256: entry.sha256.clone(),
        })
    }

    /// Runs row module `model` on the golden input and compares with row `row` of the window
    /// module entry `window_entry` (a row module has no golden entry of its own: its numbers
    /// are that module's, so no file hash is expected).
    pub fn verify_row(
        &self,
        model: &Model,
        window_entry: &str,
        row: usize,
        tolerance: f32,
    ) -> Result<Verification, ModelError> {
        if row >= WINDOW {
            return Err(ModelError::Golden {
                path: self.path.clone(),
                message: format!("row {row} is outside a window of {WINDOW} rows"),
            });
        }
        let entry = self.entry(window_entry)?;
        let want: Vec<f32> = entry
            .output
            .values
            .chunks(WINDOW * FEATURES)
            .flat_map(|w| w[row * FEATURES..(row + 1) * FEATURES].to_vec())
            .collect();
        let mut diff = 0.0f32;
        for _ in 0..RUNS {
            diff = diff.max(max_abs_diff(&model.forward_row(&self.input)?.values, &want));
        }
        Ok(Verification {
            max_abs_diff: diff,
            tolerance,
            sha256: sha256_file(model.path())?,
            expected_sha256: None,
        })
    }
}

/// Forwards per check: TorchScript profiles a module's first runs and then runs an optimised
/// graph, and a check must see the graph the node will run.
pub(crate) const RUNS: usize = 3;

/// The largest |got − want|; NaN anywhere, or a length mismatch, counts as an infinite
/// difference, so it never passes.
pub fn max_abs_diff(got: &[f32], want: &[f32]) -> f32 {
    if got.len() != want.len() {
        return f32::INFINITY;
    }
    let d = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    if d.is_nan() || got.iter().any(|v| v.is_nan()) {
        f32::INFINITY
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::row_module;

    /// A golden file whose window model is the identity: output = input.
    fn identity_golden() -> GoldenFile {
        let input = Window::new((0..WINDOW * FEATURES).map(|i| (i as f32 * 0.1).sin()).collect()).unwrap();
        let entry = GoldenEntry {
            sha256: None,
            output: input.clone(),
        };
        GoldenFile {
            path: "identity.json".into(),
            input,
            models: [("model.pt".to_string(), entry)].into(),
        }
    }

    #[test]
    fn a_row_module_is_checked_against_its_row_of_the_window_entry() {
        let golden = identity_golden();
        let model = Model::load(&row_module("row-golden", 30, 1.0)).unwrap();
        let v = golden.verify_row(&model, "model.pt", 30, 1e-6).unwrap();
        assert!(v.passed() && v.max_abs_diff == 0.0, "{v:?}");
        let wrong = golden.verify_row(&model, "model.pt", 31, 1e-6).unwrap();
        assert!(!wrong.passed(), "{wrong:?}");
        assert!(golden.verify_row(&model, "model.pt", 50, 1e-6).is_err());
        assert!(golden.verify_row(&model, "other.pt", 30, 1e-6).is_err());
        std::fs::remove_file(model.path()).unwrap();
    }

    #[test]
    fn golden_files_parse_through_the_bundle_format_and_errors_name_file_and_field() {
        let tmp = std::env::temp_dir().join(format!("dyad-golden-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let path = tmp.join("golden.json");
        let window = vec![vec![0.5f32; FEATURES]; WINDOW];
        // The authors' layout: one bare [50][8] window, no hash.
        let text = serde_json::json!({"input": window, "models": {"m.pt": {"output": [window]}}});
        std::fs::write(&path, text.to_string()).unwrap();
        let g = GoldenFile::read(&path).unwrap();
        assert_eq!((g.input.batch, g.models["m.pt"].output.batch), (1, 1));
        assert_eq!(g.models["m.pt"].sha256, None);
        std::fs::write(&path, r#"{"models": {}}"#).unwrap();
        let e = GoldenFile::read(&path).unwrap_err();
        assert!(matches!(e, ModelError::GoldenFormat(_)), "{e}");
        let e = e.to_string();
        assert!(
            e.starts_with(&format!("golden file {}: missing field `input`", path.display())),
            "{e}"
        );
        std::fs::remove_dir_all(&tmp).unwrap();
        assert!(matches!(GoldenFile::read(&path), Err(ModelError::Io { .. })));
    }

    #[test]
    fn nan_outputs_never_pass() {
        assert_eq!(max_abs_diff(&[f32::NAN, 1.0], &[0.0, 1.0]), f32::INFINITY);
        assert_eq!(max_abs_diff(&[1.0], &[1.0, 2.0]), f32::INFINITY);
        assert_eq!(max_abs_diff(&[1.0, 2.5], &[1.0, 2.0]), 0.5);
    }
}
