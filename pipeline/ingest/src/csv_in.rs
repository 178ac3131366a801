//! Streaming reader of CORC CSV logs: required columns by name in any order, leading spaces
//! tolerated, extra columns ignored (and not parsed), one pass with a bounded buffer.

use crate::error::IngestError;
use crate::rows::RowStats;
use crate::schema::{Kind, FIELDS, TIME};
use crate::sink::ParquetSink;
use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::Read;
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

/// Parses data lines into rows of [`FIELDS`] and hands kept rows to the sink.
struct Lines<'a> {
    path: &'a Path,
    header: HeaderMap,
    sink: ParquetSink,
    stats: RowStats,
    row: Vec<f64>,
    line_no: u64,
}

impl Lines<'_> {
    fn line(&mut self, raw: &[u8], complete: bool) -> Result<(), IngestError> {
        self.line_no += 1;
        let body = trim(raw);
        if body.is_empty() {
            return Ok(());
        }
        let (path, line_no, ncols) = (self.path, self.line_no, self.header.names.len());
        let mut fields = 0usize;
        for (c, cell) in body.split(|&b| b == b',').enumerate() {
            fields += 1;
            let Some(&Some(k)) = self.header.field_of_column.get(c) else {
                continue;
            };
            let text = trim(cell);
            let value = match fast_float2::parse::<f64, _>(text) {
                Ok(v) => v,
                Err(_) if !complete => break,
                Err(_) => {
                    return Err(IngestError::NotNumeric {
                        file: path.into(),
                        line: line_no,
                        column: self.header.names[c].clone(),
                        field: c + 1,
                        text: String::from_utf8_lossy(text).into_owned(),
                    })
                }
            };
            if FIELDS[k].required && !value.is_finite() && complete {
                return Err(IngestError::NotFinite {
                    file: path.into(),
                    line: line_no,
                    column: self.header.names[c].clone(),
                    value,
                });
            }
            if FIELDS[k].kind == Kind::U8 && (!(0.0..=255.0).contains(&value) || value.fract() != 0.0) {
                return Err(IngestError::NotNumeric {
                    file: path.into(),
                    line: line_no,
                    column: self.header.names[c].clone(),
                    field: c + 1,
                    text: format!("{value} (expected a small whole number)"),
                });
            }
            self.row[k] = value;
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
        if self.stats.accept(path, line_no, self.row[TIME])? {
            self.sink.push(&self.row)?;
        }
        Ok(())
    }
}

const BLOCK: usize = 1 << 20;

/// Reads the CSV at `path` into `sink` (created by `make_sink` once the header is known).
/// The file is read in 1 MB blocks; a second thread hashes them while this one parses.
pub fn read_csv(
    path: &Path,
    make_sink: impl FnOnce(Vec<bool>) -> ParquetSink,
) -> Result<(CsvResult, ParquetSink), IngestError> {
    let read_err = |source| IngestError::Read {
        path: path.into(),
        source,
    };
    let mut file = File::open(path).map_err(read_err)?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<u8>>(8);
    let hasher = std::thread::spawn(move || {
        let mut h = Sha256::new();
        for block in rx {
            h.update(&block);
        }
        h.finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    });
    let mut buf: Vec<u8> = Vec::with_capacity(2 * BLOCK);
    let mut lines: Option<Lines> = None;
    let mut header_sink = Some(make_sink);
    let mut eof = false;
    let mut result = Ok(());
    while !eof && result.is_ok() {
        let filled = buf.len();
        buf.resize(filled + BLOCK, 0);
        let n = match file.read(&mut buf[filled..]) {
            Ok(n) => n,
            Err(e) => {
                result = Err(read_err(e));
                break;
            }
        };
        buf.truncate(filled + n);
        eof = n == 0;
        if n > 0 {
            let _ = tx.send(buf[filled..].to_vec());
        }
        let mut start = 0;
        while let Some(end) = buf[start..].iter().position(|&b| b == b'\n').map(|e| start + e) {
            let (line, complete) = (&buf[start..end], true);
            start = end + 1;
            result = feed(path, &mut lines, &mut header_sink, line, complete);
            if result.is_err() {
                break;
            }
        }
        if eof && start < buf.len() && result.is_ok() {
            let line = buf[start..].to_vec();
            start = buf.len();
            result = feed(path, &mut lines, &mut header_sink, &line, false);
        }
        buf.drain(..start);
    }
    drop(tx);
    let sha256 = hasher.join().expect("hash thread does not panic");
    result?;
    let Some(lines) = lines else {
        return Err(IngestError::Empty { file: path.into() });
    };
    if lines.stats.rows_kept == 0 {
        return Err(IngestError::NoRows { file: path.into() });
    }
    let missing = FIELDS
        .iter()
        .zip(&lines.header.present)
        .filter(|(_, p)| !**p)
        .map(|(f, _)| f.corc)
        .collect();
    let extra_columns = lines
        .header
        .field_of_column
        .iter()
        .filter(|f| f.is_none())
        .count();
    Ok((
        CsvResult {
            stats: lines.stats,
            sha256,
            missing,
            extra_columns,
        },
        lines.sink,
    ))
}

/// The first non-empty line is the header; the rest are data.
fn feed<'a, F: FnOnce(Vec<bool>) -> ParquetSink>(
    path: &'a Path,
    lines: &mut Option<Lines<'a>>,
    make_sink: &mut Option<F>,
    line: &[u8],
    complete: bool,
) -> Result<(), IngestError> {
    if let Some(l) = lines {
        return l.line(line, complete);
    }
    if trim(line).is_empty() {
        return Ok(());
    }
    let header = map_header(path, trim(line))?;
    let sink = make_sink.take().expect("header seen once")(header.present.clone());
    *lines = Some(Lines {
        path,
        header,
        sink,
        stats: RowStats::default(),
        row: vec![f64::NAN; FIELDS.len()],
        line_no: 1,
    });
    Ok(())
}
