//! The store: experiments, runs, jobs, params, metrics, artifacts, the model registry, in a
//! SQLite file (WAL, busy timeout) or a PostgreSQL database, chosen by the location it opens
//! ([`DbLocation`]); migrations (`migrations/sqlite/`, `migrations/postgres/`) are applied when
//! it opens. The API is blocking (a private current-thread tokio runtime), because its one
//! writer, the runner, is not async; the HTTP server calls it from blocking threads.

mod backend;
mod cancel;
mod dialect;
mod latest;
mod lease;
mod location;
#[cfg(test)]
mod migrations_in_step;
mod pages;
mod readers;
mod registry;
pub mod search;
mod tags;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use cancel::CancelOutcome;
pub use latest::RunLatest;
pub use lease::{LEASE_INTERVAL, LEASE_INTERVALS_TO_EXPIRY, LEASE_INTERVAL_MS_VAR};
pub use location::DbLocation;
pub use pages::{ExperimentName, MetricFilter, MetricPage, MetricPageRow, Page, RunFilter};
pub use registry::{DeploymentRow, GoldenCheck, ModelRow, ModelVersionRow, NewVersion};
pub use tags::LifecycleChange;

use backend::{on_pool, Pool};
use readers::Bind;
use std::borrow::Cow;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database {location}: {message}")]
    Db { location: DbLocation, message: String },
    #[error("database location {given:?}: {reason}")]
    Location { given: String, reason: String },
    #[error("{var}={value:?}: {reason}")]
    Setting {
        var: &'static str,
        value: String,
        reason: String,
    },
    /// The run's lease passed to another runner (this one did not renew it for
    /// [`LEASE_INTERVALS_TO_EXPIRY`] intervals): nothing was written, and its owner must stop.
    #[error(
        "run {run} in {location}: this runner lost its lease on the run, which another runner \
         took over (no renewal for {LEASE_INTERVALS_TO_EXPIRY} lease intervals: the process was \
         stopped or cut off from the database); it stops and writes nothing more to the run"
    )]
    LeaseLost { location: DbLocation, run: i64 },
    /// A command that only reads found no SQLite file where it was told to look.
    #[error("no database at {location}: run an experiment first (dyad run experiments/quick.toml), or point --db at one")]
    Missing { location: DbLocation },
}

pub struct Store {
    rt: tokio::runtime::Runtime,
    pool: Pool,
    /// SQLite's connections for single-statement reads ([`Store::read_row`]).
    readers: readers::Readers,
    location: DbLocation,
    /// This store's runner identity: the runs it claims are leased to this token.
    token: String,
    /// How often the runs this store claims are renewed (recorded with each claim).
    lease_interval: std::time::Duration,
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
    /// How many times its tags or deletion changed (migration 0006).
    pub revision: i64,
    /// When it was (soft) deleted; `None` while it is not.
    pub deleted_at: Option<String>,
    /// Wall seconds from creation to the end (queued time included), while unfinished `None`.
    pub seconds: Option<f64>,
    pub jobs_executed: i64,
    pub jobs_cached: i64,
    pub jobs_failed: i64,
    /// The sweep it is one combination of (migration 0008).
    pub sweep_id: Option<i64>,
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
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

/// One metric value with canonical JSON labels.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct MetricRow {
    pub key: String,
    pub value: f64,
    pub step: Option<i64>,
    pub labels: String,
}

/// A run's start and one metric's points ([`Store::metric_history`]).
#[derive(Clone, Debug, PartialEq)]
pub struct MetricHistory {
    pub created_at: String,
    pub points: Vec<MetricPoint>,
}

/// One recorded value of a metric, with its labels and when it was recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricPoint {
    pub labels: String,
    pub value: f64,
    pub step: Option<i64>,
    /// `YYYY-MM-DDTHH:MM:SS.fffZ`, as every time in the store.
    pub recorded_at: Option<String>,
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

/// Where a run came from ([`Store::origin`]).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct RunOrigin {
    /// JSON: the experiment file's path, seed, dataset hashes, who submitted it, overrides.
    pub details: String,
    /// The experiment's text as it was run (overrides applied) and its content hash.
    pub experiment_content: String,
    pub experiment_hash: String,
    pub host: String,
    pub git_commit: String,
}

/// An artifact of a run with the job that made it ([`Store::run_artifacts_by_job`]).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct JobArtifact {
    pub job: String,
    /// The job's fold parameter as JSON text (`"PT3"`, `"all"`), `None` for a job of no fold.
    pub fold: Option<String>,
    pub hash: String,
    pub path: String,
    pub bytes: i64,
    pub kind: String,
}

/// The columns of a [`RunRow`] and the tables they come from (`r`: runs, `e`: experiments).
const RUN_COLUMNS: &str =
    "r.id, e.name AS experiment, r.state, r.created_at, r.finished_at, r.git_commit, r.resumes, \
     r.revision, r.deleted_at, {run_seconds} AS seconds, \
     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state = 'succeeded') AS jobs_executed, \
     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state = 'cached') AS jobs_cached, \
     (SELECT COUNT(*) FROM jobs j WHERE j.run_id = r.id AND j.state IN ('failed', 'skipped')) AS jobs_failed, \
     r.sweep_id FROM runs r JOIN experiments e ON e.id = r.experiment_id";

/// The run ($1) is leased to this store's token ($2) (it may have ended since: its runner still
/// records what it knows), or queued (no runner has it yet, so there is nobody to fence off);
/// the row stays locked until the transaction ends, so a takeover cannot slip between this
/// check and the writes.
const HOLDS_LEASE: &str = "SELECT id FROM runs WHERE id = $1 \
     AND (owner_token = $2 OR (owner_token IS NULL AND state = 'queued')) {lock}";

/// In write transaction `$tx`: whether this store holds the lease of `$run` (see
/// [`HOLDS_LEASE`]); on `false` the caller writes nothing and returns.
macro_rules! holds_lease {
    ($tx:ident, $sql:expr, $run:expr, $token:expr) => {
        sqlx::query_scalar::<_, i64>($sql)
            .bind($run)
            .bind($token)
            .fetch_optional(&mut *$tx)
            .await?
            .is_some()
    };
}

/// The run's own parameters (no job: `job_name` is empty), inside a transaction.
macro_rules! insert_run_params {
    ($tx:ident, $run:expr, $params:expr) => {
        for (k, v) in $params {
            sqlx::query("INSERT INTO params (run_id, job_name, key, value) VALUES ($1, '', $2, $3)")
                .bind($run)
                .bind(k)
                .bind(v)
                .execute(&mut *$tx)
                .await?;
        }
    };
}

// After the macros above, which it uses.
mod sweeps;
pub use sweeps::{NewSweep, SweepRow};

/// A metric already recorded (same run, job, key, step and labels) is left as it is, with the
/// time it was first recorded.
const INSERT_METRIC: &str = "INSERT INTO metrics (run_id, job_id, key, value, step, labels, recorded_at) \
     VALUES ($1, $2, $3, $4, $5, $6, {now}) ON CONFLICT DO NOTHING";

pub struct Provenance {
    pub git_commit: String,
    pub host: String,
    /// JSON: seeds, dataset hashes, experiment file path.
    pub details: String,
    /// The experiment's own keys as it was written (the file with any overrides applied), each
    /// `lstm.epochs` with its value as JSON: the run's parameters without a job, recorded with
    /// the run itself, so a queued run has them too.
    pub params: Vec<(String, String)>,
}

/// How a job ended, for [`Store::record_metrics`].
struct JobEnd<'a> {
    state: &'a str,
    seconds: f64,
    stderr_tail: Option<&'a str>,
}

fn pid() -> i64 {
    std::process::id() as i64
}

impl Store {
    /// Opens (creating if needed) the SQLite database at `path` and applies pending migrations.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        Store::open_at(&DbLocation::from(path))
    }

    /// Opens the store at `location` (a SQLite file, created if needed, or a PostgreSQL
    /// database) and applies pending migrations.
    pub fn open_at(location: &DbLocation) -> Result<Store, StoreError> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| StoreError::Db {
                location: location.clone(),
                message: e.to_string(),
            })?;
        let lease_interval = lease::interval_from_env()?;
        let pool = rt.block_on(Pool::open(location))?;
        Ok(Store {
            rt,
            pool,
            readers: readers::Readers::new(
                location.sqlite_path().map(Path::to_path_buf),
                backend::CONNECTIONS as usize,
            ),
            location: location.clone(),
            token: lease::new_token(),
            lease_interval,
        })
    }

    /// Where this store lives.
    /// Like [`Store::open_at`], for commands that only read: a SQLite file that is not there is
    /// [`StoreError::Missing`] rather than a new empty database.
    pub fn open_existing(location: &DbLocation) -> Result<Store, StoreError> {
        if location.is_missing_file() {
            return Err(StoreError::Missing {
                location: location.clone(),
            });
        }
        Store::open_at(location)
    }

    pub fn location(&self) -> &DbLocation {
        &self.location
    }

    /// How many calls the store serves at once (its pool's connections): a caller with many
    /// requests lets this many in and keeps the others waiting on its side, where a wait costs
    /// no thread.
    pub fn connections(&self) -> usize {
        backend::CONNECTIONS as usize
    }

    fn err(&self, e: sqlx::Error) -> StoreError {
        self.fail(e.to_string())
    }

    fn fail(&self, message: String) -> StoreError {
        StoreError::Db {
            location: self.location.clone(),
            message,
        }
    }

    /// The statement that opens a transaction that writes (see [`dialect::Dialect::begin_write`]).
    fn begin_write(&self) -> &'static str {
        self.pool.dialect().begin_write()
    }

    /// `template` in this store's SQL dialect (see [`dialect`]).
    fn sql<'t>(&self, template: &'t str) -> Cow<'t, str> {
        self.pool.dialect().sql(template)
    }

    /// The experiment with this content, inserted on first sight.
    pub fn experiment(&self, name: &str, content: &str, content_hash: &str) -> Result<i64, StoreError> {
        on_pool!(self, |pool| async {
            sqlx::query(
                "INSERT INTO experiments (name, content_hash, content) VALUES ($1, $2, $3) \
                 ON CONFLICT DO NOTHING",
            )
            .bind(name)
            .bind(content_hash)
            .bind(content)
            .execute(pool)
            .await?;
            sqlx::query_scalar("SELECT id FROM experiments WHERE content_hash = $1")
                .bind(content_hash)
                .fetch_one(pool)
                .await
        })
    }

    /// Takes over the newest orphaned run of this experiment (see [`lease`]), if any:
    /// compare-and-set on its owner, so two runners never both take it.
    pub fn claim_resumable_run(&self, experiment_id: i64) -> Result<Option<i64>, StoreError> {
        for (id, owner, _) in self.orphaned_runs(Some(experiment_id))? {
            if self.take_over(id, owner.as_deref())? {
                return Ok(Some(id));
            }
        }
        Ok(None)
    }

    /// The running runs (of one experiment, or all) whose owner is gone: its lease expired, or
    /// it provably died on this machine ([`lease::owner_died_here`]). Without a cancel request
    /// for one experiment, newest first; else oldest first. `(id, owner token, cancel requested)`.
    fn orphaned_runs(&self, experiment: Option<i64>) -> Result<Vec<(i64, Option<String>, bool)>, StoreError> {
        let orphaned = lease::orphaned();
        let sql = self
            .sql(&format!(
                "SELECT id, owner_token, cancel_requested, {orphaned} FROM runs WHERE state = 'running' \
                 AND ($1 IS NULL OR (experiment_id = $1 AND cancel_requested = FALSE)) \
                 ORDER BY CASE WHEN $1 IS NULL THEN id ELSE -id END"
            ))
            .into_owned();
        let rows: Vec<(i64, Option<String>, bool, Option<bool>)> = on_pool!(self, |pool| {
            sqlx::query_as(&sql).bind(experiment).fetch_all(pool)
        })?;
        Ok(rows
            .into_iter()
            .filter(|(_, owner, _, expired)| {
                expired.unwrap_or(true) || lease::owner_died_here(owner.as_deref())
            })
            .map(|(id, owner, cancel, _)| (id, owner, cancel))
            .collect())
    }

    /// Takes the lease of run `id` from `owner`, found gone: compare-and-set on the owner, and
    /// again on its being gone (the owner may have renewed meanwhile).
    fn take_over(&self, id: i64, owner: Option<&str>) -> Result<bool, StoreError> {
        let orphaned = lease::orphaned();
        let sql = self
            .sql(&format!(
                "UPDATE runs SET owner_token = $3, heartbeat_at = {{now}}, lease_s = $4, runner_pid = $5, \
                 resumes = resumes + 1 WHERE id = $1 AND state = 'running' \
                 AND owner_token IS NOT DISTINCT FROM $2 AND ($6 OR {orphaned})"
            ))
            .into_owned();
        let taken = on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(id)
                .bind(owner)
                .bind(&self.token)
                .bind(self.lease_interval.as_secs_f64())
                .bind(pid())
                .bind(lease::owner_died_here(owner))
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })?;
        Ok(taken == 1)
    }

    /// A new running run, leased to this store, with its experiment's parameters.
    pub fn create_run(&self, experiment_id: i64, p: &Provenance) -> Result<i64, StoreError> {
        let sql = self.sql(
            "INSERT INTO runs (experiment_id, state, git_commit, host, provenance, runner_pid, \
             owner_token, heartbeat_at, lease_s) \
             VALUES ($1, 'running', $2, $3, $4, $5, $6, {now}, $7) RETURNING id",
        );
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let id: i64 = sqlx::query_scalar(&sql)
                .bind(experiment_id)
                .bind(&p.git_commit)
                .bind(&p.host)
                .bind(&p.details)
                .bind(pid())
                .bind(&self.token)
                .bind(self.lease_interval.as_secs_f64())
                .fetch_one(&mut *tx)
                .await?;
            insert_run_params!(tx, id, &p.params);
            tx.commit().await.map(|_| id)
        })
    }

    /// Ends a run this store holds the lease of, or a queued one ([`StoreError::LeaseLost`]
    /// otherwise).
    pub fn finish_run(&self, run: i64, state: &str) -> Result<(), StoreError> {
        let sql = self.sql(
            "UPDATE runs SET state = $1, finished_at = {now} \
             WHERE id = $2 AND (owner_token = $3 OR (owner_token IS NULL AND state = 'queued'))",
        );
        let updated = on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(state)
                .bind(run)
                .bind(&self.token)
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })?;
        self.held(run, updated == 1)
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
        let holds = self.sql(HOLDS_LEASE);
        let id = on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            if !holds_lease!(tx, &holds, run, &self.token) {
                return Ok(None);
            }
            sqlx::query(
                "INSERT INTO jobs (run_id, name, stage, cache_key, state) VALUES ($1, $2, $3, $4, 'pending') \
                 ON CONFLICT DO NOTHING",
            )
            .bind(run)
            .bind(name)
            .bind(stage)
            .bind(cache_key)
            .execute(&mut *tx)
            .await?;
            for (k, v) in params {
                sqlx::query(
                    "INSERT INTO params (run_id, job_name, key, value) VALUES ($1, $2, $3, $4) \
                     ON CONFLICT (run_id, job_name, key) DO UPDATE SET value = excluded.value",
                )
                .bind(run)
                .bind(name)
                .bind(k)
                .bind(v)
                .execute(&mut *tx)
                .await?;
            }
            let id: i64 = sqlx::query_scalar("SELECT id FROM jobs WHERE run_id = $1 AND name = $2")
                .bind(run)
                .bind(name)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(Some(id))
        })?;
        id.ok_or_else(|| self.lease_lost(run))
    }

    pub fn job_started(&self, run: i64, job: i64) -> Result<(), StoreError> {
        let holds = self.sql(HOLDS_LEASE);
        let sql = self.sql(
            "UPDATE jobs SET state = 'running', attempts = attempts + 1, started_at = {now} \
             WHERE id = $1 AND run_id = $2",
        );
        let held = on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            if !holds_lease!(tx, &holds, run, &self.token) {
                return Ok(false);
            }
            sqlx::query(&sql).bind(job).bind(run).execute(&mut *tx).await?;
            tx.commit().await.map(|_| true)
        })?;
        self.held(run, held)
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
        let end = JobEnd {
            state,
            seconds,
            stderr_tail,
        };
        self.record_metrics(run, job, Some(end), metrics)
    }

    /// Metrics of a job in one transaction, with the job's end when it has ended; nothing when
    /// this store no longer holds the run's lease.
    fn record_metrics(
        &self,
        run: i64,
        job: i64,
        end: Option<JobEnd>,
        metrics: &[MetricRow],
    ) -> Result<(), StoreError> {
        let finish = self.sql(
            "UPDATE jobs SET state = $1, seconds = $2, stderr_tail = $3, finished_at = {now} WHERE id = $4",
        );
        let holds = self.sql(HOLDS_LEASE);
        let insert = self.sql(INSERT_METRIC);
        let held = on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            if !holds_lease!(tx, &holds, run, &self.token) {
                return Ok(false);
            }
            if let Some(end) = &end {
                sqlx::query(&finish)
                    .bind(end.state)
                    .bind(end.seconds)
                    .bind(end.stderr_tail)
                    .bind(job)
                    .execute(&mut *tx)
                    .await?;
            }
            for m in metrics {
                sqlx::query(&insert)
                    .bind(run)
                    .bind(job)
                    .bind(&m.key)
                    .bind(m.value)
                    .bind(m.step)
                    .bind(&m.labels)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await.map(|_| true)
        })?;
        self.held(run, held)
    }

    /// Adds a run to the queue, with its experiment's parameters; a worker claims it later
    /// ([`Store::claim_queued_run`]).
    pub fn queue_run(&self, experiment_id: i64, p: &Provenance) -> Result<i64, StoreError> {
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO runs (experiment_id, state, git_commit, host, provenance) \
                 VALUES ($1, 'queued', $2, $3, $4) RETURNING id",
            )
            .bind(experiment_id)
            .bind(&p.git_commit)
            .bind(&p.host)
            .bind(&p.details)
            .fetch_one(&mut *tx)
            .await?;
            insert_run_params!(tx, id, &p.params);
            tx.commit().await.map(|_| id)
        })
    }

    fn queued_run(&self, id: i64) -> Result<Option<QueuedRun>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, QueuedRun>(
            "SELECT r.id, e.name AS experiment, e.content, r.provenance FROM runs r \
             JOIN experiments e ON e.id = r.experiment_id WHERE r.id = $1",
        )
        .bind(id)
        .fetch_optional(pool))
    }

    /// Takes the oldest queued run for this store in one statement, so two workers never
    /// claim the same run; its lease starts now.
    pub fn claim_queued_run(&self) -> Result<Option<QueuedRun>, StoreError> {
        let sql = self.sql(
            "UPDATE runs SET state = 'running', runner_pid = $1, owner_token = $2, heartbeat_at = {now}, \
             lease_s = $3 \
             WHERE id = (SELECT id FROM runs WHERE state = 'queued' ORDER BY id LIMIT 1 {skip_locked}) \
             AND state = 'queued' RETURNING id",
        );
        let claimed: Option<i64> = on_pool!(self, |pool| sqlx::query_scalar(&sql)
            .bind(pid())
            .bind(&self.token)
            .bind(self.lease_interval.as_secs_f64())
            .fetch_optional(pool))?;
        Ok(match claimed {
            Some(id) => self.queued_run(id)?,
            None => None,
        })
    }

    /// Takes over the oldest orphaned run of any experiment (its lease expired, whatever host
    /// its runner was on, or its runner provably died here; see [`lease`]), compare-and-set on
    /// its owner so two workers never both take it. Orphaned runs with a cancel request are
    /// marked cancelled instead (the request wins over resuming) and owned by nobody: their
    /// runner, should it wake, writes nothing more.
    pub fn claim_orphaned_run(&self) -> Result<Option<QueuedRun>, StoreError> {
        let orphaned = lease::orphaned();
        let cancel = self
            .sql(&format!(
                "UPDATE runs SET state = 'cancelled', finished_at = {{now}}, owner_token = NULL \
                 WHERE id = $1 AND state = 'running' AND owner_token IS NOT DISTINCT FROM $2 \
                 AND ($3 OR {orphaned})"
            ))
            .into_owned();
        for (id, owner, cancel_requested) in self.orphaned_runs(None)? {
            if cancel_requested {
                on_pool!(self, |pool| async {
                    sqlx::query(&cancel)
                        .bind(id)
                        .bind(owner.as_deref())
                        .bind(lease::owner_died_here(owner.as_deref()))
                        .execute(pool)
                        .await
                        .map(|_| ())
                })?;
            } else if self.take_over(id, owner.as_deref())? {
                return self.queued_run(id);
            }
        }
        Ok(None)
    }

    /// Sets `provenance.<key>` of a run to a JSON value (e.g. the dataset's file hashes once
    /// ingest has read them).
    pub fn add_provenance(&self, run: i64, key: &str, json: &str) -> Result<(), StoreError> {
        let sql = self.sql(
            "UPDATE runs SET provenance = {provenance_with} \
             WHERE id = $3 AND (owner_token = $4 OR (owner_token IS NULL AND state = 'queued'))",
        );
        let updated = on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(key)
                .bind(json)
                .bind(run)
                .bind(&self.token)
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })?;
        self.held(run, updated == 1)
    }

    pub fn provenance(&self, run: i64) -> Result<Option<String>, StoreError> {
        on_pool!(self, |pool| sqlx::query_scalar(
            "SELECT provenance FROM runs WHERE id = $1"
        )
        .bind(run)
        .fetch_optional(pool))
    }

    /// Where run `run` came from: its provenance details with the experiment's text and hash,
    /// the host and the git commit it was recorded with.
    pub fn origin(&self, run: i64) -> Result<Option<RunOrigin>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, RunOrigin>(
            "SELECT r.provenance AS details, e.content AS experiment_content, \
             e.content_hash AS experiment_hash, r.host, r.git_commit \
             FROM runs r JOIN experiments e ON e.id = r.experiment_id WHERE r.id = $1"
        )
        .bind(run)
        .fetch_optional(pool))
    }

    /// Records an artifact of the content-addressed store (once per hash).
    pub fn artifact(&self, a: &ArtifactRow) -> Result<(), StoreError> {
        on_pool!(self, |pool| async {
            sqlx::query(
                "INSERT INTO artifacts (hash, path, bytes, kind) VALUES ($1, $2, $3, $4) ON CONFLICT (hash) \
                 DO UPDATE SET path = excluded.path, bytes = excluded.bytes, kind = excluded.kind",
            )
            .bind(&a.hash)
            .bind(&a.path)
            .bind(a.bytes)
            .bind(&a.kind)
            .execute(pool)
            .await
            .map(|_| ())
        })
    }

    /// The artifacts made or reused by a run's jobs.
    pub fn run_artifacts(&self, run: i64) -> Result<Vec<ArtifactRow>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, ArtifactRow>(
            "SELECT a.hash, a.path, a.bytes, a.kind FROM artifacts a \
             JOIN jobs j ON j.cache_key = a.hash WHERE j.run_id = $1 ORDER BY j.id",
        )
        .bind(run)
        .fetch_all(pool))
    }

    /// A run's artifacts in job order, each with the job that made it and that job's fold
    /// parameter (`fold_name`, else `fold`) as recorded: JSON text, `None` for a job of no fold.
    pub fn run_artifacts_by_job(&self, run: i64) -> Result<Vec<JobArtifact>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, JobArtifact>(
            "SELECT j.name AS job, \
             (SELECT p.value FROM params p WHERE p.run_id = j.run_id AND p.job_name = j.name \
              AND p.key IN ('fold_name', 'fold') ORDER BY p.key DESC LIMIT 1) AS fold, \
             a.hash, a.path, a.bytes, a.kind FROM artifacts a \
             JOIN jobs j ON j.cache_key = a.hash WHERE j.run_id = $1 ORDER BY j.id",
        )
        .bind(run)
        .fetch_all(pool))
    }

    /// Metrics of a job that is still running, recorded as they arrive (readers see training
    /// curves live); the same rows at the job's end are not inserted twice.
    pub fn metrics_seen(&self, run: i64, job: i64, metrics: &[MetricRow]) -> Result<(), StoreError> {
        self.record_metrics(run, job, None, metrics)
    }

    pub fn runs(&self) -> Result<Vec<RunRow>, StoreError> {
        let sql = self
            .sql(&format!("SELECT {RUN_COLUMNS} ORDER BY r.id"))
            .into_owned();
        on_pool!(self, |pool| sqlx::query_as::<_, RunRow>(&sql).fetch_all(pool))
    }

    pub fn jobs(&self, run: i64) -> Result<Vec<JobRow>, StoreError> {
        on_pool!(self, |pool| {
            sqlx::query_as::<_, JobRow>(
            "SELECT id, name, stage, cache_key, state, attempts, seconds, stderr_tail, started_at, finished_at \
             FROM jobs WHERE run_id = $1 ORDER BY id",
        )
        .bind(run)
        .fetch_all(pool)
        })
    }

    /// A run's state and its metric rows with one of `keys` in recording order, or `None` when
    /// there is no such run. One query whose rows the database aggregates into one JSON text:
    /// sqlx hands each row over from SQLite's thread separately, and for a table's 80 rows
    /// those hand-overs cost more than the query. Values travel as text that round-trips
    /// every f64 exactly.
    pub fn run_metrics_with_keys(
        &self,
        run: i64,
        keys: &[&str],
    ) -> Result<Option<(String, Vec<MetricRow>)>, StoreError> {
        let placeholders: Vec<String> = (0..keys.len()).map(|i| format!("${}", i + 2)).collect();
        // No keys matches no row; PostgreSQL has no empty `IN ()`.
        let list = if keys.is_empty() {
            "NULL".to_string()
        } else {
            placeholders.join(", ")
        };
        let sql = self
            .sql(&format!(
                "SELECT r.state, (SELECT {{metric_rows_json}} FROM metrics m \
                 WHERE m.run_id = r.id AND m.key IN ({list})) FROM runs r WHERE r.id = $1"
            ))
            .into_owned();
        let found: Option<(String, String)> = on_pool!(self, |pool| {
            let mut q = sqlx::query_as(&sql).bind(run);
            for k in keys {
                q = q.bind(*k);
            }
            q.fetch_optional(pool)
        })?;
        let Some((state, rows)) = found else {
            return Ok(None);
        };
        Ok(Some((state, self.metric_rows_from_json(run, &rows)?)))
    }

    /// A metric value as the aggregations carry it: text that round-trips the f64 exactly.
    fn metric_value(&self, run: i64, key: &str, text: &str) -> Result<f64, StoreError> {
        text.parse::<f64>()
            .map_err(|e| self.fail(format!("metric {key} of run {run}: value {text:?}: {e}")))
    }

    /// The metric rows of run `run` from their `{metric_rows_json}` text (see [`dialect`]).
    pub(crate) fn metric_rows_from_json(&self, run: i64, json: &str) -> Result<Vec<MetricRow>, StoreError> {
        let rows: Vec<(String, String, Option<i64>, String)> =
            serde_json::from_str(json).map_err(|e| self.fail(format!("metric rows of run {run}: {e}")))?;
        rows.into_iter()
            .map(|(key, value, step, labels)| {
                let value = self.metric_value(run, &key, &value)?;
                Ok(MetricRow {
                    key,
                    value,
                    step,
                    labels,
                })
            })
            .collect()
    }

    /// Run `run`'s start and the points of its metric `key`, of the label set whose JSON text is
    /// `labels` (every label set when `None`), in recording order; `None` when there is no such
    /// run. One query, the rows aggregated into one JSON text by the database (see
    /// [`Store::run_metrics_with_keys`]); `(run_id, key, labels)` is indexed, and a label set
    /// given is a condition of its own so the database seeks it (an `IS NULL OR` would keep it
    /// to the key's rows).
    pub fn metric_history(
        &self,
        run: i64,
        key: &str,
        labels: Option<&str>,
    ) -> Result<Option<MetricHistory>, StoreError> {
        let of_labels = if labels.is_some() {
            " AND m.labels = $3"
        } else {
            ""
        };
        let sql = self
            .sql(&format!(
                "SELECT r.created_at, (SELECT {{metric_points_json}} FROM metrics m \
             WHERE m.run_id = r.id AND m.key = $2{of_labels}) FROM runs r WHERE r.id = $1",
            ))
            .into_owned();
        let mut binds = vec![Bind::Int(run), Bind::Text(key.into())];
        binds.extend(labels.map(|l| Bind::Text(l.into())));
        let Some(row) = self.read_row(&sql, &binds, 2)? else {
            return Ok(None);
        };
        let [Some(created_at), json] = <[Option<String>; 2]>::try_from(row).unwrap_or_default() else {
            return Err(self.fail(format!("metric {key} of run {run}: the run has no start time")));
        };
        let json = json.unwrap_or_else(|| "[]".into());
        type Point = (String, String, Option<i64>, Option<String>);
        let rows: Vec<Point> =
            serde_json::from_str(&json).map_err(|e| self.fail(format!("metric {key} of run {run}: {e}")))?;
        let points = rows
            .into_iter()
            .map(|(labels, value, step, recorded_at)| {
                let value = self.metric_value(run, key, &value)?;
                Ok(MetricPoint {
                    labels,
                    value,
                    step,
                    recorded_at,
                })
            })
            .collect::<Result<Vec<_>, StoreError>>()?;
        Ok(Some(MetricHistory { created_at, points }))
    }

    pub fn metrics(&self, run: i64) -> Result<Vec<MetricRow>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, MetricRow>(
            "SELECT key, value, step, labels FROM metrics WHERE run_id = $1 ORDER BY id",
        )
        .bind(run)
        .fetch_all(pool))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::testing::{each_backend, TestStore};
    use std::time::Duration;

    pub(crate) fn provenance() -> Provenance {
        Provenance {
            git_commit: "unknown".into(),
            host: "test".into(),
            details: "{}".into(),
            params: vec![],
        }
    }

    #[test]
    fn metrics_are_recorded_once_across_resumes() {
        each_backend(|s: &mut TestStore| {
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
            let (state, keyed) = s.run_metrics_with_keys(run, &["loss", "other"]).unwrap().unwrap();
            assert_eq!((state.as_str(), keyed), ("running", vec![m[1].clone()]));
            assert_eq!(s.run_metrics_with_keys(run + 1, &["loss"]).unwrap(), None);
            assert_eq!(s.job(run, "sync", "sync", "k1", &[]).unwrap(), job);
            // Its lease is fresh: no other runner may resume it, nor any once it is finished.
            let other = Store::open_at(s.location()).unwrap();
            assert_eq!(other.claim_resumable_run(e).unwrap(), None);
            s.finish_run(run, "succeeded").unwrap();
            assert_eq!(other.claim_resumable_run(e).unwrap(), None);
            assert!(
                !s.renew_lease(run).unwrap(),
                "a finished run has no lease to renew"
            );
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
            // Reopening applies no migration twice.
            s.reopen();
            assert_eq!(s.jobs(run).unwrap()[0].state, "succeeded");
        });
    }

    #[test]
    fn keyed_metrics_keep_every_value_exactly() {
        each_backend(|s| {
            let e = s.experiment("x", "x", "x").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            let job = s.job(run, "evaluate", "evaluate", "k", &[]).unwrap();
            let values = [
                0.1 + 0.2,
                1.0 / 3.0,
                1e-300,
                -2.5e300,
                f64::MIN_POSITIVE,
                5e-324,
                123_456_789.123_456_78,
                0.0,
            ];
            let rows: Vec<MetricRow> = values
                .iter()
                .enumerate()
                .map(|(i, v)| MetricRow {
                    key: "st_rmse".into(),
                    value: *v,
                    step: (i % 2 == 0).then_some(i as i64),
                    labels: format!(r#"{{"fold":"PT{i}","note":"quote \" and é"}}"#),
                })
                .collect();
            s.job_finished(run, job, "succeeded", 1.0, None, &rows).unwrap();
            let (_, got) = s.run_metrics_with_keys(run, &["st_rmse"]).unwrap().unwrap();
            assert_eq!(got, rows);
            assert_eq!(got, s.metrics(run).unwrap());
            // A run without such metrics, and no keys at all, give no rows (not an error).
            assert_eq!(
                s.run_metrics_with_keys(run, &["nope"]).unwrap(),
                Some(("running".into(), vec![]))
            );
            assert_eq!(
                s.run_metrics_with_keys(run, &[]).unwrap(),
                Some(("running".into(), vec![]))
            );
        });
    }

    #[test]
    fn queued_runs_are_claimed_once_in_order() {
        each_backend(|s| {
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
        });
    }

    /// Two workers (two stores on one database, as two processes are) claiming at once never
    /// take the same run, and between them take every one.
    #[test]
    fn concurrent_workers_claim_each_queued_run_once() {
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let queued: Vec<i64> = (0..30).map(|_| s.queue_run(e, &provenance()).unwrap()).collect();
            let other = Store::open_at(s.location()).unwrap();
            let stores: [&Store; 2] = [s, &other];
            let mut claimed: Vec<i64> = std::thread::scope(|scope| {
                let workers: Vec<_> = stores
                    .into_iter()
                    .map(|store| {
                        scope.spawn(move || {
                            std::iter::from_fn(|| store.claim_queued_run().unwrap().map(|q| q.id))
                                .collect::<Vec<_>>()
                        })
                    })
                    .collect();
                workers.into_iter().flat_map(|w| w.join().unwrap()).collect()
            });
            claimed.sort();
            assert_eq!(claimed, queued);
        });
    }

    /// A lease short enough that a test outwaits its expiry in about half a second.
    const SHORT_LEASE: Duration = Duration::from_millis(100);

    fn outwait_the_lease() {
        std::thread::sleep(SHORT_LEASE * (LEASE_INTERVALS_TO_EXPIRY + 2));
    }

    /// Issue 19.4: a serve worker whose run errored leaves the run `running`; a worker of the
    /// same process (another store on the database) must take it over, as `dyad run` would:
    /// one rule (the lease) for both.
    #[test]
    fn a_run_whose_runner_stopped_is_taken_over_by_a_worker_of_the_same_process() {
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let first = Store::open_at(s.location())
                .unwrap()
                .with_lease_interval(SHORT_LEASE);
            first.queue_run(e, &provenance()).unwrap();
            let run = first.claim_queued_run().unwrap().unwrap().id;
            let resumed = first.create_run(e, &provenance()).unwrap();
            // Its runner errors out here: nothing renews the runs any more.
            let worker = Store::open_at(s.location()).unwrap();
            assert_eq!(worker.claim_orphaned_run().unwrap(), None, "leases still fresh");
            assert_eq!(worker.claim_resumable_run(e).unwrap(), None, "leases still fresh");
            outwait_the_lease();
            assert_eq!(worker.claim_orphaned_run().unwrap().map(|q| q.id), Some(run));
            assert_eq!(worker.claim_resumable_run(e).unwrap(), Some(resumed));
            let resumes: Vec<i64> = worker.runs().unwrap().iter().map(|r| r.resumes).collect();
            assert_eq!(resumes, [1, 1]);
            // The new owner's lease is fresh: nobody takes the runs again.
            assert_eq!(s.claim_orphaned_run().unwrap(), None);
            assert_eq!(s.claim_resumable_run(e).unwrap(), None);
        });
    }

    /// Issue 19.5: liveness is the lease, not `/proc/<pid>` of this host: a run renewed by a
    /// runner on another host (whose pid means nothing here) is not taken over, and a run
    /// nobody renews is, even when its pid is a live process here (pid reuse). The runner that
    /// lost its run learns it and can write nothing more to it.
    #[test]
    fn liveness_is_the_lease_not_a_pid_on_this_host() {
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let owner = Store::open_at(s.location())
                .unwrap()
                .with_lease_interval(SHORT_LEASE);
            let remote = owner.create_run(e, &provenance()).unwrap();
            let stale = owner.create_run(e, &provenance()).unwrap();
            let job = owner.job(stale, "sync", "sync", "k", &[]).unwrap();
            let set_pid = |run: i64, pid: i64| {
                on_pool!(s, |pool| async {
                    sqlx::query("UPDATE runs SET runner_pid = $1, host = 'elsewhere' WHERE id = $2")
                        .bind(pid)
                        .bind(run)
                        .execute(pool)
                        .await
                        .map(|_| ())
                })
                .unwrap()
            };
            // Above Linux's pid_max: no process here, as for a runner on another machine.
            set_pid(remote, 1 << 23);
            // pid 1 is always alive here, as a reused pid is.
            set_pid(stale, 1);
            outwait_the_lease();
            assert!(owner.renew_lease(remote).unwrap(), "the remote runner renews");
            let worker = Store::open_at(s.location()).unwrap();
            assert_eq!(worker.claim_orphaned_run().unwrap().map(|q| q.id), Some(stale));
            assert_eq!(
                worker.claim_orphaned_run().unwrap(),
                None,
                "the remote run is alive"
            );
            // The stale run's first owner wakes up: it lost the run and writes nothing more.
            assert!(!owner.renew_lease(stale).unwrap());
            let lost = |r: Result<(), StoreError>| matches!(r, Err(StoreError::LeaseLost { run, .. }) if run == stale);
            let row = MetricRow {
                key: "rows".into(),
                value: 1.0,
                step: None,
                labels: "{}".into(),
            };
            assert!(lost(owner.job_started(stale, job)));
            assert!(lost(owner.metrics_seen(stale, job, std::slice::from_ref(&row))));
            assert!(lost(owner.job_finished(
                stale,
                job,
                "succeeded",
                1.0,
                None,
                std::slice::from_ref(&row)
            )));
            assert!(lost(owner.add_provenance(stale, "dataset", "{}")));
            assert!(lost(owner.job(stale, "ingest", "ingest", "k2", &[]).map(|_| ())));
            assert!(lost(owner.finish_run(stale, "failed")));
            let e = owner.finish_run(stale, "failed").unwrap_err().to_string();
            assert!(
                e.contains(&format!("run {stale}")) && e.contains("took over"),
                "{e}"
            );
            assert!(s.metrics(stale).unwrap().is_empty());
            assert_eq!(s.jobs(stale).unwrap()[0].state, "pending");
            assert_eq!(s.run(stale).unwrap().unwrap().state, "running");
            // Its new owner writes as usual.
            worker
                .job_finished(stale, job, "succeeded", 1.0, None, &[row])
                .unwrap();
            worker.finish_run(stale, "succeeded").unwrap();
            assert_eq!(s.metrics(stale).unwrap().len(), 1);
        });
    }

    /// A runner that provably died on this machine (its pid gone, or reused by a process
    /// started at another time) needs no lease expiry: `dyad run` after `kill -9` resumes at
    /// once. An owner on another machine keeps its fresh lease whatever its pid is here.
    #[test]
    fn a_runner_that_died_on_this_machine_is_orphaned_at_once() {
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let machine = s.token.split('/').next().unwrap().to_string();
            assert!(machine.contains("~pid:["), "{}", s.token);
            let mut gone = std::process::Command::new("true").spawn().unwrap();
            let gone_pid = gone.id();
            gone.wait().unwrap();
            // Killed and not reaped yet: a zombie is dead too.
            let mut zombie = std::process::Command::new("true").spawn().unwrap();
            let zombie_start = loop {
                let stat = std::fs::read_to_string(format!("/proc/{}/stat", zombie.id())).unwrap();
                let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
                if fields[0] == "Z" {
                    break fields[19].to_string();
                }
                std::thread::sleep(Duration::from_millis(5));
            };
            assert!(lease::owner_died_here(Some(&format!(
                "{machine}/{}/{zombie_start}/x",
                zombie.id()
            ))));
            zombie.wait().unwrap();
            let owners = [
                format!("{machine}/{gone_pid}/1/x"),
                // Our own pid, but started at another time: the pid was reused.
                format!("{machine}/{}/1/x", std::process::id()),
                format!("another-boot~pid:[1]/{gone_pid}/1/x"),
            ];
            let runs: Vec<i64> = owners
                .iter()
                .map(|owner| {
                    let run = s.create_run(e, &provenance()).unwrap();
                    on_pool!(s, |pool| async {
                        sqlx::query("UPDATE runs SET owner_token = $1 WHERE id = $2")
                            .bind(owner)
                            .bind(run)
                            .execute(pool)
                            .await
                            .map(|_| ())
                    })
                    .unwrap();
                    run
                })
                .collect();
            assert!(lease::owner_died_here(Some(&owners[0])) && lease::owner_died_here(Some(&owners[1])));
            assert!(!lease::owner_died_here(Some(&owners[2])) && !lease::owner_died_here(Some(&s.token)));
            assert!(!lease::owner_died_here(None) && !lease::owner_died_here(Some("garbage")));
            let worker = Store::open_at(s.location()).unwrap();
            assert_eq!(
                worker.claim_resumable_run(e).unwrap(),
                Some(runs[1]),
                "newest first"
            );
            assert_eq!(worker.claim_orphaned_run().unwrap().map(|q| q.id), Some(runs[0]));
            assert_eq!(
                worker.claim_orphaned_run().unwrap(),
                None,
                "the other machine's lease is fresh"
            );
        });
    }

    #[test]
    fn a_bad_lease_interval_setting_names_the_variable_and_the_range() {
        let interval = |v: &str| lease::interval_from(Some(v.to_string()));
        assert_eq!(interval("250").unwrap(), Duration::from_millis(250));
        assert_eq!(lease::interval_from(None).unwrap(), LEASE_INTERVAL);
        for bad in ["0", "5", "-1", "1.5", "soon", "3600001"] {
            let e = interval(bad).unwrap_err().to_string();
            assert!(
                e.starts_with(&format!("{LEASE_INTERVAL_MS_VAR}=\"{bad}\"")) && e.contains("10 to 3600000"),
                "{e}"
            );
        }
    }

    /// Both backends hand callers the same timestamp strings and a run's seconds from them.
    #[test]
    fn timestamps_are_utc_iso_with_milliseconds_on_every_backend() {
        let iso = |t: &str| {
            let b = t.as_bytes();
            t.len() == 24
                && t.ends_with('Z')
                && [4, 7].iter().all(|&i| b[i] == b'-')
                && b[10] == b'T'
                && [13, 16].iter().all(|&i| b[i] == b':')
                && b[19] == b'.'
                && t.chars().filter(|c| c.is_ascii_digit()).count() == 17
        };
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            let job = s.job(run, "sync", "sync", "k", &[]).unwrap();
            s.job_started(run, job).unwrap();
            assert_eq!(s.runs().unwrap()[0].seconds, None);
            std::thread::sleep(Duration::from_millis(20));
            s.job_finished(run, job, "succeeded", 0.5, Some("tail"), &[])
                .unwrap();
            s.finish_run(run, "succeeded").unwrap();
            let r = s.run(run).unwrap().unwrap();
            let j = &s.jobs(run).unwrap()[0];
            for t in [
                &r.created_at,
                r.finished_at.as_ref().unwrap(),
                j.started_at.as_ref().unwrap(),
                j.finished_at.as_ref().unwrap(),
            ] {
                assert!(iso(t), "{t:?} is not YYYY-MM-DDTHH:MM:SS.mmmZ");
            }
            let seconds = r.seconds.unwrap();
            assert!((0.015..60.0).contains(&seconds), "{seconds}");
            assert_eq!(
                (j.attempts, j.seconds, j.stderr_tail.as_deref()),
                (1, Some(0.5), Some("tail"))
            );
            assert_eq!((r.jobs_executed, r.jobs_cached, r.jobs_failed), (1, 0, 0));
        });
    }

    /// Every query is written with `$N` placeholders; SQLite must bind them by number (out of
    /// order, repeated), not by position, as PostgreSQL does.
    #[test]
    fn numbered_placeholders_bind_by_number() {
        each_backend(|s| {
            let got: String = on_pool!(s, |pool| sqlx::query_scalar(
                "SELECT CAST($2 AS TEXT) || CAST($1 AS TEXT) || CAST($2 AS TEXT)"
            )
            .bind("a")
            .bind("b")
            .fetch_one(pool))
            .unwrap();
            assert_eq!(got, "bab");
        });
    }

    #[test]
    fn locations_open_files_and_servers_and_say_what_to_fix() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("sub/dir/x.sqlite");
        let loc: DbLocation = format!("sqlite://{}", file.display()).parse().unwrap();
        let s = Store::open_at(&loc).unwrap();
        assert!(file.exists() && s.location() == &loc);
        drop(s);
        // Nothing listens on port 1: the error names the server (never its password) and the fix.
        let loc: DbLocation = "postgres://alice:s3cret@localhost:1/dyad".parse().unwrap();
        let e = Store::open_at(&loc).err().unwrap().to_string();
        assert!(e.contains("postgres://alice:***@localhost:1/dyad"), "{e}");
        assert!(
            e.contains("scripts/postgres start") && !e.contains("s3cret"),
            "{e}"
        );
    }
}
