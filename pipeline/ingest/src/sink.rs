//! Streams rows into a Parquet file: memory stays bounded by one chunk. The sink writes the
//! temporary that [`crate::atomic::write_with`] gives it, so the final name appears only when
//! the whole file is written and flushed.

use crate::error::IngestError;
use crate::schema::{Kind, FIELDS};
use polars::prelude::*;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Rows buffered before they are written as a Parquet row group.
pub const CHUNK_ROWS: usize = 65_536;

pub struct ParquetSink {
    columns: Vec<Vec<f64>>,
    present: Vec<bool>,
    writer: Option<polars::io::parquet::write::BatchedWriter<BufWriter<File>>>,
    metadata: Vec<(String, String)>,
    /// Where the rows go (a temporary).
    file: PathBuf,
    /// The final name, for messages.
    path: PathBuf,
    rows: u64,
}

impl ParquetSink {
    /// Writes `file`; errors name `path`, the name it will have. `present[i]` says whether the
    /// source has field i; absent fields are written as nulls.
    pub fn new(file: &Path, path: &Path, present: Vec<bool>, metadata: Vec<(String, String)>) -> ParquetSink {
        ParquetSink {
            columns: (0..FIELDS.len())
                .map(|_| Vec::with_capacity(CHUNK_ROWS))
                .collect(),
            present,
            writer: None,
            metadata,
            file: file.into(),
            path: path.into(),
            rows: 0,
        }
    }

    /// Appends one row in [`FIELDS`] order.
    pub fn push(&mut self, row: &[f64]) -> Result<(), IngestError> {
        for (col, &v) in self.columns.iter_mut().zip(row) {
            col.push(v);
        }
        self.rows += 1;
        if self.columns[0].len() >= CHUNK_ROWS {
            self.flush()?;
        }
        Ok(())
    }

    fn err(&self, e: impl std::fmt::Display) -> IngestError {
        IngestError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    fn chunk_frame(&mut self) -> Result<DataFrame, IngestError> {
        let n = self.columns[0].len();
        let mut cols = Vec::with_capacity(FIELDS.len());
        for (i, f) in FIELDS.iter().enumerate() {
            let values = std::mem::replace(&mut self.columns[i], Vec::with_capacity(CHUNK_ROWS));
            let col = match (self.present[i], f.kind) {
                (false, Kind::F64) => Column::full_null(f.name.into(), n, &DataType::Float64),
                (false, Kind::U8) => Column::full_null(f.name.into(), n, &DataType::UInt8),
                (true, Kind::F64) => Column::new(f.name.into(), values),
                (true, Kind::U8) => Column::new(
                    f.name.into(),
                    values.iter().map(|&v| v as u8).collect::<Vec<u8>>(),
                ),
            };
            cols.push(col);
        }
        DataFrame::new_infer_height(cols).map_err(|e| self.err(e))
    }

    fn flush(&mut self) -> Result<(), IngestError> {
        let df = self.chunk_frame()?;
        if self.writer.is_none() {
            let file = File::create(&self.file).map_err(|e| self.err(e))?;
            // Buffered: the Parquet writer writes its metadata a byte at a time (thousands of
            // system calls per file). Its `finish` flushes the buffer and returns the error.
            let w = ParquetWriter::new(BufWriter::with_capacity(1 << 16, file))
                .with_compression(ParquetCompression::Lz4Raw)
                .set_parallel(false)
                .with_key_value_metadata(Some(KeyValueMetadata::from_static(self.metadata.clone())))
                .batched(df.schema())
                .map_err(|e| self.err(e))?;
            self.writer = Some(w);
        }
        let w = self.writer.as_mut().expect("writer created above");
        w.write_batch(&df).map_err(|e| IngestError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        })
    }

    /// Writes the remaining rows and the footer and closes the file.
    pub fn finish(mut self) -> Result<(), IngestError> {
        if self.rows == 0 {
            return Err(self.err("no rows to write"));
        }
        if !self.columns[0].is_empty() {
            self.flush()?;
        }
        let w = self.writer.take().expect("at least one chunk was written");
        w.finish().map_err(|e| self.err(e))?;
        Ok(())
    }
}
