//! One ingested stream loaded as plain columns (NaN where the source lacked a field).

use crate::error::IngestError;
use crate::schema::{Kind, FIELDS};
use polars::prelude::*;
use std::path::Path;

pub struct Stream {
    /// Columns in [`FIELDS`] order.
    pub cols: Vec<Vec<f64>>,
}

impl Stream {
    pub fn read(path: &Path) -> Result<Stream, IngestError> {
        let bad = |m: String| IngestError::Input {
            path: path.into(),
            message: m,
        };
        let file = std::fs::File::open(path).map_err(|source| IngestError::Read {
            path: path.into(),
            source,
        })?;
        let df = ParquetReader::new(file)
            .finish()
            .map_err(|e| bad(format!("not a readable Parquet stream: {e}")))?;
        let mut cols = Vec::with_capacity(FIELDS.len());
        for f in FIELDS {
            let c = df
                .column(f.name)
                .map_err(|_| bad(format!("column `{}` is missing; re-run dyad ingest", f.name)))?;
            let values: Vec<f64> = match f.kind {
                Kind::F64 => c
                    .f64()
                    .map_err(|e| bad(e.to_string()))?
                    .iter()
                    .map(|v| v.unwrap_or(f64::NAN))
                    .collect(),
                Kind::U8 => c
                    .u8()
                    .map_err(|e| bad(e.to_string()))?
                    .iter()
                    .map(|v| v.map_or(f64::NAN, f64::from))
                    .collect(),
            };
            cols.push(values);
        }
        if cols[0].len() < 2 {
            return Err(bad("fewer than two rows".into()));
        }
        Ok(Stream { cols })
    }

    pub fn time(&self) -> &[f64] {
        &self.cols[0]
    }

    pub fn col(&self, name: &str) -> &[f64] {
        &self.cols[crate::schema::field_index(name).expect("schema field")]
    }
}

#[cfg(test)]
impl Stream {
    /// A hand-built stream for the step tests: samples at `time`, the named columns set, every
    /// other field NaN as if the source lacked it.
    pub fn with(time: &[f64], columns: &[(&str, Vec<f64>)]) -> Stream {
        let mut cols = vec![vec![f64::NAN; time.len()]; FIELDS.len()];
        cols[0] = time.to_vec();
        for (name, values) in columns {
            assert_eq!(values.len(), time.len(), "{name}");
            cols[crate::schema::field_index(name).expect("schema field")] = values.clone();
        }
        Stream { cols }
    }
}
