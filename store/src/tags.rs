//! What a lab member says about a run after the fact (migration 0006): tags (MLflow's notes
//! among them) and soft deletion. Each change bumps the run's `revision`, so views of the run
//! kept in memory (the API's) are made again.

use crate::backend::on_pool;
use crate::{Store, StoreError};

/// What a deletion or a restore did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LifecycleChange {
    Done,
    NoSuchRun,
    /// Only a finished run is deleted: this one is queued or running (its state).
    NotFinished(String),
}

impl Store {
    /// Sets tag `key` of run `run` to `value`; `false` when there is no such run.
    pub fn set_run_tag(&self, run: i64, key: &str, value: &str) -> Result<bool, StoreError> {
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let bumped = sqlx::query("UPDATE runs SET revision = revision + 1 WHERE id = $1")
                .bind(run)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            if bumped == 0 {
                return Ok(false);
            }
            sqlx::query(
                "INSERT INTO run_tags (run_id, key, value) VALUES ($1, $2, $3) \
                 ON CONFLICT (run_id, key) DO UPDATE SET value = excluded.value",
            )
            .bind(run)
            .bind(key)
            .bind(value)
            .execute(&mut *tx)
            .await?;
            tx.commit().await.map(|_| true)
        })
    }

    /// Removes tag `key` of run `run`: `None` when there is no such run, `Some(false)` when it
    /// has no such tag.
    pub fn delete_run_tag(&self, run: i64, key: &str) -> Result<Option<bool>, StoreError> {
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let deleted = sqlx::query("DELETE FROM run_tags WHERE run_id = $1 AND key = $2")
                .bind(run)
                .bind(key)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            let exists = sqlx::query("UPDATE runs SET revision = revision + 1 WHERE id = $1")
                .bind(run)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
            Ok((exists == 1).then_some(deleted == 1))
        })
    }

    /// Deletes (soft: `deleted_at` set, restorable) or restores a finished run.
    pub fn set_run_deleted(&self, run: i64, deleted: bool) -> Result<LifecycleChange, StoreError> {
        let sql = self.sql(
            "UPDATE runs SET deleted_at = CASE WHEN $2 THEN {now} ELSE NULL END, revision = revision + 1 \
             WHERE id = $1 AND state IN ('succeeded', 'failed', 'cancelled')",
        );
        let changed = on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(run)
                .bind(deleted)
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })?;
        if changed == 1 {
            return Ok(LifecycleChange::Done);
        }
        Ok(match self.run(run)? {
            None => LifecycleChange::NoSuchRun,
            Some(r) => LifecycleChange::NotFinished(r.state),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::LifecycleChange;
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use crate::RunFilter;

    #[test]
    fn tags_and_deletion_change_the_revision_and_deleted_runs_leave_the_listing() {
        each_backend(|s| {
            let e = s.experiment("quick", "a", "h").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            let before = s.run(run).unwrap().unwrap().revision;
            assert!(s.set_run_tag(run, "mlflow.note.content", "first try").unwrap());
            assert!(s.set_run_tag(run, "mlflow.note.content", "good").unwrap());
            assert!(s.set_run_tag(run, "reviewed", "yes").unwrap());
            assert_eq!(
                s.run_view_data(&[run]).unwrap()[0].tags,
                [
                    ("mlflow.note.content".to_string(), "good".to_string()),
                    ("reviewed".to_string(), "yes".to_string())
                ]
            );
            assert_eq!(s.delete_run_tag(run, "reviewed").unwrap(), Some(true));
            assert_eq!(s.delete_run_tag(run, "reviewed").unwrap(), Some(false));
            assert_eq!(s.delete_run_tag(999, "x").unwrap(), None);
            assert!(!s.set_run_tag(999, "x", "y").unwrap());
            // A running run is not deleted; a finished one is, and comes back.
            assert_eq!(
                s.set_run_deleted(run, true).unwrap(),
                LifecycleChange::NotFinished("running".into())
            );
            s.finish_run(run, "succeeded").unwrap();
            assert_eq!(s.set_run_deleted(run, true).unwrap(), LifecycleChange::Done);
            let row = s.run(run).unwrap().unwrap();
            assert!(row.deleted_at.is_some() && row.revision > before + 3, "{row:?}");
            let listed = |s: &crate::Store| {
                s.runs_page(&RunFilter::default(), crate::Page { limit: 10, offset: 0 })
                    .unwrap()
                    .1
            };
            assert_eq!(listed(s), 0);
            assert_eq!(s.set_run_deleted(run, false).unwrap(), LifecycleChange::Done);
            assert_eq!(s.run(run).unwrap().unwrap().deleted_at, None);
            assert_eq!(listed(s), 1);
            assert_eq!(s.set_run_deleted(999, true).unwrap(), LifecycleChange::NoSuchRun);
        });
    }
}
