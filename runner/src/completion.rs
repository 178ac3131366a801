//! An object's completion record, `complete.json`: every file of the object with its size and
//! SHA-256, written last, after everything else is on disk. A key is a cache hit only when its
//! record is there and the files match it, so an object half-written by a crash, truncated by a
//! full disk or edited by hand is run again rather than read (ARCHITECTURE 4.4).

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub(crate) const COMPLETION_FILE: &str = "complete.json";
const FORMAT: &str = "dyad object 1";

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct Completion {
    format: String,
    /// Path relative to the object (with `/`) → size and digest.
    files: BTreeMap<String, FileEntry>,
}

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct FileEntry {
    bytes: u64,
    sha256: String,
}

/// Writes the record of the files now under `dir` (crash-safely, the last file written).
pub(crate) fn write(dir: &Path) -> std::io::Result<()> {
    let record = Completion {
        format: FORMAT.into(),
        files: listing(dir)?,
    };
    let bytes = serde_json::to_vec_pretty(&record).map_err(std::io::Error::other)?;
    dyad_files::write(&dir.join(COMPLETION_FILE), &bytes)
}

/// Why `dir` is not a complete object, or `Ok` when its files are those of its record.
pub(crate) fn check(dir: &Path) -> Result<(), String> {
    let path = dir.join(COMPLETION_FILE);
    let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let record: Completion =
        serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", path.display()))?;
    if record.format != FORMAT {
        return Err(format!(
            "{}: format {:?}, not {FORMAT:?}",
            path.display(),
            record.format
        ));
    }
    let found = listing(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    match record
        .files
        .iter()
        .find(|(name, want)| found.get(*name) != Some(want))
    {
        Some((name, _)) => Err(format!("{}: {name} differs from its record", dir.display())),
        None if found.len() != record.files.len() => {
            Err(format!("{}: holds files its record does not list", dir.display()))
        }
        None => Ok(()),
    }
}

fn listing(dir: &Path) -> std::io::Result<BTreeMap<String, FileEntry>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        for entry in std::fs::read_dir(dir.join(&rel))? {
            let entry = entry?;
            let child = rel.join(entry.file_name());
            let kind = entry.file_type()?;
            if kind.is_dir() {
                stack.push(child);
            } else if child != Path::new(COMPLETION_FILE) {
                let (sha256, bytes) = dyad_files::sha256_file(&entry.path())?;
                let name = child.to_string_lossy().replace('\\', "/");
                out.insert(name, FileEntry { bytes, sha256 });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_object_is_complete_only_while_its_files_match_the_record() {
        let dir = tempfile::tempdir().unwrap();
        let obj = dir.path();
        std::fs::create_dir_all(obj.join("rows")).unwrap();
        std::fs::write(obj.join("a.parquet"), "abc").unwrap();
        std::fs::write(obj.join("rows/r.pt"), "x").unwrap();
        assert!(check(obj).unwrap_err().contains("complete.json"), "no record yet");
        write(obj).unwrap();
        check(obj).unwrap();
        std::fs::write(obj.join("a.parquet"), "abd").unwrap();
        assert!(check(obj).unwrap_err().contains("a.parquet differs"));
        std::fs::write(obj.join("a.parquet"), "abc").unwrap();
        check(obj).unwrap();
        std::fs::write(obj.join("extra"), "").unwrap();
        assert!(check(obj).unwrap_err().contains("does not list"));
        std::fs::remove_file(obj.join("extra")).unwrap();
        std::fs::remove_file(obj.join("rows/r.pt")).unwrap();
        assert!(check(obj).unwrap_err().contains("rows/r.pt"));
        std::fs::write(obj.join(COMPLETION_FILE), "{\"format\": \"dyad obj").unwrap();
        assert!(check(obj).is_err(), "a truncated record");
    }
}
