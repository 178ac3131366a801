//! The artifact store's folders as the runner uses them (ARCHITECTURE 4.4), whichever executor
//! runs the jobs: `objects/<key>` holds finished outputs, `staging/` the attempts under way,
//! `scratch/<key>` what one attempt leaves for the next, `locks/<key>` who runs a key now. An
//! output becomes an object by one rename after its files and its completion record are on
//! disk, and only an object whose record matches is a cache hit, so a crash never leaves a
//! complete-looking artifact.

use crate::completion;
use crate::exec::{JobOutcome, JobState, RunError};
use crate::job_lock::JobLock;
use crate::plan::{ContentHash, PlannedJob};
use crate::spec::Metric;
use std::path::{Path, PathBuf};

/// A job's metrics kept next to its output, so a cache hit records them again for a new run.
const METRICS_FILE: &str = "metrics.jsonl";

/// Creates the store's folders and clears what dead runners left in `staging/`; returns the
/// store's root, made absolute when asked.
pub(crate) fn open(root: &Path, absolute: bool) -> Result<PathBuf, RunError> {
    for sub in ["objects", "staging"] {
        let p = root.join(sub);
        std::fs::create_dir_all(&p).map_err(RunError::store(&p))?;
    }
    let root = match absolute {
        true => root.canonicalize().map_err(RunError::store(root))?,
        false => root.to_path_buf(),
    };
    remove_dead_staging(&root.join("staging"));
    Ok(root)
}

pub(crate) fn object(artifacts: &Path, key: &ContentHash) -> PathBuf {
    artifacts.join("objects").join(&key.0)
}

/// Whether the key's object is there and complete (its files match its completion record).
pub(crate) fn is_complete(artifacts: &Path, key: &ContentHash) -> bool {
    completion::check(&object(artifacts, key)).is_ok()
}

pub(crate) fn scratch(artifacts: &Path, key: &ContentHash) -> PathBuf {
    artifacts.join("scratch").join(&key.0)
}

fn read_metrics(dir: &Path) -> Vec<Metric> {
    std::fs::read_to_string(dir.join(METRICS_FILE))
        .unwrap_or_default()
        .lines()
        .filter_map(Metric::parse)
        .collect()
}

/// Local staging folders are named `<key>.<runner pid>...`; those of runners that are gone
/// (killed mid-job) are garbage once no attempt holds the key's lock. Slurm's (`<key>.slurm`)
/// are not: their tasks may still run.
fn remove_dead_staging(staging: &Path) {
    let Some(artifacts) = staging.parent() else {
        return;
    };
    for entry in std::fs::read_dir(staging).into_iter().flatten().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let mut parts = name.split('.');
        let key = ContentHash(parts.next().unwrap_or_default().into());
        let pid = parts.next().and_then(|p| p.parse::<u32>().ok());
        let dead = |p: u32| p != std::process::id() && !Path::new(&format!("/proc/{p}")).exists();
        if pid.is_some_and(dead) && matches!(JobLock::try_take(artifacts, &key), Ok(Some(_))) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
}

/// Makes a succeeded attempt's output the job's object, with its metrics: every file and the
/// folder flushed to disk, the completion record written last, then one rename. An object
/// already there stays when it is complete (another runner finished the same key first: same
/// content) and is replaced when it is not (a crash or a full disk cut it short).
pub(crate) fn commit(
    artifacts: &Path,
    key: &ContentHash,
    staging: &Path,
    metrics: &[Metric],
) -> Result<(), RunError> {
    let obj = object(artifacts, key);
    let lines: String = metrics.iter().map(|m| m.line() + "\n").collect();
    let out_dir = staging.join("out");
    std::fs::create_dir_all(&out_dir).map_err(RunError::store(&out_dir))?;
    dyad_files::write(&out_dir.join(METRICS_FILE), lines.as_bytes()).map_err(RunError::store(&out_dir))?;
    completion::write(&out_dir).map_err(RunError::store(&out_dir))?;
    dyad_files::sync_tree(&out_dir).map_err(RunError::store(&out_dir))?;
    if obj.exists() {
        if completion::check(&obj).is_ok() {
            return Ok(());
        }
        return dyad_files::replace_dir(&out_dir, &obj).map_err(RunError::store(&obj));
    }
    std::fs::rename(&out_dir, &obj).map_err(RunError::store(&obj))?;
    let objects = artifacts.join("objects");
    dyad_files::sync_dir(&objects).map_err(RunError::store(&objects))
}

/// After an attempt: its staging folder goes; the scratch folder only once the job succeeded,
/// since a retried training resumes from its checkpoint there.
pub(crate) fn clean_up(artifacts: &Path, key: &ContentHash, staging: &Path, succeeded: bool) {
    let _ = std::fs::remove_dir_all(staging);
    if succeeded {
        let _ = std::fs::remove_dir_all(scratch(artifacts, key));
    }
}

/// A job's outcome; one with an object brings the metrics stored with it.
pub(crate) fn outcome(job: &PlannedJob, artifacts: &Path, state: JobState, seconds: f64) -> JobOutcome {
    let output = object(artifacts, &job.key);
    let metrics = match state {
        JobState::Cached | JobState::Executed => read_metrics(&output),
        JobState::Failed { .. } | JobState::Skipped { .. } => vec![],
    };
    JobOutcome {
        name: job.name.clone(),
        stage: job.stage,
        key: job.key.clone(),
        state,
        seconds,
        metrics,
        output,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job_slot::test_job as job;

    #[test]
    fn a_commit_moves_the_output_with_its_metrics_and_tolerates_a_faster_runner() {
        let dir = tempfile::tempdir().unwrap();
        let a = job("a", &[]);
        open(dir.path(), false).unwrap();
        let staging = dir.path().join("staging/x");
        std::fs::create_dir_all(staging.join("out")).unwrap();
        std::fs::write(staging.join("out/result"), "1").unwrap();
        commit(dir.path(), &a.key, &staging, &[Metric::new("loss", 0.5)]).unwrap();
        let done = outcome(&a, dir.path(), JobState::Executed, 1.0);
        assert_eq!(done.metrics, vec![Metric::new("loss", 0.5)]);
        assert!(done.output.join("result").is_file());
        // Another runner's attempt of the same key ends later: its object stands.
        std::fs::create_dir_all(staging.join("out")).unwrap();
        commit(dir.path(), &a.key, &staging, &[]).unwrap();
        assert!(done.output.join("result").is_file());
        let failed = JobState::Failed {
            exit: "exit code 1".into(),
            stderr_tail: String::new(),
        };
        assert!(outcome(&a, dir.path(), failed, 1.0).metrics.is_empty());
    }

    #[test]
    fn only_dead_runners_staging_folders_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let staging = dir.path().join("staging");
        // No process has pid 2^22 + 1 (above Linux's pid_max ceiling).
        let names = [
            "k.4194305".to_string(),
            format!("k.{}", std::process::id()),
            "k.slurm".into(),
        ];
        for name in &names {
            std::fs::create_dir_all(staging.join(name)).unwrap();
        }
        open(dir.path(), false).unwrap();
        assert!(!staging.join(&names[0]).exists());
        assert!(staging.join(&names[1]).exists() && staging.join(&names[2]).exists());
    }

    #[test]
    fn after_an_attempt_scratch_stays_until_the_job_succeeded() {
        let dir = tempfile::tempdir().unwrap();
        let key = ContentHash::of(b"k");
        let staging = dir.path().join("staging/k.1");
        for d in [&staging, &scratch(dir.path(), &key)] {
            std::fs::create_dir_all(d).unwrap();
        }
        clean_up(dir.path(), &key, &staging, false);
        assert!(!staging.exists() && scratch(dir.path(), &key).exists());
        clean_up(dir.path(), &key, &staging, true);
        assert!(!scratch(dir.path(), &key).exists());
    }
}
