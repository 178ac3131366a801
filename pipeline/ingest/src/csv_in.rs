//! Streaming reader of CORC CSV logs: required columns by name in any order, leading spaces
//! tolerated, extra columns ignored (and not parsed), one pass with a bounded buffer.

use crate::error::IngestError;
use crate::rows::RowStats;
use crate::schema::{Kind, FIELDS, TIME};
use crate::sink::ParquetSink;
use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

pub struct CsvResult {
    pub stats: RowStats,
    pub sha256: String,
    pub missing: Vec<&'static str>,
    pub extra_columns: usize,
}

fn trim(bytes: &[u8]) -> &[u8] {
    let start = bytes
        .iter()
        .position(|b| !b.is_ascii_whitespace())
        .unwrap_or(bytes.len());
    let end = bytes
        .iter()
        .rposition(|b| !b.is_ascii_whitespace())
        .map_or(start, |e| e + 1);
    &bytes[start..end.max(start)]
}

/// Which fields a header provides, and where.
pub struct HeaderMap {
    /// For each header position, the field it feeds.
    pub field_of_column: Vec<Option<usize>>,
    pub present: Vec<bool>,
    pub names: Vec<String>,
}

pub fn map_header(file: &Path, header: &[u8]) -> Result<HeaderMap, IngestError> {
    let names: Vec<String> = header
        .split(|&b| b == b',')
        .map(|n| String::from_utf8_lossy(trim(n)).into_owned())
        .collect();
    let mut present = vec![false; FIELDS.len()];
    let mut field_of_column = vec![None; names.len()];
    for (c, name) in names.iter().enumerate() {
        if let Some(k) = FIELDS.iter().position(|f| f.corc == name) {
            if present[k] {
                return Err(IngestError::DuplicateColumn {
                    file: file.into(),
                    column: name.clone(),
                });
            }
            present[k] = true;
            field_of_column[c] = Some(k);
        }
    }
    if let Some(f) = FIELDS
        .iter()
        .zip(&present)
        .find(|(f, p)| f.required && !**p)
        .map(|(f, _)| f)
    {
        let required = FIELDS
            .iter()
            .filter(|f| f.required)
            .map(|f| f.corc)
            .collect::<Vec<_>>()
            .join(", ");
        return Err(IngestError::MissingColumn {
            file: file.into(),
            column: f.corc,
            found: names.len(),
            required,
        });
    }
    Ok(HeaderMap {
        field_of_column,
        present,
        names,
    })
}

/// Reads the CSV at `path` into `sink` (created by `make_sink` once the header is known).
pub fn read_csv(
    path: &Path,
    make_sink: impl FnOnce(Vec<bool>) -> ParquetSink,
) -> Result<(CsvResult, ParquetSink), IngestError> {
    let read_err = |source| IngestError::Read {
        path: path.into(),
        source,
    };
    let file = File::open(path).map_err(read_err)?;
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let mut hasher = Sha256::new();
    let mut line = Vec::with_capacity(1024);
    if reader.read_until(b'\n', &mut line).map_err(read_err)? == 0 || trim(&line).is_empty() {
        return Err(IngestError::Empty { file: path.into() });
    }
    hasher.update(&line);
    let header = map_header(path, trim(&line))?;
    let ncols = header.names.len();
    let missing = FIELDS
        .iter()
        .zip(&header.present)
        .filter(|(_, p)| !**p)
        .map(|(f, _)| f.corc)
        .collect();
    let extra_columns = header.field_of_column.iter().filter(|f| f.is_none()).count();
    let mut sink = make_sink(header.present.clone());
    let mut stats = RowStats::default();
    let mut row = vec![f64::NAN; FIELDS.len()];
    let mut line_no: u64 = 1;
    loop {
        line.clear();
        if reader.read_until(b'\n', &mut line).map_err(read_err)? == 0 {
            break;
        }
        hasher.update(&line);
        line_no += 1;
        let complete = line.last() == Some(&b'\n');
        let body = trim(&line);
        if body.is_empty() {
            continue;
        }
        let mut fields = 0usize;
        for (c, cell) in body.split(|&b| b == b',').enumerate() {
            fields += 1;
            let Some(&Some(k)) = header.field_of_column.get(c) else {
                continue;
            };
            let text = trim(cell);
            let parsed = std::str::from_utf8(text).ok().and_then(|t| t.parse::<f64>().ok());
            let value = match parsed {
                Some(v) => v,
                None if !complete && text.is_empty() => f64::NAN,
                None => {
                    if !complete {
                        break;
                    }
                    return Err(IngestError::NotNumeric {
                        file: path.into(),
                        line: line_no,
                        column: header.names[c].clone(),
                        field: c + 1,
                        text: String::from_utf8_lossy(text).into_owned(),
                    });
                }
            };
            if FIELDS[k].required && !value.is_finite() && complete {
                return Err(IngestError::NotFinite {
                    file: path.into(),
                    line: line_no,
                    column: header.names[c].clone(),
                    value,
                });
            }
            row[k] = match FIELDS[k].kind {
                Kind::U8 if !(0.0..=255.0).contains(&value) || value.fract() != 0.0 => {
                    return Err(IngestError::NotNumeric {
                        file: path.into(),
                        line: line_no,
                        column: header.names[c].clone(),
                        field: c + 1,
                        text: format!("{value} (expected a small whole number)"),
                    });
                }
                _ => value,
            };
        }
        if !complete && (fields < ncols || body.ends_with(b",")) {
            return Err(IngestError::TruncatedLastLine {
                file: path.into(),
                line: line_no,
                fields,
                expected: ncols,
            });
        }
        if fields != ncols {
            return Err(IngestError::FieldCount {
                file: path.into(),
                line: line_no,
                fields,
                expected: ncols,
            });
        }
        if stats.accept(path, line_no, row[TIME])? {
            sink.push(&row)?;
        }
    }
    if stats.rows_kept == 0 {
        return Err(IngestError::NoRows { file: path.into() });
    }
    let sha256 = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
    Ok((
        CsvResult {
            stats,
            sha256,
            missing,
            extra_columns,
        },
        sink,
    ))
}
