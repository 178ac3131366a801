//! CORC CSV writer: header as CORC writes it, one row per logged tick, fixed decimals per
//! column (see [`dyad_formats::COLUMNS`]).

use crate::error::SimError;
use crate::record::Row;
use dyad_formats::corc::header_line;
use dyad_formats::fixed::push_fixed;
use dyad_formats::COLUMNS;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes the rows to `path` and returns the number of bytes written.
pub fn write_csv(path: &Path, rows: &[(f64, Row)]) -> Result<u64, SimError> {
    let file = File::create(path).map_err(SimError::io(path))?;
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let header = header_line();
    let mut bytes = header.len() as u64;
    out.write_all(header.as_bytes()).map_err(SimError::io(path))?;
    let mut line = Vec::with_capacity(512);
    for (_, row) in rows {
        line.clear();
        for (i, (value, col)) in row.iter().zip(COLUMNS).enumerate() {
            if i > 0 {
                line.push(b',');
            }
            push_fixed(&mut line, *value, col.decimals);
        }
        line.push(b'\n');
        bytes += line.len() as u64;
        out.write_all(&line).map_err(SimError::io(path))?;
    }
    out.into_inner()
        .map_err(|e| SimError::Io {
            path: path.into(),
            source: e.into_error(),
        })?
        .sync_all()
        .map_err(SimError::io(path))?;
    Ok(bytes)
}
