//! Typed columns of a Parquet table read with polars, with errors that name the file, the
//! column and the stage to re-run.

use crate::error::StridesError;
use polars::prelude::*;
use std::path::Path;

pub struct Columns<'a> {
    pub df: DataFrame,
    path: &'a Path,
    /// The stage that writes this table, named in "column missing" errors.
    stage: &'static str,
}

impl<'a> Columns<'a> {
    pub fn read(path: &'a Path, what: &str, stage: &'static str) -> Result<Columns<'a>, StridesError> {
        let file = std::fs::File::open(path).map_err(|source| StridesError::Read {
            path: path.into(),
            source,
        })?;
        let df = ParquetReader::new(file)
            .finish()
            .map_err(|e| StridesError::Input {
                path: path.into(),
                message: format!("not a readable {what}: {e}"),
            })?;
        Ok(Columns { df, path, stage })
    }

    pub fn bad(&self, message: String) -> StridesError {
        StridesError::Input {
            path: self.path.into(),
            message,
        }
    }

    pub fn column(&self, n: &str) -> Result<&Column, StridesError> {
        self.df.column(n).map_err(|_| {
            self.bad(format!(
                "column `{n}` is missing; re-run the {} stage",
                self.stage
            ))
        })
    }

    pub fn f64s(&self, n: &str) -> Result<Vec<f64>, StridesError> {
        Ok(self
            .column(n)?
            .f64()
            .map_err(|e| self.bad(format!("{n}: {e}")))?
            .iter()
            .map(|v| v.unwrap_or(f64::NAN))
            .collect())
    }

    pub fn u32s(&self, n: &str) -> Result<Vec<u32>, StridesError> {
        Ok(self
            .column(n)?
            .u32()
            .map_err(|e| self.bad(format!("{n}: {e}")))?
            .iter()
            .map(|v| v.unwrap_or(0))
            .collect())
    }

    pub fn u64s(&self, n: &str) -> Result<Vec<u64>, StridesError> {
        Ok(self
            .column(n)?
            .u64()
            .map_err(|e| self.bad(format!("{n}: {e}")))?
            .iter()
            .map(|v| v.unwrap_or(0))
            .collect())
    }

    pub fn strs(&self, n: &str) -> Result<Vec<String>, StridesError> {
        Ok(self
            .column(n)?
            .str()
            .map_err(|e| self.bad(format!("{n}: {e}")))?
            .iter()
            .map(|v| v.unwrap_or("").to_string())
            .collect())
    }

    pub fn u8s(&self, n: &str) -> Result<Vec<u8>, StridesError> {
        Ok(self
            .column(n)?
            .u8()
            .map_err(|e| self.bad(format!("{n}: {e}")))?
            .iter()
            .map(|v| v.unwrap_or(0))
            .collect())
    }
}
