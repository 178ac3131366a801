//! A folder as a tar, streamed while it is written (a bundle or a synced dataset can be large):
//! a blocking thread writes the tar into one end of a pipe, the response body reads the other.
//! Entries are sorted, with fixed owners and modes and each file's own modification time, so
//! an unpacked artifact says when it was made and the same folder gives the same bytes while
//! its files are unchanged (artifacts never change once written).

use axum::body::Body;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use std::io::Write;
use std::path::{Path, PathBuf};
use tokio_util::io::{ReaderStream, SyncIoBridge};

/// More entries than any artifact has; a folder past it is refused rather than walked forever.
const MAX_FILES: usize = 100_000;

/// `(path relative to dir, bytes)` of every file below `dir`, sorted; symlinks are not followed.
pub fn files(dir: &Path) -> std::io::Result<Vec<(PathBuf, u64)>> {
    let mut out = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        for entry in std::fs::read_dir(dir.join(&rel))? {
            let entry = entry?;
            let t = entry.file_type()?;
            let child = rel.join(entry.file_name());
            if t.is_dir() {
                stack.push(child);
            } else if t.is_file() {
                out.push((child, entry.metadata()?.len()));
            }
            if out.len() > MAX_FILES {
                return Err(std::io::Error::other(format!("more than {MAX_FILES} files")));
            }
        }
    }
    out.sort();
    Ok(out)
}

fn write_tar(dir: &Path, prefix: &str, out: impl Write) -> std::io::Result<()> {
    let mut b = tar::Builder::new(out);
    for (rel, _) in files(dir)? {
        let path = dir.join(&rel);
        let file = std::fs::File::open(&path)?;
        let meta = file.metadata()?;
        let mut h = tar::Header::new_gnu();
        h.set_metadata_in_mode(&meta, tar::HeaderMode::Deterministic);
        let mtime = meta
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_secs());
        h.set_mtime(mtime);
        b.append_data(&mut h, Path::new(prefix).join(&rel), file)?;
    }
    b.into_inner()?.flush()
}

/// The tar of `dir` with its entries under `prefix/`, as an attachment named `filename`. A
/// failure half-way ends the body early: the tar then lacks its end blocks, which tar reports.
pub fn response(dir: PathBuf, prefix: String, filename: &str) -> Response {
    let (reader, writer) = tokio::io::duplex(256 * 1024);
    let mut bridge = SyncIoBridge::new(writer);
    tokio::task::spawn_blocking(move || {
        if write_tar(&dir, &prefix, &mut bridge).is_ok() {
            let _ = bridge.shutdown();
        }
    });
    let mut r = Body::from_stream(ReaderStream::new(reader)).into_response();
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/x-tar"),
    );
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{filename}\"")) {
        h.insert(header::CONTENT_DISPOSITION, v);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tars_are_sorted_and_reproducible() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("plots")).unwrap();
        std::fs::write(d.path().join("b.json"), "{}").unwrap();
        std::fs::write(d.path().join("plots/a.png"), [137u8, 80, 78, 71]).unwrap();
        std::fs::write(d.path().join("a.txt"), "hello").unwrap();
        let listed: Vec<String> = files(d.path())
            .unwrap()
            .iter()
            .map(|(p, _)| p.display().to_string())
            .collect();
        assert_eq!(listed, ["a.txt", "b.json", "plots/a.png"]);
        let (mut one, mut two) = (Vec::new(), Vec::new());
        write_tar(d.path(), "bundle", &mut one).unwrap();
        write_tar(d.path(), "bundle", &mut two).unwrap();
        assert_eq!(one, two);
        let mut archive = tar::Archive::new(one.as_slice());
        let names: Vec<String> = archive
            .entries()
            .unwrap()
            .map(|e| e.unwrap().path().unwrap().display().to_string())
            .collect();
        assert_eq!(names, ["bundle/a.txt", "bundle/b.json", "bundle/plots/a.png"]);
    }

    /// Issue 26.15: every entry carries its file's modification time.
    #[test]
    fn entries_carry_the_files_own_times() {
        let d = tempfile::tempdir().unwrap();
        let made = std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_766_000_000);
        std::fs::write(d.path().join("model.pt"), "x").unwrap();
        std::fs::File::options()
            .write(true)
            .open(d.path().join("model.pt"))
            .unwrap()
            .set_modified(made)
            .unwrap();
        let mut tar_bytes = Vec::new();
        write_tar(d.path(), "bundle", &mut tar_bytes).unwrap();
        let mut archive = tar::Archive::new(tar_bytes.as_slice());
        let entry = archive.entries().unwrap().next().unwrap().unwrap();
        assert_eq!(entry.header().mtime().unwrap(), 1_766_000_000);
        assert_eq!(entry.header().mode().unwrap() & 0o777, 0o644);
    }
}
