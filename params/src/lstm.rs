//! `[lstm]`: the Synthetic Therapist's folds, the all-dyads model and one leave-one-dyad-out
//! model per dyad.

use crate::error::{at_least_one, finite, ParamError};
use serde::{Deserialize, Serialize};

/// The learning-rate schedule over the epochs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    Constant,
    Cosine,
}

/// The devices a fold may train on.
pub const DEVICES: [&str; 2] = ["cpu", "cuda"];

/// What computes a fold's training steps: `native` (`dyad-bptt`: our own forward and backward
/// pass through time on the CPU) or `libtorch` (tch's autograd, the only one on CUDA). Left out
/// of `[lstm]`, it is [`Engine::default_for`] the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    Native,
    Libtorch,
}

impl Engine {
    /// The engine a fold trains with when `[lstm]` does not say: libtorch on CUDA, the only
    /// one there; on the CPU, the faster one here. That is the native engine where the CPU has
    /// AVX2 and FMA, which its packed products need (`dyad-bptt`, 8 lanes on AVX2, 16 on
    /// AVX-512F): its folds train 1.65× as fast as libtorch's on AMD Zen 5 (the quick set,
    /// both in one sweep; BENCHMARKS.md, "Session 23") and its training 1.6–1.9× on AMD Zen 3
    /// (AVX2 only; `scripts/bench-train`, "Session 25"). Elsewhere it is libtorch. The planner
    /// writes the engine it chose into each fold's parameters, so a plan made here trains with
    /// the same engine on whichever node runs it.
    pub fn default_for(device: &str) -> Engine {
        if device == "cpu" && cpu_has_avx2_fma() {
            Engine::Native
        } else {
            Engine::Libtorch
        }
    }
}

fn cpu_has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LstmStage {
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    #[serde(default = "default_lr")]
    pub learning_rate: f64,
    #[serde(default = "crate::default_seed")]
    pub seed: u64,
    /// 0: no early stopping (the paper).
    #[serde(default)]
    pub patience: usize,
    #[serde(default = "default_schedule")]
    pub schedule: Schedule,
    #[serde(default)]
    pub normalise: bool,
    #[serde(default = "default_device")]
    pub device: String,
    /// Left out: [`Engine::default_for`] the device ([`LstmStage::engine`]); the planner writes the one in use
    /// into each fold's parameters.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<Engine>,
    /// Train the leave-one-dyad-out folds as well as the all-dyads model.
    #[serde(default = "default_true")]
    pub leave_one_out: bool,
    /// Train one more model on the all-dyads split that also takes the patient's identity (a
    /// learnt per-patient bias of every gate and output), for the patients the lab treats again:
    /// fold `identity`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub identity: bool,
}

/// The paper's recipe: 150 epochs, batch 256, lr 1e-5, constant.
pub fn default_epochs() -> usize {
    150
}
pub fn default_batch() -> usize {
    256
}
pub fn default_lr() -> f64 {
    1e-5
}
pub fn default_schedule() -> Schedule {
    Schedule::Constant
}
pub fn default_device() -> String {
    "cpu".into()
}
fn default_true() -> bool {
    true
}

impl LstmStage {
    pub fn check(&self) -> Result<(), ParamError> {
        check_training(
            self.epochs,
            self.batch_size,
            self.learning_rate,
            &self.device,
            self.engine(),
        )
    }

    /// The engine the folds train with: the one given, else [`Engine::default_for`] the device.
    pub fn engine(&self) -> Engine {
        self.engine.unwrap_or_else(|| Engine::default_for(&self.device))
    }
}

/// The ranges of one fold's training: what `dyad_lstm::LstmParams::validate` and the `[lstm]`
/// table share. Whether a CUDA device is present is the trainer's check, not this one.
pub fn check_training(
    epochs: usize,
    batch_size: usize,
    learning_rate: f64,
    device: &str,
    engine: Engine,
) -> Result<(), ParamError> {
    at_least_one("epochs", epochs as u64, "use 1 or more (the paper: 150)")?;
    at_least_one("batch_size", batch_size as u64, "use 1 or more (the paper: 256)")?;
    finite(
        "learning_rate",
        learning_rate,
        learning_rate > 0.0 && learning_rate < 1.0,
        "use a value in (0, 1) (the paper: 1e-5)",
    )?;
    if !DEVICES.contains(&device) {
        return Err(ParamError::new(
            "device",
            format!("{device:?}"),
            "use \"cpu\" or \"cuda\"",
        ));
    }
    if engine == Engine::Native && device != "cpu" {
        return Err(ParamError::new(
            "engine",
            "\"native\"",
            format!("the native engine trains on the CPU: use device = \"cpu\", or engine = \"libtorch\" for device = {device:?}"),
        ));
    }
    Ok(())
}
