use std::path::{Path, PathBuf};

/// Everything that can go wrong reading, checking or writing a bundle file. Each message
/// names the file (when there is one) and the field.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("cannot write {}: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// Not JSON, or a field missing or of the wrong type: serde's message names the field,
    /// the line and the column.
    #[error("{}: {source}", path.display())]
    Parse {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },

    /// A field that parsed but whose value breaks the format. `path` is `None` for a check
    /// of a manifest in memory; [`BundleError::in_file`] adds it.
    #[error("{}field `{field}` is {value}: {fix}", file_prefix(.path))]
    Invalid {
        path: Option<PathBuf>,
        field: String,
        value: String,
        fix: String,
    },

    #[error("window data has {values} values; {}", shape_fix())]
    Shape { values: usize },

    #[error("cannot encode {what} as JSON: {source}")]
    Encode {
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
}

pub(crate) fn shape_fix() -> String {
    let (w, f) = (crate::WINDOW, crate::FEATURES);
    format!(
        "golden windows are [B][{w}][{f}] numbers, a positive multiple of {}",
        w * f
    )
}

fn file_prefix(path: &Option<PathBuf>) -> String {
    path.as_ref()
        .map(|p| format!("{}: ", p.display()))
        .unwrap_or_default()
}

impl BundleError {
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        fix: impl Into<String>,
    ) -> BundleError {
        BundleError::Invalid {
            path: None,
            field: field.into(),
            value: value.to_string(),
            fix: fix.into(),
        }
    }

    /// The same error, naming `path` as the file it is about (for [`crate::Manifest::check`]
    /// on a manifest that was read from `path`).
    pub fn in_file(self, path: &Path) -> BundleError {
        match self {
            BundleError::Invalid {
                path: None,
                field,
                value,
                fix,
            } => BundleError::Invalid {
                path: Some(path.into()),
                field,
                value,
                fix,
            },
            other => other,
        }
    }

    /// The field the error is about, where one is known without parsing serde's message.
    pub fn field(&self) -> Option<&str> {
        match self {
            BundleError::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }
}
