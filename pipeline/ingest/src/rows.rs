//! Checks shared by every source format: time must increase; a row with the same time as the
//! previous one is a duplicate and is dropped.

use crate::error::IngestError;
use std::path::Path;

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RowStats {
    pub rows_read: u64,
    pub rows_kept: u64,
    pub duplicates_dropped: u64,
    pub first_time_s: Option<f64>,
    pub last_time_s: Option<f64>,
}

impl RowStats {
    /// Decides whether a row with time `t` (on `line`) is kept.
    pub fn accept(&mut self, file: &Path, line: u64, t: f64) -> Result<bool, IngestError> {
        self.rows_read += 1;
        if let Some(prev) = self.last_time_s {
            if t == prev {
                self.duplicates_dropped += 1;
                return Ok(false);
            }
            if t < prev {
                return Err(IngestError::TimeBackwards {
                    file: file.into(),
                    line,
                    time: t,
                    previous: prev,
                });
            }
        }
        self.first_time_s.get_or_insert(t);
        self.last_time_s = Some(t);
        self.rows_kept += 1;
        Ok(true)
    }

    /// Mean sample rate over kept rows.
    pub fn rate_hz(&self) -> Option<f64> {
        match (self.first_time_s, self.last_time_s) {
            (Some(a), Some(b)) if b > a && self.rows_kept > 1 => Some((self.rows_kept - 1) as f64 / (b - a)),
            _ => None,
        }
    }
}
