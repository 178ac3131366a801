use crate::BundleError;
use std::path::Path;

/// Pretty JSON through a `serde_json::Value`, as the package stage's earlier `json!` writer
/// went: a `Value` sorts object keys, and holds an f32 as the f64 it widens to (printing that
/// f64's digits), so the bytes are those of the files written before these types existed. A
/// direct serialisation would keep field order and print an f32's shorter digits.
pub(crate) fn pretty(value: &impl serde::Serialize, what: &'static str) -> Result<Vec<u8>, BundleError> {
    let encode = |source| BundleError::Encode { what, source };
    serde_json::to_vec_pretty(&serde_json::to_value(value).map_err(encode)?).map_err(encode)
}

pub(crate) fn read(path: &Path) -> Result<Vec<u8>, BundleError> {
    std::fs::read(path).map_err(|source| BundleError::Read {
        path: path.into(),
        source,
    })
}

/// Writes `bytes` through the one crash-safe writer (`dyad_files`), so a reader (the node, the
/// registry) never sees half a file, and a crash leaves the old one or none.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), BundleError> {
    dyad_files::write(path, bytes).map_err(|source| BundleError::Write {
        path: path.into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_and_leaves_no_temporary() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("manifest.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["manifest.json"]);
        let missing = write_atomic(&dir.join("no/such/folder/manifest.json"), b"x").unwrap_err();
        assert!(
            matches!(missing, BundleError::Write { .. }) && missing.to_string().contains("no/such/folder"),
            "{missing}"
        );
    }
}
