//! What a job process (`dyad job SPEC.json`) is told, and what it says back.

use crate::plan::Stage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JobSpec {
    pub name: String,
    pub stage: Stage,
    pub params: serde_json::Value,
    /// Input name -> folder (an artifact of an upstream job, or a raw folder).
    pub inputs: BTreeMap<String, PathBuf>,
    /// Empty folder the job writes its outputs into.
    pub output: PathBuf,
    /// Folder kept across attempts of the same job (checkpoints), removed once it succeeds.
    #[serde(default)]
    pub scratch: Option<PathBuf>,
}

/// What a job says back: the stage contract's metric and progress lines.
pub use dyad_stage::{Metric, Progress};

impl JobSpec {
    /// The folders the stage function works in.
    pub fn folders(&self) -> dyad_stage::Folders {
        dyad_stage::Folders {
            job: self.name.clone(),
            inputs: self.inputs.clone(),
            output: self.output.clone(),
            scratch: self.scratch.clone(),
        }
    }
}
