//! Training one fold: batches gathered from the window set, Adam (ours, `adam.rs`, or
//! `dyad-bptt`'s, the same update), optional cosine schedule and early stopping, the best
//! epoch's weights kept, and a checkpoint after every epoch (`checkpoint.rs`) so a killed job
//! resumes from its last finished epoch and ends bit for bit where an uninterrupted one ends:
//! the checkpoint holds the weights, Adam's moments and step count, the best weights and the
//! history, and the batch order of epoch e depends only on the seed and e. The steps are
//! libtorch's autograd or the native engine's (`native.rs`), as the parameters say.

use crate::adam::Adam;
use crate::adam::Moments;
use crate::checkpoint::{self, State};
use crate::grouped::{one_hot, GroupedLstm};
use crate::native::Native;
use crate::params::{Engine, LstmError, LstmParams, Schedule, ValidLstmParams};
use dyad_stage::Threads;
use dyad_windows::WindowSet;
use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use tch::{nn, Device, Kind, Tensor};

/// Per-feature mean and std of inputs and targets on the training split (identity when
/// `normalise` is off).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    pub input_mean: Vec<f64>,
    pub input_std: Vec<f64>,
    pub target_mean: Vec<f64>,
    pub target_std: Vec<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpochReport {
    pub epoch: usize,
    pub learning_rate: f64,
    pub train_loss: f64,
    pub validation_loss: f64,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LstmMeta {
    pub params: LstmParams,
    pub normalisation: Normalisation,
    pub epochs_run: usize,
    pub best_epoch: usize,
    pub best_validation_loss: f64,
    pub history: Vec<EpochReport>,
    pub train_windows: usize,
    pub validation_windows: usize,
    /// Epoch the run resumed after (0 when it started fresh).
    pub resumed_after: usize,
    /// With identity: the dyads the model knows, in the order of its per-patient biases.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub patients: Vec<u32>,
}

pub struct TrainedLstm {
    pub(crate) vs: nn::VarStore,
    pub lstm: GroupedLstm,
    pub meta: LstmMeta,
}

fn normalisation(set: &WindowSet, train: &[usize], on: bool) -> Normalisation {
    let w = set.params.window;
    let (mut s, mut s2, mut n) = ([0f64; 16], [0f64; 16], 0f64);
    for &i in train {
        let (a, t) = (set.window_end_row[i] + 1 - w, set.target_start(i));
        for k in 0..w {
            for c in 0..8 {
                let x = set.at(a + k, c) as f64;
                let y = set.at(t + k, 8 + c) as f64;
                s[c] += x;
                s2[c] += x * x;
                s[8 + c] += y;
                s2[8 + c] += y * y;
            }
        }
        n += w as f64;
    }
    let mean: Vec<f64> = s.iter().map(|v| v / n.max(1.0)).collect();
    let std: Vec<f64> = (0..16)
        .map(|c| (s2[c] / n.max(1.0) - mean[c] * mean[c]).max(0.0).sqrt().max(1e-6))
        .collect();
    if on {
        Normalisation {
            input_mean: mean[..8].to_vec(),
            input_std: std[..8].to_vec(),
            target_mean: mean[8..].to_vec(),
            target_std: std[8..].to_vec(),
        }
    } else {
        Normalisation {
            input_mean: vec![0.0; 8],
            input_std: vec![1.0; 8],
            target_mean: vec![0.0; 8],
            target_std: vec![1.0; 8],
        }
    }
}

/// Raw (B, 50, 8) inputs and targets of windows `idx`.
pub fn raw_batch(set: &WindowSet, idx: &[usize]) -> (Tensor, Tensor) {
    let w = set.params.window;
    let mut x = Vec::with_capacity(idx.len() * w * 8);
    let mut y = Vec::with_capacity(idx.len() * w * 8);
    for &i in idx {
        let (a, t) = (set.window_end_row[i] + 1 - w, set.target_start(i));
        for k in 0..w {
            for c in 0..8 {
                x.push(set.at(a + k, c));
                y.push(set.at(t + k, 8 + c));
            }
        }
    }
    let shape = [idx.len() as i64, w as i64, 8];
    (
        Tensor::from_slice(&x).view(shape),
        Tensor::from_slice(&y).view(shape),
    )
}

/// The (B, P) one-hot of the dyads of windows `idx` among `known` (None without identity).
pub(crate) fn patients_of(set: &WindowSet, idx: &[usize], known: &[u32]) -> Option<Tensor> {
    if known.is_empty() {
        return None;
    }
    let rows: Vec<Option<usize>> = idx
        .iter()
        .map(|&i| known.iter().position(|d| *d == set.window_dyad[i]))
        .collect();
    Some(one_hot(&rows, known.len()))
}

fn vector(v: &[f64], device: Device) -> Tensor {
    Tensor::from_slice(&crate::native::f32s(v)).to_device(device)
}

pub(crate) struct Scales {
    pub(crate) in_mean: Tensor,
    pub(crate) in_std: Tensor,
    pub(crate) out_mean: Tensor,
    pub(crate) out_std: Tensor,
}

impl Scales {
    pub(crate) fn new(n: &Normalisation, device: Device) -> Scales {
        Scales {
            in_mean: vector(&n.input_mean, device),
            in_std: vector(&n.input_std, device),
            out_mean: vector(&n.target_mean, device),
            out_std: vector(&n.target_std, device),
        }
    }
}

fn order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ epoch as u64);
    let mut idx: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        idx.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    idx
}

/// Mean squared error on normalised targets over `idx`, in batches without gradients.
fn loss_on(
    lstm: &GroupedLstm,
    set: &WindowSet,
    idx: &[usize],
    (s, known): (&Scales, &[u32]),
    device: Device,
) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    tch::no_grad(|| {
        for chunk in idx.chunks(1024) {
            let (x, y) = raw_batch(set, chunk);
            let (x, y) = (x.to_device(device), y.to_device(device));
            let who = patients_of(set, chunk, known);
            let p = lstm.forward(&((x - &s.in_mean) / &s.in_std), who.as_ref());
            let e = (p - (y - &s.out_mean) / &s.out_std)
                .pow_tensor_scalar(2)
                .sum(Kind::Double)
                .double_value(&[]);
            sum += e;
            n += chunk.len() * set.params.window * 8;
        }
    });
    sum / n.max(1) as f64
}

/// What takes the steps: libtorch's autograd with our Adam on the variables themselves, or the
/// native engine on its own copy of them, written back after every epoch.
enum Stepper<'a> {
    Libtorch {
        lstm: &'a GroupedLstm,
        adam: Adam,
        scales: Scales,
        device: Device,
    },
    Native(Box<Native>),
}

impl Stepper<'_> {
    /// One step on windows `idx`; the batch's loss.
    fn step(&mut self, set: &WindowSet, idx: &[usize], known: &[u32], lr: f64) -> Result<f64, LstmError> {
        match self {
            Stepper::Libtorch {
                lstm,
                adam,
                scales,
                device,
            } => {
                adam.set_lr(lr);
                let (x, y) = raw_batch(set, idx);
                let (x, y) = (x.to_device(*device), y.to_device(*device));
                let who = patients_of(set, idx, known);
                let pred = lstm.forward(&((x - &scales.in_mean) / &scales.in_std), who.as_ref());
                let loss = pred.mse_loss(&((y - &scales.out_mean) / &scales.out_std), tch::Reduction::Mean);
                adam.backward_step(&loss);
                Ok(loss.double_value(&[]))
            }
            Stepper::Native(n) => n.step(set, idx, lr),
        }
    }

    /// The validation loss, the variables then holding the epoch's weights.
    fn end_epoch(
        &mut self,
        set: &WindowSet,
        validation: &[usize],
        (known, batch_size): (&[u32], usize),
        vars: &[(String, Tensor)],
    ) -> Result<f64, LstmError> {
        match self {
            Stepper::Libtorch {
                lstm, scales, device, ..
            } => Ok(loss_on(lstm, set, validation, (scales, known), *device)),
            Stepper::Native(n) => {
                n.store(vars);
                n.loss(set, validation, batch_size)
            }
        }
    }

    /// Adam's moments (in the variables' order) and step count, for the checkpoint.
    fn adam_state(&self, vars: &[(String, Tensor)]) -> (Vec<Moments>, i64) {
        match self {
            Stepper::Libtorch { adam, .. } => (
                adam.moments
                    .iter()
                    .map(|m| Moments {
                        exp_avg: m.exp_avg.shallow_clone(),
                        exp_avg_sq: m.exp_avg_sq.shallow_clone(),
                    })
                    .collect(),
                adam.steps,
            ),
            Stepper::Native(n) => n.moments(vars),
        }
    }
}

/// What [`train`] reports as it goes.
#[derive(Debug)]
pub enum Progress<'a> {
    /// Training starts after epoch `resumed_after` (0: from the start); `ignored` says why a
    /// checkpoint found in the folder was not used.
    Started {
        resumed_after: usize,
        ignored: Option<String>,
    },
    /// Batch `batch` of `batches` of `epoch` took its step.
    Batch {
        epoch: usize,
        batch: usize,
        batches: usize,
    },
    /// An epoch trained and validated; its checkpoint is written next.
    Epoch(&'a EpochReport),
    /// The checkpoint after `epoch` is on disk.
    Checkpointed { epoch: usize },
}

/// The dyads of windows `idx`, in order.
fn dyads_of(set: &WindowSet, idx: &[usize]) -> Vec<u32> {
    let mut d: Vec<u32> = idx.iter().map(|&i| set.window_dyad[i]).collect();
    d.sort_unstable();
    d.dedup();
    d
}

/// Early stopping: `patience` epochs without a better validation loss.
fn stopped_early(p: &LstmParams, state: &State) -> bool {
    p.patience > 0 && state.epoch > 0 && state.epoch - state.best_epoch >= p.patience
}

/// Trains the eight models of one fold on windows `train`, validating on `validation`.
/// `checkpoints`, when given, is a folder kept across attempts of the same job. `threads`, when
/// given, is what the runner grants as the job runs: the native engine takes each batch on the
/// latest grant (its results are the same on any count); without one, and with libtorch, the
/// fold keeps libtorch's thread count.
pub fn train(
    set: &WindowSet,
    train: &[usize],
    validation: &[usize],
    params: &ValidLstmParams,
    checkpoints: Option<&Path>,
    threads: Option<&Threads>,
    on_progress: &mut dyn FnMut(Progress<'_>),
) -> Result<TrainedLstm, LstmError> {
    let p = params.get();
    if train.is_empty() || validation.is_empty() {
        return Err(LstmError::Data(format!(
            "{} training and {} validation windows: a fold needs both (more dyads or longer sessions)",
            train.len(),
            validation.len()
        )));
    }
    let device = if p.device == "cuda" {
        Device::Cuda(0)
    } else {
        Device::Cpu
    };
    tch::manual_seed(p.seed as i64);
    let norm = normalisation(set, train, p.normalise);
    let scales = Scales::new(&norm, device);
    let known = if p.identity { dyads_of(set, train) } else { vec![] };
    let mut vs = nn::VarStore::new(device);
    let lstm = GroupedLstm::new(&vs.root(), known.len());
    // By name, so the checkpoint and Adam see one order.
    let vars: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .collect::<BTreeMap<_, _>>()
        .into_iter()
        .collect();
    let mut adam = Adam::new(
        vars.iter().map(|(_, v)| v.shallow_clone()).collect(),
        p.learning_rate,
    );
    let mut state = State::fresh();
    let mut best: Vec<Tensor> = vec![];
    let params_json = serde_json::to_string(p).expect("parameters serialise");
    let mut ignored = None;
    if let Some(dir) = checkpoints {
        std::fs::create_dir_all(dir).map_err(|e| LstmError::Io {
            path: dir.into(),
            message: e.to_string(),
        })?;
        match checkpoint::read(dir, &params_json, &vars) {
            Ok(Some(saved)) => {
                tch::no_grad(|| {
                    for ((_, v), w) in vars.iter().zip(&saved.weights) {
                        v.shallow_clone().copy_(w);
                    }
                });
                adam.moments = saved.moments;
                adam.steps = saved.adam_steps;
                best = saved.best;
                state = saved.state;
            }
            Ok(None) => {}
            Err(checkpoint::Ignored(why)) => ignored = Some(why),
        }
        for old in checkpoint::old_files(dir) {
            if old.is_file() {
                std::fs::remove_file(&old).map_err(|e| LstmError::Io {
                    path: old.clone(),
                    message: e.to_string(),
                })?;
            }
        }
    }
    let resumed_after = state.epoch;
    let mut stepper = match p.engine {
        Engine::Libtorch => Stepper::Libtorch {
            lstm: &lstm,
            adam,
            scales,
            device,
        },
        Engine::Native => Stepper::Native(Box::new(Native::new(
            &vars,
            (&adam.moments, adam.steps),
            &known,
            &norm,
            threads.cloned(),
        ))),
    };
    on_progress(Progress::Started {
        resumed_after,
        ignored,
    });
    while state.epoch < p.epochs && !stopped_early(p, &state) {
        let epoch = state.epoch + 1;
        let started = std::time::Instant::now();
        let lr = match p.schedule {
            Schedule::Constant => p.learning_rate,
            Schedule::Cosine => {
                p.learning_rate
                    * 0.5
                    * (1.0 + (std::f64::consts::PI * (epoch - 1) as f64 / p.epochs as f64).cos())
            }
        };
        let ord = order(train.len(), p.seed, epoch);
        let batches = ord.len().div_ceil(p.batch_size);
        let mut sum = 0.0;
        for (b, chunk) in ord.chunks(p.batch_size).enumerate() {
            let idx: Vec<usize> = chunk.iter().map(|&k| train[k]).collect();
            sum += stepper.step(set, &idx, &known, lr)?;
            on_progress(Progress::Batch {
                epoch,
                batch: b + 1,
                batches,
            });
        }
        let validation_loss = stepper.end_epoch(set, validation, (&known, p.batch_size), &vars)?;
        if !validation_loss.is_finite() {
            return Err(LstmError::Data(format!(
                "validation loss is {validation_loss} at epoch {epoch}: lower learning_rate"
            )));
        }
        let report = EpochReport {
            epoch,
            learning_rate: lr,
            train_loss: sum / batches.max(1) as f64,
            validation_loss,
            seconds: started.elapsed().as_secs_f64(),
        };
        on_progress(Progress::Epoch(&report));
        state.history.push(report);
        state.epoch = epoch;
        if validation_loss < state.best_validation_loss {
            state.best_validation_loss = validation_loss;
            state.best_epoch = epoch;
            best = vars.iter().map(|(_, v)| v.detach().copy()).collect();
        }
        if let Some(dir) = checkpoints {
            let (moments, steps) = stepper.adam_state(&vars);
            checkpoint::write(dir, &params_json, &state, &vars, (&moments, steps), &best)?;
            on_progress(Progress::Checkpointed { epoch });
        }
    }
    tch::no_grad(|| {
        for ((_, v), w) in vars.iter().zip(&best) {
            v.shallow_clone().copy_(w);
        }
    });
    vs.freeze();
    Ok(TrainedLstm {
        vs,
        lstm,
        meta: LstmMeta {
            params: p.clone(),
            normalisation: norm,
            epochs_run: state.epoch,
            best_epoch: state.best_epoch,
            best_validation_loss: state.best_validation_loss,
            history: state.history,
            train_windows: train.len(),
            validation_windows: validation.len(),
            resumed_after,
            patients: known,
        },
    })
}
