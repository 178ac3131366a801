//! `[segment]`: heel strikes and strides.

use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

/// Where heel strikes come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StrikeSource {
    /// The foot plate when the recording has one (foot states not constant), else kinematics.
    Auto,
    FootSensor,
    Kinematics,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentParams {
    #[serde(default = "default_source")]
    pub heel_strikes: StrikeSource,
    /// Contacts shorter than this are touches, not steps.
    #[serde(default = "default_tenth")]
    pub min_contact_s: f64,
    /// Swings shorter than this inside a contact are bounce.
    #[serde(default = "default_tenth")]
    pub min_swing_s: f64,
    /// Strides outside this range (a missed strike, a stop) are not strides.
    #[serde(default = "default_min_stride")]
    pub min_stride_s: f64,
    #[serde(default = "default_max_stride")]
    pub max_stride_s: f64,
}

fn default_source() -> StrikeSource {
    StrikeSource::Auto
}
fn default_tenth() -> f64 {
    0.1
}
fn default_min_stride() -> f64 {
    0.5
}
fn default_max_stride() -> f64 {
    4.0
}

impl Default for SegmentParams {
    fn default() -> Self {
        SegmentParams {
            heel_strikes: default_source(),
            min_contact_s: default_tenth(),
            min_swing_s: default_tenth(),
            min_stride_s: default_min_stride(),
            max_stride_s: default_max_stride(),
        }
    }
}

impl SegmentParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let below_one = "use 0 to under 1 s (0.1 is typical)";
        let c = self.min_contact_s;
        finite("min_contact_s", c, (0.0..1.0).contains(&c), below_one)?;
        let s = self.min_swing_s;
        finite("min_swing_s", s, (0.0..1.0).contains(&s), below_one)?;
        let lo = self.min_stride_s;
        finite(
            "min_stride_s",
            lo,
            (0.05..=10.0).contains(&lo),
            "use 0.05..=10 s (0.5 s)",
        )?;
        let hi = self.max_stride_s;
        finite("max_stride_s", hi, hi <= 20.0, "use at most 20 s (4 s)")?;
        finite(
            "max_stride_s",
            hi,
            hi > lo,
            "use a duration above min_stride_s (4 s)",
        )
    }
}
