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
}

/// One metric line a job prints on stdout: `{"metric": {...}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metric {
    pub key: String,
    pub value: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step: Option<i64>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub labels: BTreeMap<String, String>,
}

impl Metric {
    pub fn new(key: &str, value: f64) -> Metric {
        Metric {
            key: key.into(),
            value,
            step: None,
            labels: BTreeMap::new(),
        }
    }

    pub fn label(mut self, k: &str, v: impl ToString) -> Metric {
        self.labels.insert(k.into(), v.to_string());
        self
    }

    /// The line a job prints.
    pub fn line(&self) -> String {
        serde_json::json!({ "metric": self }).to_string()
    }

    /// Parses a job's stdout line; other lines are not metrics.
    pub fn parse(line: &str) -> Option<Metric> {
        let v: serde_json::Value = serde_json::from_str(line).ok()?;
        serde_json::from_value(v.get("metric")?.clone()).ok()
    }
}
