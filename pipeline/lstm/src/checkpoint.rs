//! A fold's checkpoint: everything the next epoch reads, in one safetensors file written
//! crash-safely (`dyad_files::write_with`: temporary, fsync, rename), so a reader finds the
//! whole state after one epoch or the state after the one before, never a mix. It holds the
//! weights after the epoch, Adam's moments and step count, the best epoch's weights, the
//! per-epoch history (as f64 tensors: a float read back from JSON need not be the same f64)
//! and the rest of the state as JSON in a u8 tensor. Anything missing, malformed or of other
//! parameters makes [`read`] say why, and the fold starts over; nothing is half-loaded.
//! What the next epoch reads that is not here is recomputed exactly: the normalisation (from
//! the data), the batch order (from the seed and the epoch) and the learning rate (from the
//! schedule and the epoch). Nothing after initialisation draws from torch's random generator.

use crate::adam::Moments;
use crate::params::LstmError;
use crate::train::EpochReport;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

pub const FILE: &str = "checkpoint.safetensors";
/// Raised when the file's layout changes; a checkpoint of another format starts the fold over.
const FORMAT: u32 = 1;

/// Training progress after `epoch` finished epochs.
#[derive(Clone, Debug)]
pub struct State {
    pub epoch: usize,
    pub best_epoch: usize,
    pub best_validation_loss: f64,
    pub history: Vec<EpochReport>,
}

impl State {
    pub fn fresh() -> State {
        State {
            epoch: 0,
            best_epoch: 0,
            best_validation_loss: f64::INFINITY,
            history: vec![],
        }
    }
}

/// The JSON part: integers and the parameters as text, compared as text.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: u32,
    params: String,
    epoch: usize,
    best_epoch: usize,
    adam_steps: i64,
}

/// A checkpoint read back whole.
pub struct Saved {
    pub state: State,
    /// In the order of the variables [`read`] was given.
    pub weights: Vec<Tensor>,
    pub best: Vec<Tensor>,
    pub moments: Vec<Moments>,
    pub adam_steps: i64,
}

/// Writes `dir/checkpoint.safetensors`, replacing the previous one in one rename.
/// `vars` are the model's variables by name, `moments` Adam's for each and `best` the best
/// epoch's copies, in that order.
pub fn write(
    dir: &Path,
    params: &str,
    state: &State,
    vars: &[(String, Tensor)],
    (moments, adam_steps): (&[Moments], i64),
    best: &[Tensor],
) -> Result<(), LstmError> {
    let header = Header {
        format: FORMAT,
        params: params.into(),
        epoch: state.epoch,
        best_epoch: state.best_epoch,
        adam_steps,
    };
    let json = serde_json::to_vec(&header).expect("checkpoint header serialises");
    let mut tensors: Vec<(String, Tensor)> = vec![
        ("state.json".into(), Tensor::from_slice(&json)),
        ("history".into(), history_tensor(&state.history)),
        (
            "best_validation_loss".into(),
            Tensor::from_slice(&[state.best_validation_loss]),
        ),
    ];
    for (((name, w), m), b) in vars.iter().zip(moments).zip(best) {
        tensors.push((format!("weights/{name}"), w.detach()));
        tensors.push((format!("exp_avg/{name}"), m.exp_avg.shallow_clone()));
        tensors.push((format!("exp_avg_sq/{name}"), m.exp_avg_sq.shallow_clone()));
        tensors.push((format!("best/{name}"), b.shallow_clone()));
    }
    let path = dir.join(FILE);
    dyad_files::write_with(
        &path,
        |tmp| Tensor::write_safetensors(&tensors, tmp),
        tch::TchError::from,
    )
    .map_err(|e| LstmError::Io {
        path: path.clone(),
        message: e.to_string(),
    })
}

/// (epochs, 4): learning rate, train loss, validation loss, seconds.
fn history_tensor(history: &[EpochReport]) -> Tensor {
    let flat: Vec<f64> = history
        .iter()
        .flat_map(|e| [e.learning_rate, e.train_loss, e.validation_loss, e.seconds])
        .collect();
    Tensor::from_slice(&flat).view([history.len() as i64, 4])
}

/// Why a checkpoint was not used.
pub struct Ignored(pub String);

/// Reads `dir/checkpoint.safetensors` if it is a whole checkpoint of `params` for variables
/// shaped like `vars`; `Ok(None)` when there is none.
pub fn read(dir: &Path, params: &str, vars: &[(String, Tensor)]) -> Result<Option<Saved>, Ignored> {
    let path = dir.join(FILE);
    if !path.exists() {
        return Ok(None);
    }
    let why = |what: String| Ignored(format!("{}: {what}; the fold starts over", path.display()));
    let tensors: BTreeMap<String, Tensor> = Tensor::read_safetensors(&path)
        .map_err(|e| why(format!("not a readable checkpoint ({e})")))?
        .into_iter()
        .collect();
    let get = |name: &str, kind: Kind, shape: &[i64]| -> Result<&Tensor, Ignored> {
        match tensors.get(name) {
            Some(t) if t.kind() == kind && t.size() == shape => Ok(t),
            Some(t) => Err(why(format!(
                "{name} is {:?} {:?}, expected {kind:?} {shape:?}",
                t.kind(),
                t.size()
            ))),
            None => Err(why(format!("no tensor {name}"))),
        }
    };
    let json = tensors
        .get("state.json")
        .ok_or_else(|| why("no state.json".into()))?;
    let json = Vec::<u8>::try_from(json).map_err(|e| why(format!("state.json: {e}")))?;
    let header: Header = serde_json::from_slice(&json).map_err(|e| why(format!("state.json: {e}")))?;
    if header.format != FORMAT {
        return Err(why(format!(
            "format {}, this build reads {FORMAT}",
            header.format
        )));
    }
    if header.params != params {
        return Err(why(format!("written for other parameters: {}", header.params)));
    }
    if header.epoch == 0 || header.best_epoch == 0 || header.best_epoch > header.epoch {
        return Err(why(format!(
            "epoch {} with best epoch {}",
            header.epoch, header.best_epoch
        )));
    }
    let epochs = header.epoch as i64;
    let rows: Vec<f64> = Vec::try_from(get("history", Kind::Double, &[epochs, 4])?.flatten(0, -1))
        .map_err(|e| why(format!("history: {e}")))?;
    let best_validation_loss = get("best_validation_loss", Kind::Double, &[1])?.double_value(&[0]);
    let history = rows
        .chunks(4)
        .enumerate()
        .map(|(i, r)| EpochReport {
            epoch: i + 1,
            learning_rate: r[0],
            train_loss: r[1],
            validation_loss: r[2],
            seconds: r[3],
        })
        .collect();
    let (mut weights, mut best, mut moments) = (vec![], vec![], vec![]);
    for (name, v) in vars {
        let (kind, shape) = (v.kind(), v.size());
        let device = v.device();
        let take = |prefix: &str| -> Result<Tensor, Ignored> {
            Ok(get(&format!("{prefix}/{name}"), kind, &shape)?.to_device(device))
        };
        weights.push(take("weights")?);
        best.push(take("best")?);
        moments.push(Moments {
            exp_avg: take("exp_avg")?,
            exp_avg_sq: take("exp_avg_sq")?,
        });
    }
    Ok(Some(Saved {
        state: State {
            epoch: header.epoch,
            best_epoch: header.best_epoch,
            best_validation_loss,
            history,
        },
        weights,
        best,
        moments,
        adam_steps: header.adam_steps,
    }))
}

/// The checkpoint files of the format before this one (weights and JSON written one after the
/// other, Adam's state not kept): never read, removed so a folder holds one checkpoint.
pub fn old_files(dir: &Path) -> [PathBuf; 3] {
    ["checkpoint.json", "last.safetensors", "best.safetensors"].map(|n| dir.join(n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adam::Adam;
    use tch::Device;

    fn vars() -> Vec<(String, Tensor)> {
        vec![
            (
                "a".into(),
                Tensor::arange(6, (Kind::Float, Device::Cpu)).view([2, 3]) / 3.0,
            ),
            ("b".into(), Tensor::from_slice(&[1.5f32, -2.0])),
        ]
    }

    fn adam(vars: &[(String, Tensor)]) -> Adam {
        let mut adam = Adam::new(vars.iter().map(|(_, v)| v.shallow_clone()).collect(), 1e-3);
        for (m, (_, v)) in adam.moments.iter_mut().zip(vars) {
            m.exp_avg = v * 0.1;
            m.exp_avg_sq = v * v / 7.0;
        }
        adam.steps = 17;
        adam
    }

    fn state() -> State {
        let report = |epoch: usize, v: f64| EpochReport {
            epoch,
            learning_rate: 0.1 + 0.2,
            train_loss: 1.0 / 3.0,
            validation_loss: v,
            seconds: 0.123456789,
        };
        State {
            epoch: 2,
            best_epoch: 1,
            best_validation_loss: 2f64.sqrt() / 7.0,
            history: vec![report(1, 2f64.sqrt() / 7.0), report(2, std::f64::consts::E)],
        }
    }

    fn bits(t: &Tensor) -> Vec<u32> {
        Vec::<f32>::try_from(t.flatten(0, -1))
            .unwrap()
            .into_iter()
            .map(f32::to_bits)
            .collect()
    }

    #[test]
    fn a_checkpoint_reads_back_whole_and_exact() {
        let dir = tempfile::tempdir().unwrap();
        let (v, s) = (vars(), state());
        let a = adam(&v);
        let best: Vec<Tensor> = v.iter().map(|(_, t)| t * 2.0).collect();
        write(dir.path(), "{\"p\":1}", &s, &v, (&a.moments, a.steps), &best).unwrap();
        let r = read(dir.path(), "{\"p\":1}", &v).ok().unwrap().unwrap();
        assert_eq!((r.state.epoch, r.state.best_epoch, r.adam_steps), (2, 1, 17));
        assert_eq!(
            r.state.best_validation_loss.to_bits(),
            s.best_validation_loss.to_bits()
        );
        for (x, y) in r.state.history.iter().zip(&s.history) {
            let f = |e: &EpochReport| {
                (
                    e.epoch,
                    [e.learning_rate, e.train_loss, e.validation_loss, e.seconds].map(f64::to_bits),
                )
            };
            assert_eq!(f(x), f(y));
        }
        for (i, (_, t)) in v.iter().enumerate() {
            assert_eq!(bits(&r.weights[i]), bits(t));
            assert_eq!(bits(&r.best[i]), bits(&best[i]));
            assert_eq!(bits(&r.moments[i].exp_avg), bits(&a.moments[i].exp_avg));
            assert_eq!(bits(&r.moments[i].exp_avg_sq), bits(&a.moments[i].exp_avg_sq));
        }
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, [FILE], "one file, no temporary left");
    }

    #[test]
    fn a_cut_foreign_or_mismatched_checkpoint_is_ignored_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let (v, s) = (vars(), state());
        assert!(
            matches!(read(dir.path(), "{}", &v), Ok(None)),
            "no file: nothing to resume"
        );
        let a = adam(&v);
        let best: Vec<Tensor> = v.iter().map(|(_, t)| t.copy()).collect();
        write(dir.path(), "{\"p\":1}", &s, &v, (&a.moments, a.steps), &best).unwrap();
        let why = |params: &str, vars: &[(String, Tensor)]| match read(dir.path(), params, vars) {
            Err(Ignored(w)) => w,
            Ok(_) => panic!("read"),
        };
        assert!(why("{\"p\":2}", &v).contains("other parameters"));
        let mut other = vars();
        other[1].1 = Tensor::from_slice(&[1f32, 2.0, 3.0]);
        let w = why("{\"p\":1}", &other);
        assert!(w.contains("weights/b") && w.contains("[3]"), "{w}");
        let mut more = vars();
        more.push(("c".into(), Tensor::from_slice(&[1f32])));
        assert!(why("{\"p\":1}", &more).contains("no tensor weights/c"));
        let path = dir.path().join(FILE);
        let bytes = std::fs::read(&path).unwrap();
        for cut in [bytes.len() - 1, bytes.len() / 2, 7] {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let w = why("{\"p\":1}", &v);
            assert!(w.contains("not a readable checkpoint") && w.contains(FILE), "{w}");
        }
    }
}
