use std::path::{Path, PathBuf};

/// Samples per window (150 ms at 333 Hz).
pub const WINDOW: usize = 50;
/// Features per sample: joint positions 1..4 (rad) then velocities 1..4 (rad/s).
pub const FEATURES: usize = 8;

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

    #[error("model {path} returned shape {got:?}, expected [{batch}, {WINDOW}, {FEATURES}]")]
    OutputShape {
        path: PathBuf,
        batch: usize,
        got: Vec<i64>,
    },

    #[error("window data has {got} values, expected a multiple of {WINDOW} x {FEATURES} = {}", WINDOW * FEATURES)]
    InputShape { got: usize },

    #[error("golden file {path}: {message}")]
    Golden { path: PathBuf, message: String },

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
        if values.is_empty() || values.len() % per != 0 {
            return Err(ModelError::InputShape { got: values.len() });
        }
        Ok(Window {
            batch: values.len() / per,
            values,
        })
    }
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

    pub fn forward(&self, input: &Window) -> Result<Window, ModelError> {
        let shape = [input.batch as i64, WINDOW as i64, FEATURES as i64];
        let x = tch::Tensor::from_slice(&input.values).reshape(shape);
        let y = tch::no_grad(|| self.module.forward_ts(&[x])).map_err(|e| ModelError::Forward {
            path: self.path.clone(),
            batch: input.batch,
            message: e.to_string(),
        })?;
        if y.size() != shape {
            return Err(ModelError::OutputShape {
                path: self.path.clone(),
                batch: input.batch,
                got: y.size(),
            });
        }
        let y = y.to_kind(tch::Kind::Float).contiguous();
        let values = Vec::<f32>::try_from(y.flatten(0, -1)).map_err(|e| ModelError::Forward {
            path: self.path.clone(),
            batch: input.batch,
            message: e.to_string(),
        })?;
        Ok(Window {
            batch: input.batch,
            values,
        })
    }
}
