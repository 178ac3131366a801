//! The model registry: a run's robot bundle registered under a name gets the next version;
//! aliases (`robot`, `staging`) point at versions; every alias change is appended to the
//! deployments log (who, when, from which version to which). Whether a bundle's golden vectors
//! reproduce is checked outside the store (it needs libtorch) and recorded here.

use crate::backend::on_pool;
use crate::{ArtifactRow, Store, StoreError};

/// The outcome of running a bundle's module on its golden input.
#[derive(Clone, Debug, PartialEq)]
pub struct GoldenCheck {
    pub passed: bool,
    pub max_abs_diff: Option<f64>,
    /// What the check said (the verifier's own words when it failed).
    pub message: String,
}

pub struct NewVersion<'a> {
    pub model: &'a str,
    pub run: i64,
    pub artifact_hash: &'a str,
    pub registered_by: &'a str,
    pub golden: &'a GoldenCheck,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ModelVersionRow {
    pub id: i64,
    pub model: String,
    pub version: i64,
    pub run_id: i64,
    pub artifact_hash: String,
    /// The bundle's folder in the artifact store.
    pub artifact_path: String,
    pub registered_by: String,
    pub created_at: String,
    pub golden_passed: bool,
    pub golden_max_abs_diff: Option<f64>,
    pub golden_message: String,
    pub golden_checked_at: String,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ModelRow {
    pub name: String,
    pub created_at: String,
    pub versions: i64,
    pub latest_version: Option<i64>,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct DeploymentRow {
    pub id: i64,
    pub model: String,
    pub alias: String,
    pub from_version: Option<i64>,
    pub to_version: i64,
    pub actor: String,
    pub at: String,
}

const VERSION_COLUMNS: &str = "v.id, m.name AS model, v.version, v.run_id, v.artifact_hash, a.path AS artifact_path, \
     v.registered_by, v.created_at, v.golden_passed, v.golden_max_abs_diff, v.golden_message, v.golden_checked_at \
     FROM model_versions v JOIN models m ON m.id = v.model_id JOIN artifacts a ON a.hash = v.artifact_hash";

const MODEL_COLUMNS: &str = "m.name, m.created_at, \
     (SELECT COUNT(*) FROM model_versions v WHERE v.model_id = m.id) AS versions, \
     (SELECT MAX(version) FROM model_versions v WHERE v.model_id = m.id) AS latest_version FROM models m";

const DEPLOYMENT_COLUMNS: &str =
    "d.id, m.name AS model, d.alias, d.from_version, d.to_version, d.actor, d.at \
     FROM deployments d JOIN models m ON m.id = d.model_id";

impl Store {
    /// The robot bundle (artifact of the `package` job) a run made or reused, if any.
    pub fn run_bundle(&self, run: i64) -> Result<Option<ArtifactRow>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, ArtifactRow>(
            "SELECT a.hash, a.path, a.bytes, a.kind FROM jobs j JOIN artifacts a ON a.hash = j.cache_key \
             WHERE j.run_id = $1 AND j.stage = 'package' AND j.state IN ('succeeded', 'cached') \
             ORDER BY j.id DESC LIMIT 1",
        )
        .bind(run)
        .fetch_optional(pool))
    }

    /// Registers a bundle as the next version of `model` (created on first use). Two
    /// registrations never get the same version: in SQLite the transaction is immediate, so it
    /// holds the database's write lock from its start (waiting for another writer up to the busy
    /// timeout); in PostgreSQL the model's row is locked until the transaction ends.
    pub fn register_version(&self, v: &NewVersion) -> Result<ModelVersionRow, StoreError> {
        let lock = self.sql("SELECT id FROM models WHERE name = $1 {lock}");
        let row_sql = format!("SELECT {VERSION_COLUMNS} WHERE v.id = $1");
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            sqlx::query("INSERT INTO models (name) VALUES ($1) ON CONFLICT DO NOTHING")
                .bind(v.model)
                .execute(&mut *tx)
                .await?;
            let model_id: i64 = sqlx::query_scalar(&lock)
                .bind(v.model)
                .fetch_one(&mut *tx)
                .await?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO model_versions (model_id, version, run_id, artifact_hash, registered_by, \
                 golden_passed, golden_max_abs_diff, golden_message) \
                 SELECT $1, COALESCE(MAX(version), 0) + 1, $2, $3, $4, $5, $6, $7 \
                 FROM model_versions WHERE model_id = $1 RETURNING id",
            )
            .bind(model_id)
            .bind(v.run)
            .bind(v.artifact_hash)
            .bind(v.registered_by)
            .bind(v.golden.passed)
            .bind(v.golden.max_abs_diff)
            .bind(&v.golden.message)
            .fetch_one(&mut *tx)
            .await?;
            let row = sqlx::query_as::<_, ModelVersionRow>(&row_sql)
                .bind(id)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(row)
        })
    }

    /// A fresh golden check of a version (each promotion checks the bundle again).
    pub fn record_golden(&self, version_id: i64, g: &GoldenCheck) -> Result<(), StoreError> {
        let sql = self.sql(
            "UPDATE model_versions SET golden_passed = $1, golden_max_abs_diff = $2, golden_message = $3, \
             golden_checked_at = {now} WHERE id = $4",
        );
        on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(g.passed)
                .bind(g.max_abs_diff)
                .bind(&g.message)
                .bind(version_id)
                .execute(pool)
                .await
                .map(|_| ())
        })
    }

    pub fn models(&self) -> Result<Vec<ModelRow>, StoreError> {
        let sql = format!("SELECT {MODEL_COLUMNS} ORDER BY m.name");
        on_pool!(self, |pool| sqlx::query_as::<_, ModelRow>(&sql).fetch_all(pool))
    }

    pub fn model(&self, name: &str) -> Result<Option<ModelRow>, StoreError> {
        let sql = format!("SELECT {MODEL_COLUMNS} WHERE m.name = $1");
        on_pool!(self, |pool| sqlx::query_as::<_, ModelRow>(&sql)
            .bind(name)
            .fetch_optional(pool))
    }

    pub fn model_versions(&self, name: &str) -> Result<Vec<ModelVersionRow>, StoreError> {
        let sql = format!("SELECT {VERSION_COLUMNS} WHERE m.name = $1 ORDER BY v.version");
        on_pool!(self, |pool| sqlx::query_as::<_, ModelVersionRow>(&sql)
            .bind(name)
            .fetch_all(pool))
    }

    pub fn model_version(&self, name: &str, version: i64) -> Result<Option<ModelVersionRow>, StoreError> {
        let sql = format!("SELECT {VERSION_COLUMNS} WHERE m.name = $1 AND v.version = $2");
        on_pool!(self, |pool| sqlx::query_as::<_, ModelVersionRow>(&sql)
            .bind(name)
            .bind(version)
            .fetch_optional(pool))
    }

    /// `(alias, version)` pairs of a model.
    pub fn aliases(&self, name: &str) -> Result<Vec<(String, i64)>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as(
            "SELECT a.alias, v.version FROM model_aliases a JOIN models m ON m.id = a.model_id \
             JOIN model_versions v ON v.id = a.version_id WHERE m.name = $1 ORDER BY a.alias",
        )
        .bind(name)
        .fetch_all(pool))
    }

    /// The version an alias points at.
    pub fn alias_version(&self, name: &str, alias: &str) -> Result<Option<ModelVersionRow>, StoreError> {
        let sql = format!(
            "SELECT {VERSION_COLUMNS} JOIN model_aliases al ON al.version_id = v.id AND al.model_id = m.id \
             WHERE m.name = $1 AND al.alias = $2"
        );
        on_pool!(self, |pool| sqlx::query_as::<_, ModelVersionRow>(&sql)
            .bind(name)
            .bind(alias)
            .fetch_optional(pool))
    }

    /// Points `alias` of the version's model at it and appends the change to the deployments
    /// log in one transaction. Two changes of one alias never log the same previous version:
    /// in SQLite the transaction is immediate, so it holds the write lock before it reads (a
    /// deferred one that read first would fail at once with SQLITE_BUSY beside another writer,
    /// issue 19.7); in PostgreSQL the model's row is locked first.
    pub fn set_alias(
        &self,
        v: &ModelVersionRow,
        alias: &str,
        actor: &str,
    ) -> Result<DeploymentRow, StoreError> {
        let lock = self.sql(
            "SELECT id FROM models WHERE id = (SELECT model_id FROM model_versions WHERE id = $1) {lock}",
        );
        let row_sql = format!("SELECT {DEPLOYMENT_COLUMNS} WHERE d.id = $1");
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let model_id: i64 = sqlx::query_scalar(&lock).bind(v.id).fetch_one(&mut *tx).await?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO deployments (model_id, alias, from_version, to_version, actor) VALUES ($1, $2, \
                 (SELECT mv.version FROM model_aliases a JOIN model_versions mv ON mv.id = a.version_id \
                  WHERE a.model_id = $1 AND a.alias = $2), $3, $4) RETURNING id",
            )
            .bind(model_id)
            .bind(alias)
            .bind(v.version)
            .bind(actor)
            .fetch_one(&mut *tx)
            .await?;
            sqlx::query(
                "INSERT INTO model_aliases (model_id, alias, version_id) VALUES ($1, $2, $3) \
                 ON CONFLICT (model_id, alias) DO UPDATE SET version_id = excluded.version_id",
            )
            .bind(model_id)
            .bind(alias)
            .bind(v.id)
            .execute(&mut *tx)
            .await?;
            let row = sqlx::query_as::<_, DeploymentRow>(&row_sql)
                .bind(id)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(row)
        })
    }

    /// Every alias change of a model, oldest first.
    pub fn deployments(&self, name: &str) -> Result<Vec<DeploymentRow>, StoreError> {
        let sql = format!("SELECT {DEPLOYMENT_COLUMNS} WHERE m.name = $1 ORDER BY d.id");
        on_pool!(self, |pool| sqlx::query_as::<_, DeploymentRow>(&sql)
            .bind(name)
            .fetch_all(pool))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::on_pool;
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use std::time::{Duration, Instant};

    /// Issue 19.7: `set_alias` while another connection holds the write lock waits for it
    /// (busy timeout) instead of failing at once with SQLITE_BUSY.
    #[test]
    fn set_alias_waits_for_a_concurrent_writer() {
        each_backend(|s| {
            let e = s.experiment("st", "a", "h").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            s.artifact(&ArtifactRow {
                hash: "b".into(),
                path: "/art/objects/b".into(),
                bytes: 1,
                kind: "package".into(),
            })
            .unwrap();
            let ok = GoldenCheck {
                passed: true,
                max_abs_diff: None,
                message: "ok".into(),
            };
            let v = s
                .register_version(&NewVersion {
                    model: "st",
                    run,
                    artifact_hash: "b",
                    registered_by: "alice",
                    golden: &ok,
                })
                .unwrap();
            s.set_alias(&v, "robot", "alice").unwrap();
            let writer = Store::open_at(s.location()).unwrap();
            let hold = Duration::from_millis(400);
            let (locked_tx, locked) = std::sync::mpsc::channel();
            let waited = std::thread::scope(|scope| {
                scope.spawn(|| {
                    on_pool!(&writer, |pool| async {
                        let mut tx = pool.begin_with(writer.pool.dialect().begin_write()).await?;
                        sqlx::query("UPDATE models SET name = name WHERE name = 'st'")
                            .execute(&mut *tx)
                            .await?;
                        locked_tx.send(()).unwrap();
                        std::thread::sleep(hold);
                        tx.commit().await
                    })
                    .unwrap()
                });
                locked.recv().unwrap();
                let t = Instant::now();
                let d = s.set_alias(&v, "robot", "bob");
                (d, t.elapsed())
            });
            let (d, took) = waited;
            let d = d.unwrap_or_else(|e| panic!("set_alias beside a writer: {e}"));
            assert_eq!((d.from_version, d.actor.as_str()), (Some(1), "bob"));
            assert!(took >= hold / 2, "it waited for the writer: {took:?}");
        });
    }

    #[test]
    fn versions_count_up_and_alias_changes_are_logged() {
        each_backend(|s| {
            let e = s.experiment("st", "a", "h").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            assert_eq!(s.run_bundle(run).unwrap(), None);
            s.job(run, "package", "package", "bundlekey", &[]).unwrap();
            let job = s.jobs(run).unwrap()[0].id;
            s.job_finished(run, job, "succeeded", 1.0, None, &[]).unwrap();
            let bundle = ArtifactRow {
                hash: "bundlekey".into(),
                path: "/art/objects/bundlekey".into(),
                bytes: 5,
                kind: "package".into(),
            };
            s.artifact(&bundle).unwrap();
            assert_eq!(s.run_bundle(run).unwrap(), Some(bundle));
            let ok = GoldenCheck {
                passed: true,
                max_abs_diff: Some(1e-7),
                message: "ok".into(),
            };
            let new = |by| NewVersion {
                model: "st",
                run,
                artifact_hash: "bundlekey",
                registered_by: by,
                golden: &ok,
            };
            let v1 = s.register_version(&new("alice")).unwrap();
            let v2 = s.register_version(&new("bob")).unwrap();
            assert_eq!((v1.version, v2.version, v2.registered_by.as_str()), (1, 2, "bob"));
            assert_eq!(v1.artifact_path, "/art/objects/bundlekey");
            assert_eq!(s.models().unwrap()[0].latest_version, Some(2));
            assert_eq!(s.model("nope").unwrap(), None);
            assert_eq!(s.model_version("st", 2).unwrap(), Some(v2.clone()));
            assert_eq!(s.alias_version("st", "robot").unwrap(), None);

            let d1 = s.set_alias(&v1, "robot", "alice").unwrap();
            let d2 = s.set_alias(&v2, "robot", "bob").unwrap();
            assert_eq!((d1.from_version, d1.to_version), (None, 1));
            assert_eq!(
                (d2.from_version, d2.to_version, d2.actor.as_str()),
                (Some(1), 2, "bob")
            );
            assert_eq!(s.alias_version("st", "robot").unwrap().unwrap().version, 2);
            assert_eq!(s.aliases("st").unwrap(), vec![("robot".to_string(), 2)]);
            assert_eq!(s.deployments("st").unwrap(), vec![d1, d2]);

            let failed = GoldenCheck {
                passed: false,
                max_abs_diff: Some(0.5),
                message: "max |diff| 0.5".into(),
            };
            s.record_golden(v1.id, &failed).unwrap();
            let v1 = s.model_version("st", 1).unwrap().unwrap();
            assert!(!v1.golden_passed && v1.golden_max_abs_diff == Some(0.5));
        });
    }
}
