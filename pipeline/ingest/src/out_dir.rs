//! The output folder of ingest and sync: built beside the folder it replaces (same parent, so
//! one rename swaps it in) and swapped in only once complete, so a failed or interrupted run
//! leaves the earlier output as it was.

use crate::error::IngestError;
use std::path::{Path, PathBuf};

/// What a stage's earlier output looks like: the report it writes last, naming the generator.
pub struct Owner {
    /// `manifest.json`, `sync_report.json`.
    pub report: &'static str,
    pub generator: &'static str,
    /// For messages: `ingest`, `sync`.
    pub stage: &'static str,
}

/// A new output folder under construction beside `target`; removed when dropped uncommitted.
pub struct OutDir {
    new: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl OutDir {
    /// Checks that `out` is new, empty or an earlier output of `owner` holding nothing else
    /// (nothing is written before that), then creates the hidden folder to build in.
    pub fn begin(out: &Path, owner: &Owner) -> Result<OutDir, IngestError> {
        let bad = |message: String| IngestError::Input {
            path: out.into(),
            message,
        };
        check(out, owner)?;
        // `.`, `..` and links name the folder they resolve to: that is the one replaced.
        let target = match out.canonicalize() {
            Ok(real) => real,
            Err(_) if out.file_name().is_some() => out.to_path_buf(),
            Err(e) => return Err(bad(format!("cannot resolve the folder's name: {e}"))),
        };
        let parent = target
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent)
            .map_err(|e| bad(format!("cannot create {}: {e}", parent.display())))?;
        // `.tmp.PID.N.NAME.new`: unique within this process, hidden from listings of the parent.
        let tmp = dyad_files::temporary(&target);
        let new = tmp.with_file_name(format!(
            "{}.new",
            tmp.file_name().unwrap_or_default().to_string_lossy()
        ));
        if new.exists() {
            // Left by a killed process that had this pid: never a live build of ours.
            let _ = std::fs::remove_dir_all(&new);
        }
        std::fs::create_dir(&new).map_err(|e| bad(format!("cannot create {}: {e}", new.display())))?;
        Ok(OutDir {
            new,
            target,
            committed: false,
        })
    }

    /// Where the new output is written.
    pub fn path(&self) -> &Path {
        &self.new
    }

    /// Makes the new folder the output (every file flushed first), replacing the earlier one.
    pub fn commit(mut self) -> Result<(), IngestError> {
        dyad_files::replace_dir(&self.new, &self.target).map_err(|e| IngestError::Write {
            path: self.target.clone(),
            message: format!("cannot swap in the new output from {}: {e}", self.new.display()),
        })?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for OutDir {
    fn drop(&mut self) {
        if !self.committed {
            // Best effort: the error that stopped the run is what the caller reports.
            let _ = std::fs::remove_dir_all(&self.new);
        }
    }
}

/// Refuses a folder the new output must not replace: a file, or a non-empty folder that is not
/// an earlier output of `owner` or holds anything `owner` did not write.
fn check(out: &Path, owner: &Owner) -> Result<(), IngestError> {
    let bad = |message: String| IngestError::Input {
        path: out.into(),
        message,
    };
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(bad("is a file, not a folder; choose a folder".into()));
    }
    let mut entries: Vec<(String, bool)> = std::fs::read_dir(out)
        .map_err(|source| IngestError::Read {
            path: out.into(),
            source,
        })?
        .map(|e| {
            let e = e.map_err(|source| IngestError::Read {
                path: out.into(),
                source,
            })?;
            let is_file = e.file_type().is_ok_and(|t| t.is_file());
            Ok((e.file_name().to_string_lossy().into_owned(), is_file))
        })
        .collect::<Result<_, IngestError>>()?;
    if entries.is_empty() {
        return Ok(());
    }
    entries.sort();
    // `.partial-*`: the temporaries of versions that wrote in place.
    let ours = |(n, is_file): &(String, bool)| {
        *is_file && (n == owner.report || n.ends_with(".parquet") || n.starts_with(".partial-"))
    };
    let foreign = entries.iter().find(|e| !ours(e));
    let report = std::fs::read_to_string(out.join(owner.report)).unwrap_or_default();
    let generator = serde_json::from_str::<serde_json::Value>(&report)
        .ok()
        .and_then(|v| v["generator"].as_str().map(String::from));
    if generator.as_deref() != Some(owner.generator) {
        return Err(bad(format!(
            "output folder is not empty and holds no earlier {} (found {}); choose a new folder",
            owner.stage,
            foreign.unwrap_or(&entries[0]).0
        )));
    }
    if let Some((foreign, _)) = foreign {
        return Err(bad(format!(
            "{foreign} was not written by dyad {}; move it away",
            owner.stage
        )));
    }
    Ok(())
}
