//! What a stage says back, as the JSON lines a job process prints on stdout and the runner
//! reads: `{"metric": {...}}` and `{"progress": {...}}`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One metric: a value under a key, an optional step (an epoch) and sorted labels.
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

    pub fn at_step(mut self, step: i64) -> Metric {
        self.step = Some(step);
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

/// How far a stage is: `{"progress": {"done": 3, "total": 8, "unit": "sessions"}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub done: u64,
    pub total: u64,
    #[serde(default)]
    pub unit: String,
}

impl Progress {
    pub fn line(&self) -> String {
        serde_json::json!({ "progress": self }).to_string()
    }

    pub fn parse(line: &str) -> Option<Progress> {
        let v: serde_json::Value = serde_json::from_str(line).ok()?;
        serde_json::from_value(v.get("progress")?.clone()).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metric_and_progress_lines_round_trip_and_other_lines_are_neither() {
        let m = Metric::new("rmse", 1.5).label("fold", 3).at_step(2);
        assert_eq!(Metric::parse(&m.line()), Some(m.clone()));
        assert_eq!(Progress::parse(&m.line()), None);
        let p = Progress {
            done: 2,
            total: 9,
            unit: "epochs".into(),
        };
        assert_eq!(Progress::parse(&p.line()), Some(p.clone()));
        assert_eq!(Metric::parse(&p.line()), None);
        assert_eq!(Metric::parse("simulated 8 dyads"), None);
    }

    #[test]
    fn a_metric_without_step_or_labels_prints_neither() {
        assert_eq!(
            Metric::new("pairs", 3.0).line(),
            r#"{"metric":{"key":"pairs","value":3.0}}"#
        );
    }
}
