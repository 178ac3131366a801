//! What the planner gives the stage: the `[calibrate]` table and the experiment's dyads in
//! order (which name the folds: PTk is the k-th).

use crate::CalibrateError;
use dyad_params::calibrate::CalibrateParams;
use dyad_params::Valid;

#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateJob {
    pub params: Valid<CalibrateParams>,
    pub dyads: Vec<u32>,
}

impl CalibrateJob {
    /// `{"dyads": [...], <the [calibrate] table>}` → the checked job.
    pub fn validate(params: serde_json::Value) -> Result<CalibrateJob, CalibrateError> {
        let mut o = match params {
            serde_json::Value::Object(o) => o,
            other => return Err(CalibrateError::Job(format!("an object, not {other}"))),
        };
        let dyads: Vec<u32> = o
            .remove("dyads")
            .map(serde_json::from_value)
            .transpose()
            .map_err(|e| CalibrateError::Job(format!("`dyads`: {e}")))?
            .ok_or_else(|| CalibrateError::Job("`dyads` is missing (the planner adds it)".into()))?;
        let table: CalibrateParams = serde_json::from_value(serde_json::Value::Object(o))
            .map_err(|e| CalibrateError::Job(e.to_string()))?;
        Ok(CalibrateJob {
            params: table.validate()?,
            dyads,
        })
    }

    /// The longest span asked for, seconds.
    pub fn longest_s(&self) -> f64 {
        self.params.seconds.iter().copied().fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_job_takes_the_table_and_the_dyads_and_refuses_what_the_table_refuses() {
        let j = CalibrateJob::validate(serde_json::json!({"dyads": [1, 2], "seconds": [0, 60, 30]})).unwrap();
        assert_eq!(j.dyads, [1, 2]);
        assert_eq!(j.longest_s(), 60.0);
        assert_eq!(j.params.methods.len(), 3, "every method by default");
        let e = CalibrateJob::validate(serde_json::json!({"dyads": [1], "seconds": [-1]})).unwrap_err();
        assert!(e.to_string().contains("`seconds` = -1"), "{e}");
        let e = CalibrateJob::validate(serde_json::json!({"dyads": [1], "methods": ["scale"]})).unwrap_err();
        assert!(e.to_string().contains("scale"), "{e}");
        let e = CalibrateJob::validate(
            serde_json::json!({"dyads": [1], "methods": ["heads", "offset", "heads"]}),
        )
        .unwrap_err();
        assert!(e.to_string().contains("list each method once"), "{e}");
        let e = CalibrateJob::validate(serde_json::json!({"dyads": [1], "heads": true})).unwrap_err();
        assert!(e.to_string().contains("heads"), "{e}");
        let e = CalibrateJob::validate(serde_json::json!({"seconds": [0]})).unwrap_err();
        assert!(e.to_string().contains("`dyads` is missing"), "{e}");
    }
}
