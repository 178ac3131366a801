//! `[windows]`: Synthetic Therapist windows (the paper: 50 samples, shift 10, targets
//! t-24..t+25).

use crate::error::ParamError;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowParams {
    /// Input samples ending at t (the paper: 50, i.e. 150 ms).
    #[serde(default = "default_window")]
    pub window: usize,
    /// Samples between consecutive windows (the paper: 10).
    #[serde(default = "default_shift")]
    pub shift: usize,
    /// First target sample relative to t (the paper's future model: −24).
    #[serde(default = "default_target_offset")]
    pub target_offset: i64,
}

fn default_window() -> usize {
    50
}
fn default_shift() -> usize {
    10
}
fn default_target_offset() -> i64 {
    -24
}

impl Default for WindowParams {
    fn default() -> Self {
        WindowParams {
            window: default_window(),
            shift: default_shift(),
            target_offset: default_target_offset(),
        }
    }
}

impl WindowParams {
    pub fn check(&self) -> Result<(), ParamError> {
        if !(2..=1000).contains(&self.window) {
            return Err(ParamError::new(
                "window",
                self.window,
                "use 2..=1000 samples (the paper: 50)",
            ));
        }
        if !(1..=1000).contains(&self.shift) {
            return Err(ParamError::new(
                "shift",
                self.shift,
                "use 1..=1000 samples (the paper: 10)",
            ));
        }
        if self.target_offset < 1 - self.window as i64 || self.target_offset > 100 {
            return Err(ParamError::new(
                "target_offset",
                self.target_offset,
                "use -(window - 1)..=100 (the paper: -24, i.e. targets t-24..t+25)",
            ));
        }
        Ok(())
    }

    /// Samples after t a window needs (the last target sample).
    pub fn lookahead(&self) -> i64 {
        self.target_offset + self.window as i64 - 1
    }
}
