//! `[closedloop]`: closed-loop trials on the simulated patients (issue 22). Each patient walks
//! a new session (one no model trained on) with each controller on the other side of the
//! springs; the trials are scored against the human therapist's trial of the same session.

use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

/// The longest trial one may ask for, minutes.
pub const MAX_MINUTES: f64 = 60.0;

/// What sits on the other side of the patient's springs in a trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// The simulated human therapist (the reference).
    Human,
    /// The simulator's own noiseless therapist policy, computed from the robot's samples.
    Oracle,
    /// The Synthetic Therapist through the node's logic (window, kernel, guard, horizon).
    St,
    /// No assistance: the exoskeleton renders no spring.
    Transparent,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::Human,
        ControllerKind::Oracle,
        ControllerKind::St,
        ControllerKind::Transparent,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Human => "human",
            ControllerKind::Oracle => "oracle",
            ControllerKind::St => "st",
            ControllerKind::Transparent => "transparent",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopParams {
    /// Length of each patient's trial, minutes.
    #[serde(default = "default_minutes")]
    pub minutes: f64,
    /// The controllers, each run on every patient (`human` is always run: it is the reference).
    #[serde(default = "default_controllers")]
    pub controllers: Vec<ControllerKind>,
    /// The Synthetic Therapist's horizon: samples after the newest input its anchor predicts.
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// The node's compute latency added to the network's, ms (the native kernel's p99 here).
    #[serde(default = "default_latency_ms")]
    pub compute_latency_ms: f64,
    /// The exoskeleton actuators' torque-control bandwidth, Hz: the commanded anchor is
    /// rendered through a first-order low-pass of this cutoff (0 = at once, the ideal
    /// actuator, whose massless joint takes the commanded velocity as its own).
    #[serde(default = "default_bandwidth_hz")]
    pub actuator_bandwidth_hz: f64,
    /// With the bundle's calibration per patient (`package.calibration_method`), where the
    /// calibrate stage fitted one.
    #[serde(default = "default_calibrated")]
    pub calibrated: bool,
    /// Also run the all-dyads Synthetic Therapist on every patient under each fault: NaN
    /// bursts, a stalled input, a 20 ms latency spike (each 10 s into the trial and every 10 s
    /// after), and a deliberately wrong model (every output's sign flipped).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub faults: bool,
}

fn default_minutes() -> f64 {
    2.0
}

fn default_controllers() -> Vec<ControllerKind> {
    ControllerKind::ALL.to_vec()
}

fn default_horizon() -> usize {
    1
}

fn default_latency_ms() -> f64 {
    0.3
}

fn default_bandwidth_hz() -> f64 {
    20.0
}

fn default_calibrated() -> bool {
    true
}

impl Default for ClosedLoopParams {
    fn default() -> Self {
        ClosedLoopParams {
            minutes: default_minutes(),
            controllers: default_controllers(),
            horizon: default_horizon(),
            compute_latency_ms: default_latency_ms(),
            actuator_bandwidth_hz: default_bandwidth_hz(),
            calibrated: default_calibrated(),
            faults: false,
        }
    }
}

impl ClosedLoopParams {
    pub fn check(&self) -> Result<(), ParamError> {
        finite(
            "minutes",
            self.minutes,
            self.minutes >= 0.5 && self.minutes <= MAX_MINUTES,
            "use 0.5 to 60 minutes per patient, e.g. 2",
        )?;
        finite(
            "compute_latency_ms",
            self.compute_latency_ms,
            (0.0..=100.0).contains(&self.compute_latency_ms),
            "use 0 to 100 ms, e.g. 0.3 (the native kernel's p99)",
        )?;
        finite(
            "actuator_bandwidth_hz",
            self.actuator_bandwidth_hz,
            self.actuator_bandwidth_hz == 0.0 || (1.0..=500.0).contains(&self.actuator_bandwidth_hz),
            "use 1 to 500 Hz (exoskeleton joints render torque at 10 to 50 Hz), e.g. 20, or 0 for an ideal actuator",
        )?;
        if self.horizon > 25 {
            return Err(ParamError::new(
                "horizon",
                self.horizon,
                "use 0 to 25 samples (75 ms at 333 Hz), e.g. 1",
            ));
        }
        let mut c = self.controllers.clone();
        c.sort();
        c.dedup();
        if c.is_empty() || c.len() != self.controllers.len() {
            return Err(ParamError::new(
                "controllers",
                format!(
                    "{:?}",
                    self.controllers.iter().map(|c| c.name()).collect::<Vec<_>>()
                ),
                "list each of \"human\", \"oracle\", \"st\", \"transparent\" at most once, at least one",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_values_name_their_key() {
        ClosedLoopParams::default().check().unwrap();
        let bad = |p: ClosedLoopParams| p.check().unwrap_err().key;
        assert_eq!(
            bad(ClosedLoopParams {
                minutes: 0.1,
                ..Default::default()
            }),
            "minutes"
        );
        assert_eq!(
            bad(ClosedLoopParams {
                horizon: 30,
                ..Default::default()
            }),
            "horizon"
        );
        assert_eq!(
            bad(ClosedLoopParams {
                controllers: vec![ControllerKind::St, ControllerKind::St],
                ..Default::default()
            }),
            "controllers"
        );
        let p: ClosedLoopParams = toml::from_str(r#"controllers = ["oracle", "st"]"#).unwrap();
        assert_eq!(p.controllers, [ControllerKind::Oracle, ControllerKind::St]);
        assert_eq!(p.minutes, 2.0);
    }
}
