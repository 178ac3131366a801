//! The stages' JSON reports, written beside their tables.

use crate::error::StridesError;
use std::path::Path;

pub fn write_report(path: &Path, report: &impl serde::Serialize) -> Result<(), StridesError> {
    dyad_files::write(
        path,
        &serde_json::to_vec_pretty(report).expect("report serialises"),
    )
    .map_err(|e| StridesError::Write {
        path: path.into(),
        message: e.to_string(),
    })
}
