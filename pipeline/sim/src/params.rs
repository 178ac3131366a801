//! Simulation parameters: plain [`SimParams`] in, [`ValidSimParams`] out of
//! [`SimParams::validate`], which is the only way to get something [`crate::simulate`] accepts.

use crate::error::SimError;
use serde::Serialize;

/// Which files to write per session.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputFormat {
    /// One CORC CSV per exoskeleton (the default).
    Csv,
    /// One ROS 2 MCAP per session holding both exoskeletons.
    Mcap,
    /// Both of the above.
    Both,
}

impl std::str::FromStr for OutputFormat {
    type Err = String;

    /// `csv`, `mcap` or `both`, as the command line spells them.
    fn from_str(s: &str) -> Result<OutputFormat, String> {
        match s {
            "csv" => Ok(OutputFormat::Csv),
            "mcap" => Ok(OutputFormat::Mcap),
            "both" => Ok(OutputFormat::Both),
            other => Err(format!("{other:?}: use csv, mcap or both")),
        }
    }
}

impl OutputFormat {
    pub fn csv(self) -> bool {
        matches!(self, OutputFormat::Csv | OutputFormat::Both)
    }
    pub fn mcap(self) -> bool {
        matches!(self, OutputFormat::Mcap | OutputFormat::Both)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimParams {
    /// Number of therapist–patient dyads.
    pub dyads: i64,
    /// Sessions per dyad.
    pub sessions: i64,
    /// Length of each session's logs, in minutes.
    pub minutes: f64,
    pub seed: u64,
    pub format: OutputFormat,
    /// One therapist for every dyad (the default, as in the paper) or one per dyad.
    pub therapist: TherapistMode,
}

pub use dyad_params::simulate::TherapistMode;

impl Default for SimParams {
    /// The paper's dataset size: 8 dyads × 3 sessions × 10 minutes.
    fn default() -> Self {
        SimParams {
            dyads: 8,
            sessions: 3,
            minutes: 10.0,
            seed: 7,
            format: OutputFormat::Csv,
            therapist: TherapistMode::Shared,
        }
    }
}

/// Parameters that passed [`SimParams::validate`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ValidSimParams {
    pub dyads: u32,
    pub sessions: u32,
    pub minutes: f64,
    pub seed: u64,
    pub format: OutputFormat,
    pub therapist: TherapistMode,
}

pub use dyad_formats::PAPER_DYAD_IDS;

impl SimParams {
    pub fn validate(&self) -> Result<ValidSimParams, SimError> {
        // The ranges `[dataset.simulate]` of an experiment is checked against too.
        dyad_params::simulate::check_size(self.dyads, self.sessions, self.minutes).map_err(|e| {
            SimError::InvalidParam {
                field: e.key,
                value: e.value,
                fix: e.fix,
            }
        })?;
        Ok(ValidSimParams {
            dyads: self.dyads as u32,
            sessions: self.sessions as u32,
            minutes: self.minutes,
            seed: self.seed,
            format: self.format,
            therapist: self.therapist,
        })
    }
}

impl ValidSimParams {
    pub fn dyad_ids(&self) -> Vec<u32> {
        dyad_formats::dyad_ids(self.dyads as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_out_of_range_and_names_the_field() {
        let cases = [
            SimParams {
                dyads: 0,
                ..Default::default()
            },
            SimParams {
                sessions: -1,
                ..Default::default()
            },
            SimParams {
                minutes: -2.0,
                ..Default::default()
            },
            SimParams {
                minutes: f64::NAN,
                ..Default::default()
            },
        ];
        for (p, field) in cases.iter().zip(["dyads", "sessions", "minutes", "minutes"]) {
            let err = p.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }

    #[test]
    fn dyad_ids_follow_the_paper() {
        let p = SimParams {
            dyads: 10,
            ..Default::default()
        }
        .validate()
        .unwrap();
        assert_eq!(p.dyad_ids(), vec![1, 2, 3, 6, 9, 11, 12, 13, 14, 15]);
    }
}
