//! The SQLite store: experiments, runs, jobs, params, metrics, artifacts. sqlx with WAL and a
//! busy timeout, migrations (`migrations/`) applied when the store opens. The API is blocking
//! (a private current-thread tokio runtime), because its one writer, the runner, is not async.

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions};
use sqlx::{Row, SqlitePool};
use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database {path}: {message}")]
    Db { path: PathBuf, message: String },
}

pub struct Store {
    rt: tokio::runtime::Runtime,
    pool: SqlitePool,
    path: PathBuf,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct RunRow {
    pub id: i64,
    pub experiment: String,
    pub state: String,
    pub created_at: String,
    pub finished_at: Option<String>,
    pub git_commit: String,
    pub resumes: i64,
    /// Wall seconds from creation to the end (queued time included), while unfinished `None`.
    pub seconds: Option<f64>,
    pub jobs_executed: i64,
    pub jobs_cached: i64,
    pub jobs_failed: i64,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct JobRow {
    pub id: i64,
    pub name: String,
    pub stage: String,
    pub cache_key: String,
    pub state: String,
    pub attempts: i64,
    pub seconds: Option<f64>,
    pub stderr_tail: Option<String>,
}

/// One metric value with canonical JSON labels.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct MetricRow {
    pub key: String,
    pub value: f64,
    pub step: Option<i64>,
    pub labels: String,
}

/// A run taken from the queue, with what a worker needs to execute it.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct QueuedRun {
    pub id: i64,
    pub experiment: String,
    pub content: String,
    pub provenance: String,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ArtifactRow {
    pub hash: String,
    pub path: String,
    pub bytes: i64,
    pub kind: String,
}

pub struct Provenance {
    pub git_commit: String,
    pub host: String,
    /// JSON: seeds, dataset hashes, experiment file path.
    pub details: String,
}

async fn queued_run(pool: &SqlitePool, id: i64) -> Result<Option<QueuedRun>, sqlx::Error> {
    sqlx::query_as::<_, QueuedRun>(
        "SELECT r.id, e.name AS experiment, e.content, r.provenance FROM runs r \
         JOIN experiments e ON e.id = r.experiment_id WHERE r.id = ?",
    )
    .bind(id)
    .fetch_optional(pool)
    .await
}

async fn insert_metrics(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    run: i64,
    job: i64,
    metrics: &[MetricRow],
) -> Result<(), sqlx::Error> {
    for m in metrics {
        sqlx::query("INSERT OR IGNORE INTO metrics (run_id, job_id, key, value, step, labels) VALUES (?, ?, ?, ?, ?, ?)")
            .bind(run)
            .bind(job)
            .bind(&m.key)
            .bind(m.value)
            .bind(m.step)
            .bind(&m.labels)
            .execute(&mut **tx)
            .await?;
    }
    Ok(())
}

impl Store {
    /// Opens (creating if needed) the database at `path` and applies pending migrations.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let err = |e: &dyn std::fmt::Display| StoreError::Db {
            path: path.into(),
            message: e.to_string(),
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(&e))?;
        }
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| err(&e))?;
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = rt
            .block_on(SqlitePoolOptions::new().max_connections(4).connect_with(options))
            .map_err(|e| err(&e))?;
        rt.block_on(sqlx::migrate!("../migrations").run(&pool))
            .map_err(|e| err(&e))?;
        Ok(Store {
            rt,
            pool,
            path: path.into(),
        })
    }

    fn err(&self, e: sqlx::Error) -> StoreError {
        StoreError::Db {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// The experiment with this content, inserted on first sight.
    pub fn experiment(&self, name: &str, content: &str, content_hash: &str) -> Result<i64, StoreError> {
        self.rt
            .block_on(async {
                sqlx::query(
                    "INSERT OR IGNORE INTO experiments (name, content_hash, content) VALUES (?, ?, ?)",
                )
                .bind(name)
                .bind(content_hash)
                .bind(content)
                .execute(&self.pool)
                .await?;
                sqlx::query("SELECT id FROM experiments WHERE content_hash = ?")
                    .bind(content_hash)
                    .fetch_one(&self.pool)
                    .await?
                    .try_get(0)
            })
            .map_err(|e| self.err(e))
    }

    /// The newest unfinished run of this experiment whose runner process is gone, if any.
    pub fn resumable_run(&self, experiment_id: i64) -> Result<Option<i64>, StoreError> {
        let rows = self
            .rt
            .block_on(
                sqlx::query("SELECT id, runner_pid FROM runs WHERE experiment_id = ? AND state = 'running' ORDER BY id DESC")
                    .bind(experiment_id)
                    .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))?;
        Ok(rows.iter().find_map(|r| {
            let pid: Option<i64> = r.try_get(1).ok();
            let alive = pid
                .is_some_and(|p| p as u32 != std::process::id() && Path::new(&format!("/proc/{p}")).exists());
            (!alive).then(|| r.try_get(0).ok()).flatten()
        }))
    }

    pub fn create_run(&self, experiment_id: i64, p: &Provenance) -> Result<i64, StoreError> {
        self.rt
            .block_on(async {
                sqlx::query("INSERT INTO runs (experiment_id, state, git_commit, host, provenance, runner_pid) VALUES (?, 'running', ?, ?, ?, ?)")
                    .bind(experiment_id)
                    .bind(&p.git_commit)
                    .bind(&p.host)
                    .bind(&p.details)
                    .bind(std::process::id() as i64)
                    .execute(&self.pool)
                    .await
                    .map(|r| r.last_insert_rowid())
            })
            .map_err(|e| self.err(e))
    }

    /// Takes over an unfinished run after its runner died.
    pub fn resume_run(&self, run: i64) -> Result<(), StoreError> {
        self.exec(
            sqlx::query("UPDATE runs SET runner_pid = ?, resumes = resumes + 1 WHERE id = ?")
                .bind(std::process::id() as i64)
                .bind(run),
        )
    }

    pub fn finish_run(&self, run: i64, state: &str) -> Result<(), StoreError> {
        self.exec(
            sqlx::query(
                "UPDATE runs SET state = ?, finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?",
            )
            .bind(state)
            .bind(run),
        )
    }

    fn exec<'q>(
        &self,
        q: sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments<'q>>,
    ) -> Result<(), StoreError> {
        self.rt
            .block_on(q.execute(&self.pool))
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// The job row of `name` in `run`, created as pending on first sight.
    pub fn job(
        &self,
        run: i64,
        name: &str,
        stage: &str,
        cache_key: &str,
        params: &[(String, String)],
    ) -> Result<i64, StoreError> {
        self.rt
            .block_on(async {
                sqlx::query("INSERT OR IGNORE INTO jobs (run_id, name, stage, cache_key, state) VALUES (?, ?, ?, ?, 'pending')")
                    .bind(run)
                    .bind(name)
                    .bind(stage)
                    .bind(cache_key)
                    .execute(&self.pool)
                    .await?;
                for (k, v) in params {
                    sqlx::query("INSERT OR REPLACE INTO params (run_id, job_name, key, value) VALUES (?, ?, ?, ?)")
                        .bind(run)
                        .bind(name)
                        .bind(k)
                        .bind(v)
                        .execute(&self.pool)
                        .await?;
                }
                sqlx::query("SELECT id FROM jobs WHERE run_id = ? AND name = ?").bind(run).bind(name).fetch_one(&self.pool).await?.try_get(0)
            })
            .map_err(|e| self.err(e))
    }

    pub fn job_started(&self, job: i64) -> Result<(), StoreError> {
        self.exec(
            sqlx::query("UPDATE jobs SET state = 'running', attempts = attempts + 1, started_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?")
                .bind(job),
        )
    }

    /// Records a job's end and its metrics in one transaction; metrics already recorded (a
    /// resumed run) are ignored, so none is lost or duplicated.
    pub fn job_finished(
        &self,
        run: i64,
        job: i64,
        state: &str,
        seconds: f64,
        stderr_tail: Option<&str>,
        metrics: &[MetricRow],
    ) -> Result<(), StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                sqlx::query("UPDATE jobs SET state = ?, seconds = ?, stderr_tail = ?, finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?")
                    .bind(state)
                    .bind(seconds)
                    .bind(stderr_tail)
                    .bind(job)
                    .execute(&mut *tx)
                    .await?;
                insert_metrics(&mut tx, run, job, metrics).await?;
                tx.commit().await
            })
            .map_err(|e| self.err(e))
    }

    /// Adds a run to the queue; a worker claims it later ([`Store::claim_queued_run`]).
    pub fn queue_run(&self, experiment_id: i64, p: &Provenance) -> Result<i64, StoreError> {
        self.rt
            .block_on(async {
                sqlx::query("INSERT INTO runs (experiment_id, state, git_commit, host, provenance) VALUES (?, 'queued', ?, ?, ?)")
                    .bind(experiment_id)
                    .bind(&p.git_commit)
                    .bind(&p.host)
                    .bind(&p.details)
                    .execute(&self.pool)
                    .await
                    .map(|r| r.last_insert_rowid())
            })
            .map_err(|e| self.err(e))
    }

    /// Takes the oldest queued run for this process in one statement, so two workers never
    /// claim the same run.
    pub fn claim_queued_run(&self) -> Result<Option<QueuedRun>, StoreError> {
        self.rt
            .block_on(async {
                let claimed: Option<i64> = sqlx::query_scalar(
                    "UPDATE runs SET state = 'running', runner_pid = ? \
                     WHERE id = (SELECT id FROM runs WHERE state = 'queued' ORDER BY id LIMIT 1) AND state = 'queued' \
                     RETURNING id",
                )
                .bind(std::process::id() as i64)
                .fetch_optional(&self.pool)
                .await?;
                let Some(id) = claimed else { return Ok(None) };
                queued_run(&self.pool, id).await
            })
            .map_err(|e| self.err(e))
    }

    /// Takes over a running run whose runner process is gone (any experiment), compare-and-set
    /// on the dead pid so two workers never both take it.
    pub fn claim_orphaned_run(&self) -> Result<Option<QueuedRun>, StoreError> {
        self.rt
            .block_on(async {
                let rows: Vec<(i64, Option<i64>)> =
                    sqlx::query_as("SELECT id, runner_pid FROM runs WHERE state = 'running' ORDER BY id")
                        .fetch_all(&self.pool)
                        .await?;
                for (id, pid) in rows {
                    if pid.is_some_and(|p| Path::new(&format!("/proc/{p}")).exists()) {
                        continue;
                    }
                    let taken = sqlx::query(
                        "UPDATE runs SET runner_pid = ?, resumes = resumes + 1 WHERE id = ? AND state = 'running' AND runner_pid IS ?",
                    )
                    .bind(std::process::id() as i64)
                    .bind(id)
                    .bind(pid)
                    .execute(&self.pool)
                    .await?
                    .rows_affected();
                    if taken == 1 {
                        return queued_run(&self.pool, id).await;
                    }
                }
                Ok(None)
            })
            .map_err(|e| self.err(e))
    }

    /// Sets `provenance.<key>` of a run to a JSON value (e.g. the dataset's file hashes once
    /// ingest has read them).
    pub fn add_provenance(&self, run: i64, key: &str, json: &str) -> Result<(), StoreError> {
        self.exec(
            sqlx::query("UPDATE runs SET provenance = json_set(provenance, '$.' || ?, json(?)) WHERE id = ?")
                .bind(key)
                .bind(json)
                .bind(run),
        )
    }

    pub fn provenance(&self, run: i64) -> Result<Option<String>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_scalar("SELECT provenance FROM runs WHERE id = ?")
                    .bind(run)
                    .fetch_optional(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    /// Records an artifact of the content-addressed store (once per hash).
    pub fn artifact(&self, a: &ArtifactRow) -> Result<(), StoreError> {
        self.exec(
            sqlx::query("INSERT OR REPLACE INTO artifacts (hash, path, bytes, kind) VALUES (?, ?, ?, ?)")
                .bind(&a.hash)
                .bind(&a.path)
                .bind(a.bytes)
                .bind(&a.kind),
        )
    }

    /// The artifacts made or reused by a run's jobs.
    pub fn run_artifacts(&self, run: i64) -> Result<Vec<ArtifactRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as::<_, ArtifactRow>(
                    "SELECT a.hash, a.path, a.bytes, a.kind FROM artifacts a \
                     JOIN jobs j ON j.cache_key = a.hash WHERE j.run_id = ? ORDER BY j.id",
                )
                .bind(run)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    /// Metrics of a job that is still running, recorded as they arrive (readers see training
    /// curves live); the same rows at the job's end are not inserted twice.
    pub fn metrics_seen(&self, run: i64, job: i64, metrics: &[MetricRow]) -> Result<(), StoreError> {
        self.rt
            .block_on(async {
                let mut tx = self.pool.begin().await?;
                insert_metrics(&mut tx, run, job, metrics).await?;
                tx.commit().await
            })
            .map_err(|e| self.err(e))
    }

    pub fn runs(&self) -> Result<Vec<RunRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as::<_, RunRow>(
                    "SELECT r.id, e.name AS experiment, r.state, r.created_at, r.finished_at, r.git_commit, r.resumes, \
                     (julianday(r.finished_at) - julianday(r.created_at)) * 86400.0 AS seconds, \
                     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state = 'succeeded') AS jobs_executed, \
                     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state = 'cached') AS jobs_cached, \
                     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state IN ('failed', 'skipped')) AS jobs_failed \
                     FROM runs r JOIN experiments e ON e.id = r.experiment_id ORDER BY r.id",
                )
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn jobs(&self, run: i64) -> Result<Vec<JobRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as::<_, JobRow>(
                    "SELECT id, name, stage, cache_key, state, attempts, seconds, stderr_tail FROM jobs WHERE run_id = ? ORDER BY id",
                )
                .bind(run)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }

    pub fn metrics(&self, run: i64) -> Result<Vec<MetricRow>, StoreError> {
        self.rt
            .block_on(
                sqlx::query_as::<_, MetricRow>(
                    "SELECT key, value, step, labels FROM metrics WHERE run_id = ? ORDER BY id",
                )
                .bind(run)
                .fetch_all(&self.pool),
            )
            .map_err(|e| self.err(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn provenance() -> Provenance {
        Provenance {
            git_commit: "unknown".into(),
            host: "test".into(),
            details: "{}".into(),
        }
    }

    #[test]
    fn metrics_are_recorded_once_across_resumes() {
        let tmp = std::env::temp_dir().join(format!("dyad-store-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        let s = Store::open(&tmp).unwrap();
        let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
        assert_eq!(s.experiment("quick", "name = \"quick\"", "abc").unwrap(), e);
        let run = s.create_run(e, &provenance()).unwrap();
        let job = s
            .job(run, "sync", "sync", "k1", &[("rate_hz".into(), "333".into())])
            .unwrap();
        let m = vec![
            MetricRow {
                key: "rows".into(),
                value: 1.0,
                step: None,
                labels: "{}".into(),
            },
            MetricRow {
                key: "loss".into(),
                value: 0.5,
                step: Some(1),
                labels: "{\"fold\":\"1\"}".into(),
            },
        ];
        s.job_finished(run, job, "succeeded", 1.0, None, &m).unwrap();
        s.job_finished(run, job, "succeeded", 1.0, None, &m).unwrap();
        assert_eq!(s.metrics(run).unwrap().len(), 2);
        assert_eq!(s.job(run, "sync", "sync", "k1", &[]).unwrap(), job);
        // Our own pid is "alive", so the run is not resumable by us... but it is by a new process.
        assert_eq!(s.resumable_run(e).unwrap(), Some(run));
        s.finish_run(run, "succeeded").unwrap();
        assert_eq!(s.resumable_run(e).unwrap(), None);
        assert_eq!(s.runs().unwrap()[0].state, "succeeded");
        s.add_provenance(run, "dataset", r#"{"files": {"a.csv": "ff"}}"#)
            .unwrap();
        let p: serde_json::Value = serde_json::from_str(&s.provenance(run).unwrap().unwrap()).unwrap();
        assert_eq!(p["dataset"]["files"]["a.csv"], "ff");
        let a = ArtifactRow {
            hash: "k1".into(),
            path: "/tmp/objects/k1".into(),
            bytes: 10,
            kind: "sync".into(),
        };
        s.artifact(&a).unwrap();
        s.artifact(&a).unwrap();
        assert_eq!(s.run_artifacts(run).unwrap(), vec![a]);
        drop(s);
        // Reopening applies no migration twice.
        let s = Store::open(&tmp).unwrap();
        assert_eq!(s.jobs(run).unwrap()[0].state, "succeeded");
        let _ = std::fs::remove_file(&tmp);
    }

    #[test]
    fn queued_runs_are_claimed_once_in_order() {
        let tmp = std::env::temp_dir().join(format!("dyad-queue-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        let s = Store::open(&tmp).unwrap();
        let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
        let first = s.queue_run(e, &provenance()).unwrap();
        let second = s.queue_run(e, &provenance()).unwrap();
        assert_eq!(s.runs().unwrap()[0].state, "queued");
        let a = s.claim_queued_run().unwrap().unwrap();
        assert_eq!(
            (a.id, a.experiment.as_str(), a.content.as_str()),
            (first, "quick", "name = \"quick\"")
        );
        assert_eq!(s.claim_queued_run().unwrap().unwrap().id, second);
        assert_eq!(s.claim_queued_run().unwrap(), None);
        assert!(s.runs().unwrap().iter().all(|r| r.state == "running"));
        let _ = std::fs::remove_file(&tmp);
    }
}
