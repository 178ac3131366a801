//! Every file this crate writes goes through `dyad_files` (temporary beside it, flushed,
//! renamed, folder flushed), so a reader never sees half a file; these keep [`IngestError`],
//! with a disk error naming the final file rather than the temporary.

use crate::error::IngestError;
use std::path::Path;

/// `fill` writes the temporary it is given; on success that becomes `path`, on an error it
/// is removed and `path` is untouched.
pub fn write_with<T>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<T, IngestError>,
) -> Result<T, IngestError> {
    dyad_files::write_with(path, fill, |e| IngestError::Write {
        path: path.into(),
        message: e.to_string(),
    })
}

/// Writes `bytes` (a report, the manifest) to `path`.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), IngestError> {
    dyad_files::write(path, bytes).map_err(|e| IngestError::Write {
        path: path.into(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_keep_their_kind_and_disk_errors_name_the_final_file() {
        let dir = std::env::temp_dir().join(format!("dyad-ingest-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.json");
        write(&path, b"old").unwrap();
        let err = write_with(&path, |tmp| -> Result<(), IngestError> {
            std::fs::write(tmp, b"half").unwrap();
            Err(IngestError::NoRows { file: "x.csv".into() })
        })
        .unwrap_err();
        assert!(matches!(err, IngestError::NoRows { .. }), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            1,
            "the temporary is gone"
        );
        std::fs::remove_dir_all(&dir).unwrap();
        let err = write(&path, b"new").unwrap_err();
        assert_eq!(err.file(), path);
    }
}
