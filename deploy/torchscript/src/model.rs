use std::path::{Path, PathBuf};

/// The bundle format's window shape, defined there once.
pub use dyad_bundle::{FEATURES, WINDOW};

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("cannot load TorchScript module {path}: {message}; is it a file saved by torch.jit.save / CModule::save?")]
    Load { path: PathBuf, message: String },

    #[error("model {path} failed on a ({batch}, {WINDOW}, {FEATURES}) input: {message}")]
    Forward {
        path: PathBuf,
        batch: usize,
        message: String,
    },

    #[error("model {path} returned shape {got:?} for batch {batch}, expected {expected:?}")]
    OutputShape {
        path: PathBuf,
        batch: usize,
        got: Vec<i64>,
        expected: Vec<i64>,
    },

    #[error("window data has {got} values, expected a multiple of {WINDOW} x {FEATURES} = {}", WINDOW * FEATURES)]
    InputShape { got: usize },

    #[error("LSTM weights {path}: {message}")]
    Weights { path: PathBuf, message: String },

    #[error("golden file {path}: {message}")]
    Golden { path: PathBuf, message: String },

    /// A golden file that does not parse as one; the message names the file and the field.
    #[error("golden file {0}")]
    GoldenFormat(dyad_bundle::BundleError),

    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// A batch of windows, row-major `(batch, WINDOW, FEATURES)`, float32 as the models use.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    pub batch: usize,
    pub values: Vec<f32>,
}

impl Window {
    pub fn new(values: Vec<f32>) -> Result<Window, ModelError> {
        let per = WINDOW * FEATURES;
        if values.is_empty() || !values.len().is_multiple_of(per) {
            return Err(ModelError::InputShape { got: values.len() });
        }
        Ok(Window {
            batch: values.len() / per,
            values,
        })
    }
}

/// One output row per window, row-major `(batch, FEATURES)`: what a row module returns — a
/// module for one horizon that runs only the steps up to its row (`TrainedLstm::trace_row`).
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub batch: usize,
    pub values: Vec<f32>,
}

/// A loaded TorchScript module on the CPU.
pub struct Model {
    module: tch::CModule,
    path: PathBuf,
}

impl Model {
    pub fn load(path: &Path) -> Result<Model, ModelError> {
        let mut module = tch::CModule::load(path).map_err(|e| ModelError::Load {
            path: path.into(),
            message: e.to_string(),
        })?;
        module.set_eval();
        Ok(Model {
            module,
            path: path.into(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The module's parameters by dotted name (a traced dyad module holds its weights as
    /// constants and has none; the authors' scripted modules have theirs).
    pub fn named_parameters(&self) -> Result<Vec<(String, tch::Tensor)>, ModelError> {
        self.module.named_parameters().map_err(|e| ModelError::Load {
            path: self.path.clone(),
            message: e.to_string(),
        })
    }

    /// A window module: `(B, WINDOW, FEATURES) -> (B, WINDOW, FEATURES)`.
    pub fn forward(&self, input: &Window) -> Result<Window, ModelError> {
        let shape = [input.batch as i64, WINDOW as i64, FEATURES as i64];
        let values = self.run(input, &shape)?;
        Ok(Window {
            batch: input.batch,
            values,
        })
    }

    /// A row module: `(B, WINDOW, FEATURES) -> (B, FEATURES)`.
    pub fn forward_row(&self, input: &Window) -> Result<Row, ModelError> {
        let values = self.run(input, &[input.batch as i64, FEATURES as i64])?;
        Ok(Row {
            batch: input.batch,
            values,
        })
    }

    fn run(&self, input: &Window, expected: &[i64]) -> Result<Vec<f32>, ModelError> {
        let shape = [input.batch as i64, WINDOW as i64, FEATURES as i64];
        let x = tch::Tensor::from_slice(&input.values).reshape(shape);
        let y = tch::no_grad(|| self.module.forward_ts(&[x])).map_err(|e| ModelError::Forward {
            path: self.path.clone(),
            batch: input.batch,
            message: e.to_string(),
        })?;
        if y.size() != expected {
            return Err(ModelError::OutputShape {
                path: self.path.clone(),
                batch: input.batch,
                got: y.size(),
                expected: expected.to_vec(),
            });
        }
        let y = y.to_kind(tch::Kind::Float).contiguous();
        Vec::<f32>::try_from(y.flatten(0, -1)).map_err(|e| ModelError::Forward {
            path: self.path.clone(),
            batch: input.batch,
            message: e.to_string(),
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Saves a traced `(B, 50, 8) -> (B, 8)` module returning `scale` × input row `row`.
    pub(crate) fn row_module(name: &str, row: i64, scale: f64) -> PathBuf {
        let path = std::env::temp_dir().join(format!("dyad-{name}-{}.pt", std::process::id()));
        let example = tch::Tensor::zeros([1, WINDOW as i64, FEATURES as i64], tch::kind::FLOAT_CPU);
        let module = tch::CModule::create_by_tracing("Row", "forward", &[example], &mut |xs| {
            vec![xs[0].select(1, row) * scale]
        })
        .unwrap();
        module.save(&path).unwrap();
        path
    }

    #[test]
    fn a_row_module_gives_one_row_per_window_and_is_no_window_module() {
        let path = row_module("row-model", 49, 2.0);
        let model = Model::load(&path).unwrap();
        let input = Window::new((0..2 * WINDOW * FEATURES).map(|i| i as f32).collect()).unwrap();
        let row = model.forward_row(&input).unwrap();
        assert_eq!(row.batch, 2);
        let newest = |b: usize| (b * WINDOW + WINDOW - 1) * FEATURES;
        for b in 0..2 {
            for f in 0..FEATURES {
                assert_eq!(row.values[b * FEATURES + f], 2.0 * (newest(b) + f) as f32);
            }
        }
        let err = model.forward(&input).unwrap_err().to_string();
        assert!(
            err.contains("[2, 8]") && err.contains("expected [2, 50, 8]"),
            "{err}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}
