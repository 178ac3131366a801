//! The native kernel's side of a bundle: its weights file (safetensors, written by the package
//! stage beside `model.pt`), the authors' weights read out of their TorchScript modules, and
//! the golden check the kernel must pass before anything runs it.

use crate::golden::{max_abs_diff, GoldenFile, Verification, RUNS};
use crate::model::{Model, ModelError};
use dyad_kernel::{LstmWeights, NativeLstm, FIELDS};
use std::path::Path;
use tch::{Kind, Tensor};

fn values(t: &Tensor) -> Result<Vec<f32>, tch::TchError> {
    Vec::<f32>::try_from(t.detach().to_kind(Kind::Float).contiguous().flatten(0, -1))
}

/// Writes `w` as float32 safetensors (readable by any safetensors reader: `safetensors.torch`
/// in Python, `Tensor::read_safetensors` here).
pub fn write_weights(w: &LstmWeights, path: &Path) -> Result<(), ModelError> {
    let tensors: Vec<(&str, Tensor)> = FIELDS
        .iter()
        .zip(w.fields())
        .map(|((name, shape), v)| (*name, Tensor::from_slice(v).reshape(dims(shape))))
        .collect();
    let err = |message: String| ModelError::Weights {
        path: path.into(),
        message,
    };
    let fill = |tmp: &Path| Tensor::write_safetensors(&tensors, tmp).map_err(|e| err(e.to_string()));
    dyad_files::write_with(path, fill, |e| err(e.to_string()))
}

pub fn read_weights(path: &Path) -> Result<LstmWeights, ModelError> {
    let err = |message: String| ModelError::Weights {
        path: path.into(),
        message,
    };
    let tensors = Tensor::read_safetensors(path).map_err(|e| err(e.to_string()))?;
    let mut w = LstmWeights::default();
    for ((name, shape), slot) in FIELDS.iter().zip(w.fields_mut()) {
        let (_, t) = tensors
            .iter()
            .find(|(n, _)| n == name)
            .ok_or_else(|| err(format!("no tensor `{name}`; expected {:?}", FIELDS.map(|f| f.0))))?;
        if t.size() != dims(shape) {
            return Err(err(format!(
                "tensor `{name}` has shape {:?}, expected {shape:?}",
                t.size()
            )));
        }
        *slot = values(t).map_err(|e| err(format!("tensor `{name}`: {e}")))?;
    }
    Ok(w)
}

fn dims(shape: &[usize]) -> Vec<i64> {
    shape.iter().map(|d| *d as i64).collect()
}

/// The submodules of the authors' stacked models, in output order.
const AUTHORS: [&str; 8] = ["j1p", "j2p", "j3p", "j4p", "j1v", "j2v", "j3v", "j4v"];

/// The weights of a module with the authors' layout (submodules `j1p..j4v`, each an
/// `nn.LSTM(8, 50, batch_first=True)` as `lstm` and an `nn.Linear(50, 1)` as `linear`); they
/// take raw inputs, so the normalisation is the identity.
pub fn authors_weights(model: &Model) -> Result<LstmWeights, ModelError> {
    let err = |message: String| ModelError::Weights {
        path: model.path().into(),
        message,
    };
    let params = model.named_parameters()?;
    let stacked = |p: &str| -> Result<Vec<f32>, ModelError> {
        let mut out = Vec::new();
        for m in AUTHORS {
            let name = format!("{m}.{p}");
            let (_, t) = params.iter().find(|(n, _)| *n == name).ok_or_else(|| {
                err(format!(
                    "no parameter `{name}`: not the authors' layout (submodules j1p..j4v with lstm and linear)"
                ))
            })?;
            out.extend(values(t).map_err(|e| err(format!("parameter `{name}`: {e}")))?);
        }
        Ok(out)
    };
    let mut w = LstmWeights {
        w_ih: stacked("lstm.weight_ih_l0")?,
        w_hh: stacked("lstm.weight_hh_l0")?,
        b_ih: stacked("lstm.bias_ih_l0")?,
        b_hh: stacked("lstm.bias_hh_l0")?,
        head_w: stacked("linear.weight")?,
        head_b: stacked("linear.bias")?,
        input_mean: Vec::new(),
        input_std: Vec::new(),
        output_mean: Vec::new(),
        output_std: Vec::new(),
    };
    w.identity_normalisation();
    Ok(w)
}

impl GoldenFile {
    /// Runs the native kernel on the golden input and compares every row with the entry
    /// `window_entry` (the module it stands in for); `sha256` is that of its weights file.
    pub fn verify_native(
        &self,
        kernel: &mut NativeLstm,
        window_entry: &str,
        weights: &Path,
        tolerance: f32,
    ) -> Result<Verification, ModelError> {
        let entry = self.entry(window_entry)?;
        let mut diff = 0.0f32;
        for _ in 0..RUNS {
            let got = kernel
                .forward(&self.input.values)
                .map_err(|e| ModelError::Golden {
                    path: self.path.clone(),
                    message: e.to_string(),
                })?;
            diff = diff.max(max_abs_diff(&got, &entry.output.values));
        }
        Ok(Verification {
            max_abs_diff: diff,
            tolerance,
            sha256: crate::golden::sha256_file(weights)?,
            expected_sha256: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_survive_a_round_trip_and_a_wrong_file_is_named() {
        let n = |len: usize, s: f32| (0..len).map(|i| (i as f32 * s).sin()).collect::<Vec<_>>();
        let w = LstmWeights {
            w_ih: n(8 * 200 * 8, 0.1),
            w_hh: n(8 * 200 * 50, 0.2),
            b_ih: n(1600, 0.3),
            b_hh: n(1600, 0.4),
            head_w: n(400, 0.5),
            head_b: n(8, 0.6),
            input_mean: n(8, 0.7),
            input_std: vec![2.0; 8],
            output_mean: n(8, 0.8),
            output_std: vec![0.5; 8],
        };
        let dir = std::env::temp_dir().join(format!("dyad-native-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("lstm.safetensors");
        write_weights(&w, &path).unwrap();
        assert_eq!(read_weights(&path).unwrap(), w);
        let bad = dir.join("bad.safetensors");
        Tensor::write_safetensors(
            &[("w_ih", Tensor::zeros([8, 200, 9], tch::kind::FLOAT_CPU))],
            &bad,
        )
        .unwrap();
        let e = read_weights(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.safetensors") && e.contains("[8, 200, 9]"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
