//! `[sync]`: patient and therapist on one uniform grid.

use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyncParams {
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    #[serde(default = "default_gap")]
    pub max_gap_ms: f64,
    #[serde(default = "default_episode")]
    pub min_episode_s: f64,
}

fn default_rate() -> f64 {
    333.0
}
fn default_gap() -> f64 {
    10.0
}
fn default_episode() -> f64 {
    2.0
}

impl Default for SyncParams {
    fn default() -> Self {
        SyncParams {
            rate_hz: default_rate(),
            max_gap_ms: default_gap(),
            min_episode_s: default_episode(),
        }
    }
}

impl SyncParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let r = self.rate_hz;
        finite(
            "rate_hz",
            r,
            (10.0..=2000.0).contains(&r),
            "use 10..=2000 (the logs are ~333 Hz)",
        )?;
        let g = self.max_gap_ms;
        finite("max_gap_ms", g, (1.0..=1000.0).contains(&g), "use 1..=1000")?;
        let e = self.min_episode_s;
        finite("min_episode_s", e, (0.0..=600.0).contains(&e), "use 0..=600")
    }
}
