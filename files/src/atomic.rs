use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes the temporaries of two threads of one process writing the same name.
static NEXT: AtomicU64 = AtomicU64::new(0);

/// Names of temporaries start so.
const PREFIX: &str = ".tmp.";

/// `.tmp.PID.N.NAME` beside `path`: a rename is only atomic within one file system, the
/// leading dot keeps it out of listings that skip hidden files, and the name keeps its
/// extension for writers that choose a format by it (plotters' PNG).
pub fn temporary(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!("{PREFIX}{}.{n}.{name}", std::process::id()))
}

/// Whether `name` is one of [`temporary`]'s names (what a crash mid-write leaves behind).
pub fn is_temporary(name: &str) -> bool {
    name.starts_with(PREFIX)
}

/// Writes `bytes` to `path` crash-safely (see the crate docs).
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_with(
        path,
        |tmp| {
            let mut f = File::create(tmp)?;
            f.write_all(bytes)
        },
        |e| e,
    )
}

/// Lets `fill` write the file at a temporary path (with any writer: Parquet, safetensors, a
/// stream), then makes it `path` as [`write`] does; `disk` turns an error of the flush or the
/// rename into the caller's error type. On any error the temporary is removed and `path` is
/// untouched.
pub fn write_with<T, E>(
    path: &Path,
    fill: impl FnOnce(&Path) -> Result<T, E>,
    disk: impl FnOnce(std::io::Error) -> E,
) -> Result<T, E> {
    let tmp = temporary(path);
    let done = fill(&tmp).and_then(|v| finish(&tmp, path).map(|()| v).map_err(disk));
    if done.is_err() {
        // Best effort: the first error is what the caller needs to see.
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

fn finish(tmp: &Path, path: &Path) -> std::io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)?;
    sync_dir(parent(path))
}

fn parent(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Flushes a folder's entries (names created, renamed or removed in it) to disk.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

/// Flushes every file and folder under `root`, `root` included: what a rename of `root` into
/// its final place must find on disk after a crash.
pub fn sync_tree(root: &Path) -> std::io::Result<()> {
    for entry in std::fs::read_dir(root)? {
        let entry = entry?;
        let kind = entry.file_type()?;
        if kind.is_dir() {
            sync_tree(&entry.path())?;
        } else if kind.is_file() {
            File::open(entry.path())?.sync_all()?;
        }
    }
    sync_dir(root)
}

/// Makes the complete folder `new` be `target`, whether or not `target` exists: the old one
/// is moved aside, the new one renamed in, then the old one removed. A crash between the two
/// renames leaves the old folder beside under a [`temporary`] name, never a mix of the two.
pub fn replace_dir(new: &Path, target: &Path) -> std::io::Result<()> {
    sync_tree(new)?;
    let aside = target.exists().then(|| temporary(target));
    if let Some(aside) = &aside {
        std::fs::rename(target, aside)?;
    }
    if let Err(e) = std::fs::rename(new, target) {
        if let Some(aside) = &aside {
            // Put the old one back: the caller keeps what it had.
            let _ = std::fs::rename(aside, target);
        }
        return Err(e);
    }
    sync_dir(parent(target))?;
    if let Some(aside) = aside {
        std::fs::remove_dir_all(aside)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.json");
        write(&path, b"old").unwrap();
        write(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| e.file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("report.json")]);
    }

    #[test]
    fn a_failed_fill_keeps_the_old_file_and_removes_the_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.parquet");
        write(&path, b"old").unwrap();
        let fill = |tmp: &Path| -> std::io::Result<()> {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("disk full"))
        };
        let err = write_with(&path, fill, |e| e).unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn two_temporaries_of_one_name_differ() {
        let p = Path::new("/x/y.json");
        let (a, b) = (temporary(p), temporary(p));
        assert_ne!(a, b);
        assert!(is_temporary(&a.file_name().unwrap().to_string_lossy()));
        assert!(!is_temporary("y.json"));
        assert_eq!(a.parent(), p.parent());
        assert!(a.file_name().unwrap().to_string_lossy().ends_with(".y.json"));
    }

    #[test]
    fn a_folder_is_swapped_in_whole() {
        let dir = tempfile::tempdir().unwrap();
        let (new, target) = (dir.path().join("new"), dir.path().join("out"));
        std::fs::create_dir_all(target.join("sub")).unwrap();
        std::fs::write(target.join("sub/old"), "1").unwrap();
        std::fs::create_dir_all(&new).unwrap();
        std::fs::write(new.join("fresh"), "2").unwrap();
        replace_dir(&new, &target).unwrap();
        assert!(target.join("fresh").is_file() && !target.join("sub").exists() && !new.exists());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "nothing left aside"
        );
        // Into a place that does not exist yet.
        std::fs::create_dir_all(&new).unwrap();
        replace_dir(&new, &dir.path().join("other")).unwrap();
        assert!(dir.path().join("other").is_dir());
    }
}
