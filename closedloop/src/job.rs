//! What the planner gives the stage: the `[closedloop]` table, the simulated dataset it
//! trials (`[dataset.simulate]`), the experiment's dyads in order (PTk is the k-th), and the
//! calibration the bundle would carry (`[package] calibration_method`, `calibration_seconds`).

use crate::ClosedLoopError;
use dyad_params::calibrate::CalibrationMethod;
use dyad_params::closedloop::ClosedLoopParams;
use dyad_params::simulate::SimulateDataset;
use dyad_params::Valid;
use serde::Deserialize;

#[derive(Clone, Debug, PartialEq)]
pub struct ClosedLoopJob {
    pub params: Valid<ClosedLoopParams>,
    pub simulate: Valid<SimulateDataset>,
    pub dyads: Vec<u32>,
    pub calibration_method: CalibrationMethod,
    pub calibration_seconds: f64,
}

/// Unknown keys fall into `table`, which refuses them naming the key.
#[derive(Deserialize)]
struct Planned {
    simulate: SimulateDataset,
    dyads: Vec<u32>,
    calibration_method: CalibrationMethod,
    calibration_seconds: f64,
    #[serde(flatten)]
    table: serde_json::Map<String, serde_json::Value>,
}

impl ClosedLoopJob {
    /// `{"simulate": {..}, "dyads": [..], "calibration_method": .., "calibration_seconds": ..,
    /// <the [closedloop] table>}` → the checked job.
    pub fn validate(params: serde_json::Value) -> Result<ClosedLoopJob, ClosedLoopError> {
        let p: Planned = serde_json::from_value(params).map_err(|e| ClosedLoopError::Job(e.to_string()))?;
        let table: ClosedLoopParams = serde_json::from_value(serde_json::Value::Object(p.table))
            .map_err(|e| ClosedLoopError::Job(e.to_string()))?;
        Ok(ClosedLoopJob {
            params: table.validate()?,
            simulate: p.simulate.validate()?,
            dyads: p.dyads,
            calibration_method: p.calibration_method,
            calibration_seconds: p.calibration_seconds,
        })
    }
}
