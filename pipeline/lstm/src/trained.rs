//! A trained fold: predictions and hidden states over windows (each window with its own
//! patient when the model takes identity), rMSE, the per-patient model folded out of the
//! identity model, and its files.

use crate::grouped::{GroupedLstm, GROUPS};
use crate::params::LstmError;
use crate::train::{patients_of, raw_batch, LstmMeta, Scales, TrainedLstm};
use dyad_windows::WindowSet;
use std::path::Path;
use tch::{nn, Device, Kind, Tensor};

impl TrainedLstm {
    /// Predictions in raw units (rad, rad/s) for raw (B, 50, 8) inputs; a model with identity
    /// predicts as for a patient it does not know.
    pub fn predict_raw(&self, x: &Tensor) -> Tensor {
        self.predict(x, None)
    }

    /// Predictions and targets in raw units for windows `idx` of `set`, each window predicted
    /// for its own patient when the model takes identity.
    pub fn predict_windows(&self, set: &WindowSet, idx: &[usize]) -> (Tensor, Tensor) {
        let (x, y) = raw_batch(set, idx);
        (
            self.predict(&x, patients_of(set, idx, &self.meta.patients).as_ref()),
            y,
        )
    }

    /// Every model's hidden state (B, T, G, H) and the raw targets (B, T, G) of windows `idx`:
    /// what a per-patient refit of the heads reads (`dyad_calibration::HeadsFit`).
    pub fn hidden_windows(&self, set: &WindowSet, idx: &[usize]) -> (Tensor, Tensor) {
        let (x, y) = raw_batch(set, idx);
        let who = patients_of(set, idx, &self.meta.patients);
        (self.hidden(&x, who.as_ref()), y)
    }

    /// Every model's hidden state (B, T, G, H) on raw windows (B, T, 8) of an unknown patient:
    /// what the bundle's heads read.
    pub fn hidden_raw(&self, x: &Tensor) -> Tensor {
        self.hidden(x, None)
    }

    fn hidden(&self, x: &Tensor, patients: Option<&Tensor>) -> Tensor {
        let s = Scales::new(&self.meta.normalisation, self.vs.device());
        tch::no_grad(|| {
            let x = x.to_device(self.vs.device());
            self.lstm
                .hidden(&((x - &s.in_mean) / &s.in_std), patients)
                .to_device(Device::Cpu)
        })
    }

    fn predict(&self, x: &Tensor, patients: Option<&Tensor>) -> Tensor {
        let s = Scales::new(&self.meta.normalisation, self.vs.device());
        tch::no_grad(|| {
            let x = x.to_device(self.vs.device());
            (self.lstm.forward(&((x - &s.in_mean) / &s.in_std), patients) * &s.out_std + &s.out_mean)
                .to_device(Device::Cpu)
        })
    }

    /// The model for `dyad` without identity (its per-patient biases folded in; an unknown
    /// dyad gets none): what a bundle for that patient carries.
    pub fn for_patient(&self, dyad: u32) -> TrainedLstm {
        let k = self.meta.patients.iter().position(|d| *d == dyad);
        let mut vs = nn::VarStore::new(Device::Cpu);
        let lstm = self.lstm.for_patient(&vs.root(), k);
        vs.freeze();
        let mut meta = self.meta.clone();
        meta.patients.clear();
        meta.params.identity = false;
        TrainedLstm { vs, lstm, meta }
    }

    /// rMSE per feature over whole target windows, raw units.
    pub fn rmse(&self, set: &WindowSet, idx: &[usize]) -> Vec<f64> {
        // Every row holds the same windows, so the pooled MSE is the mean of the rows' MSEs.
        let by_row = self.squared_error_by_row(set, idx);
        (0..GROUPS as usize)
            .map(|f| {
                let total: f64 = by_row.iter().map(|r| r[f]).sum();
                (total / (by_row.len() * idx.len()).max(1) as f64).sqrt()
            })
            .collect()
    }

    /// rMSE per output row and feature over the windows `idx`, raw units: row r has seen the
    /// first r + 1 input samples (the recurrence is causal) and predicts the therapist at
    /// `target_offset + r` samples after the window's newest input.
    pub fn rmse_by_row(&self, set: &WindowSet, idx: &[usize]) -> Vec<[f64; GROUPS as usize]> {
        let n = idx.len().max(1) as f64;
        self.squared_error_by_row(set, idx)
            .into_iter()
            .map(|r| r.map(|s| (s / n).sqrt()))
            .collect()
    }

    /// Sums of squared errors per output row and feature.
    fn squared_error_by_row(&self, set: &WindowSet, idx: &[usize]) -> Vec<[f64; GROUPS as usize]> {
        let mut sq = vec![[0f64; GROUPS as usize]; set.params.window];
        for chunk in idx.chunks(1024) {
            let (p, y) = self.predict_windows(set, chunk);
            let e = (p - y)
                .pow_tensor_scalar(2)
                .sum_dim_intlist([0i64].as_slice(), false, Kind::Double);
            let v: Vec<f64> = Vec::try_from(e.flatten(0, -1)).expect("f64 vector");
            for (row, sums) in sq.iter_mut().zip(v.chunks(GROUPS as usize)) {
                for (s, x) in row.iter_mut().zip(sums) {
                    *s += x;
                }
            }
        }
        sq
    }

    /// `dir/model.safetensors` and `dir/model.json`.
    pub fn save(&self, dir: &Path) -> Result<(), LstmError> {
        self.vs.save(dir.join("model.safetensors"))?;
        let path = dir.join("model.json");
        std::fs::write(
            &path,
            serde_json::to_vec_pretty(&self.meta).expect("meta serialises"),
        )
        .map_err(|e| LstmError::Io {
            path,
            message: e.to_string(),
        })
    }

    pub fn load(dir: &Path) -> Result<TrainedLstm, LstmError> {
        let path = dir.join("model.json");
        let io = |e: &dyn std::fmt::Display| LstmError::Io {
            path: path.clone(),
            message: e.to_string(),
        };
        let meta: LstmMeta =
            serde_json::from_slice(&std::fs::read(&path).map_err(|e| io(&e))?).map_err(|e| io(&e))?;
        let mut vs = nn::VarStore::new(Device::Cpu);
        let lstm = GroupedLstm::new(&vs.root(), meta.patients.len());
        vs.load(dir.join("model.safetensors"))?;
        vs.freeze();
        Ok(TrainedLstm { vs, lstm, meta })
    }

    /// One TorchScript module (B, 50, 8) → (B, 50, 8) in raw units, normalisation inside, traced
    /// from the batch-1 inference formulation (`inference.rs`).
    pub fn trace(&self, path: &Path) -> Result<(), LstmError> {
        crate::inference::trace(
            &self.lstm,
            &self.meta.normalisation,
            crate::inference::Output::Window,
            path,
        )
    }
}
