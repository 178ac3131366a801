use std::path::PathBuf;

/// Why a raw log could not be ingested. Every variant names the file and, where there is one,
/// the line and column, and says what to do.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{file}: the file is empty (no header line); re-export the log or remove the file")]
    Empty { file: PathBuf },

    #[error("{file}:1: required column `{column}` is missing from the header (found {found} columns); the log must have {required}")]
    MissingColumn {
        file: PathBuf,
        column: &'static str,
        found: usize,
        required: String,
    },

    #[error("{file}:1: column `{column}` appears twice in the header")]
    DuplicateColumn { file: PathBuf, column: String },

    #[error("{file}:{line}: column `{column}` (field {field}) holds {text:?}, which is not a number")]
    NotNumeric {
        file: PathBuf,
        line: u64,
        column: String,
        field: usize,
        text: String,
    },

    #[error("{file}:{line}: column `{column}` holds {value}; required columns must be finite")]
    NotFinite {
        file: PathBuf,
        line: u64,
        column: String,
        value: f64,
    },

    #[error("{file}:{line}: time goes backwards ({time} s after {previous} s on an earlier line); the log is corrupted or two logs were concatenated")]
    TimeBackwards {
        file: PathBuf,
        line: u64,
        time: f64,
        previous: f64,
    },

    #[error("{file}:{line}: the last line is truncated ({fields} of {expected} fields, no line end); the log was cut off: re-copy it, or pass --keep-going to skip this file")]
    TruncatedLastLine {
        file: PathBuf,
        line: u64,
        fields: usize,
        expected: usize,
    },

    #[error("{file}:{line}: {fields} fields where the header has {expected}")]
    FieldCount {
        file: PathBuf,
        line: u64,
        fields: usize,
        expected: usize,
    },

    #[error("{file}: no data rows after the header")]
    NoRows { file: PathBuf },

    #[error("{file}: {message}")]
    FileName { file: PathBuf, message: String },

    #[error("{file}: corrupted or truncated MCAP: {message}")]
    Mcap { file: PathBuf, message: String },

    #[error("{file}: message {index} on {topic}: {message}")]
    Message {
        file: PathBuf,
        topic: String,
        index: u64,
        message: String,
    },

    #[error("{file} and {other} both hold dyad {dyad} session {session} {role}; keep one of them")]
    DuplicateStream {
        file: PathBuf,
        other: PathBuf,
        dyad: u32,
        session: u32,
        role: &'static str,
    },

    #[error("{raw}: {} streams have two sources each; keep one of each: {}", .each.len(), .each.join("; "))]
    DuplicateStreams { raw: PathBuf, each: Vec<String> },

    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },

    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
    #[error("{data}: no session could be synced: {reasons}")]
    NoSession { data: PathBuf, reasons: String },
}

impl IngestError {
    /// The file this error is about.
    pub fn file(&self) -> &std::path::Path {
        use IngestError::*;
        match self {
            Empty { file }
            | MissingColumn { file, .. }
            | DuplicateColumn { file, .. }
            | NotNumeric { file, .. }
            | NotFinite { file, .. }
            | TimeBackwards { file, .. }
            | TruncatedLastLine { file, .. }
            | FieldCount { file, .. }
            | NoRows { file }
            | FileName { file, .. }
            | Mcap { file, .. }
            | Message { file, .. }
            | DuplicateStream { file, .. } => file,
            Read { path, .. } | Write { path, .. } | Input { path, .. } => path,
            NoSession { data, .. } => data,
            DuplicateStreams { raw, .. } => raw,
            // The input is a folder the job was not given: its name is all there is.
            MissingInput(e) => std::path::Path::new(&e.name),
        }
    }
}
