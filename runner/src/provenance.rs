//! What a run records about where it came from: the code (git commit and version of the
//! binary that queued or ran it), the host, the experiment file, seeds. Shared by `dyad run`,
//! `dyad queue` and the HTTP API, so every way in records the same fields.

use crate::experiment::Experiment;
use dyad_store::Provenance;
use std::path::Path;

/// The binary's build, which only the binary knows (its build script sets the commit).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BuildInfo {
    pub git_commit: String,
    pub dyad_version: String,
}

/// The provenance of a run of `experiment`, read from `experiment_file`; `extra` keys (e.g.
/// who submitted it over HTTP, parameter overrides) are added to the details.
pub fn provenance(
    experiment_file: &Path,
    experiment: &Experiment,
    build: &BuildInfo,
    extra: &[(&str, serde_json::Value)],
) -> Provenance {
    let host = std::fs::read_to_string("/etc/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let file = std::fs::canonicalize(experiment_file).unwrap_or_else(|_| experiment_file.into());
    let mut details = serde_json::json!({
        "experiment_file": file.display().to_string(),
        "seed": experiment.dataset.simulate.as_ref().map(|s| s.seed),
        "raw_dataset": experiment.dataset.raw.as_ref().map(|r| r.display().to_string()),
        "dyad_version": build.dyad_version,
    });
    for (k, v) in extra {
        details[*k] = v.clone();
    }
    Provenance {
        git_commit: build.git_commit.clone(),
        host,
        details: details.to_string(),
    }
}
