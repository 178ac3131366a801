//! Sweeps (issue 25, migration 0008): one experiment file standing for many runs. The sweep and
//! all its runs are queued in one transaction, so a sweep is never half there; each run is an
//! ordinary queued run (its own experiment row, parameters and provenance) tied to the sweep.

use crate::backend::on_pool;
use crate::{CancelOutcome, Provenance, QueuedRun, RunRow, Store, StoreError, RUN_COLUMNS};

/// What a sweep is, as queued: the file as written, its mode and swept keys.
pub struct NewSweep<'a> {
    pub name: &'a str,
    pub content: &'a str,
    /// `grid` or `zip`.
    pub mode: &'a str,
    pub keys: &'a [String],
}

#[derive(Clone, Debug, PartialEq)]
pub struct SweepRow {
    pub id: i64,
    pub name: String,
    pub content: String,
    pub mode: String,
    /// The swept keys, in the file's order.
    pub keys: Vec<String>,
    pub created_at: String,
}

type SweepColumns = (i64, String, String, String, String, String);

fn sweep_row(
    store: &Store,
    (id, name, content, mode, keys, created_at): SweepColumns,
) -> Result<SweepRow, StoreError> {
    let keys = serde_json::from_str(&keys).map_err(|e| StoreError::Db {
        location: store.location.clone(),
        message: format!("sweep {id}'s keys {keys:?} are not a JSON list of strings: {e}"),
    })?;
    Ok(SweepRow {
        id,
        name,
        content,
        mode,
        keys,
        created_at,
    })
}

const SWEEP_COLUMNS: &str = "id, name, content, mode, keys, created_at FROM sweeps";

impl Store {
    /// The sweep and its runs, queued together: `runs` are each run's experiment (from
    /// [`Store::experiment`]) and provenance, in the order they are to run. Returns the sweep's
    /// id and its runs' ids.
    pub fn queue_sweep(
        &self,
        sweep: &NewSweep,
        runs: &[(i64, Provenance)],
    ) -> Result<(i64, Vec<i64>), StoreError> {
        let keys = serde_json::to_string(sweep.keys).expect("a list of strings is JSON");
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let id: i64 = sqlx::query_scalar(
                "INSERT INTO sweeps (name, content, mode, keys) VALUES ($1, $2, $3, $4) RETURNING id",
            )
            .bind(sweep.name)
            .bind(sweep.content)
            .bind(sweep.mode)
            .bind(&keys)
            .fetch_one(&mut *tx)
            .await?;
            let mut ids = Vec::with_capacity(runs.len());
            for (experiment, p) in runs {
                let run: i64 = sqlx::query_scalar(
                    "INSERT INTO runs (experiment_id, state, git_commit, host, provenance, sweep_id) \
                     VALUES ($1, 'queued', $2, $3, $4, $5) RETURNING id",
                )
                .bind(experiment)
                .bind(&p.git_commit)
                .bind(&p.host)
                .bind(&p.details)
                .bind(id)
                .fetch_one(&mut *tx)
                .await?;
                insert_run_params!(tx, run, &p.params);
                ids.push(run);
            }
            tx.commit().await.map(|_| (id, ids))
        })
    }

    pub fn sweep(&self, id: i64) -> Result<Option<SweepRow>, StoreError> {
        let sql = format!("SELECT {SWEEP_COLUMNS} WHERE id = $1");
        let row: Option<SweepColumns> =
            on_pool!(self, |pool| sqlx::query_as(&sql).bind(id).fetch_optional(pool))?;
        row.map(|r| sweep_row(self, r)).transpose()
    }

    /// Every sweep, newest first.
    pub fn sweeps(&self) -> Result<Vec<SweepRow>, StoreError> {
        let sql = format!("SELECT {SWEEP_COLUMNS} ORDER BY id DESC");
        let rows: Vec<SweepColumns> = on_pool!(self, |pool| sqlx::query_as(&sql).fetch_all(pool))?;
        rows.into_iter().map(|r| sweep_row(self, r)).collect()
    }

    /// The sweep's runs in the order they were queued.
    pub fn sweep_runs(&self, sweep: i64) -> Result<Vec<RunRow>, StoreError> {
        let sql = self
            .sql(&format!(
                "SELECT {RUN_COLUMNS} WHERE r.sweep_id = $1 ORDER BY r.id"
            ))
            .into_owned();
        on_pool!(self, |pool| sqlx::query_as::<_, RunRow>(&sql)
            .bind(sweep)
            .fetch_all(pool))
    }

    /// Takes the sweep's oldest queued run, as [`Store::claim_queued_run`] takes the queue's.
    pub fn claim_queued_run_of_sweep(&self, sweep: i64) -> Result<Option<QueuedRun>, StoreError> {
        let sql = self.sql(
            "UPDATE runs SET state = 'running', runner_pid = $1, owner_token = $2, heartbeat_at = {now}, \
             lease_s = $3 \
             WHERE id = (SELECT id FROM runs WHERE state = 'queued' AND sweep_id = $4 ORDER BY id LIMIT 1 \
             {skip_locked}) AND state = 'queued' RETURNING id",
        );
        let claimed: Option<i64> = on_pool!(self, |pool| sqlx::query_scalar(&sql)
            .bind(crate::pid())
            .bind(&self.token)
            .bind(self.lease_interval.as_secs_f64())
            .bind(sweep)
            .fetch_optional(pool))?;
        match claimed {
            Some(id) => self.queued_run(id),
            None => Ok(None),
        }
    }

    /// Cancels each run of the sweep ([`Store::request_cancel`]: a queued one at once, a
    /// running one by a request its runner honours); `None` when there is no such sweep.
    pub fn cancel_sweep(&self, sweep: i64) -> Result<Option<Vec<(i64, CancelOutcome)>>, StoreError> {
        if self.sweep(sweep)?.is_none() {
            return Ok(None);
        }
        let runs: Vec<i64> = on_pool!(self, |pool| sqlx::query_scalar(
            "SELECT id FROM runs WHERE sweep_id = $1 ORDER BY id"
        )
        .bind(sweep)
        .fetch_all(pool))?;
        runs.into_iter()
            .map(|run| Ok((run, self.request_cancel(run)?)))
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::NewSweep;
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use crate::CancelOutcome;

    #[test]
    fn a_sweep_queues_its_runs_together_and_cancels_them_together() {
        each_backend(|s| {
            let a = s
                .experiment("quick", "name = \"quick\"\n[lstm]\nepochs = 1", "a")
                .unwrap();
            let b = s
                .experiment("quick", "name = \"quick\"\n[lstm]\nepochs = 2", "b")
                .unwrap();
            let keys = vec!["lstm.epochs".to_string()];
            let new = NewSweep {
                name: "quick",
                content: "name = \"quick\"\n[sweep]\n\"lstm.epochs\" = [1, 2, 2]",
                mode: "grid",
                keys: &keys,
            };
            let (id, runs) = s
                .queue_sweep(&new, &[(a, provenance()), (b, provenance()), (b, provenance())])
                .unwrap();
            assert_eq!(runs.len(), 3);
            let sweep = s.sweep(id).unwrap().unwrap();
            assert_eq!((sweep.mode.as_str(), sweep.keys.clone()), ("grid", keys.clone()));
            assert_eq!(s.sweeps().unwrap(), [sweep]);
            let listed: Vec<(i64, Option<i64>, String)> = s
                .sweep_runs(id)
                .unwrap()
                .into_iter()
                .map(|r| (r.id, r.sweep_id, r.state))
                .collect();
            let queued = |r: i64| (r, Some(id), "queued".to_string());
            assert_eq!(listed, runs.iter().map(|&r| queued(r)).collect::<Vec<_>>());
            let other = s.queue_run(a, &provenance()).unwrap();
            assert_eq!(s.run(other).unwrap().unwrap().sweep_id, None);

            let first = s.claim_queued_run_of_sweep(id).unwrap().unwrap();
            assert_eq!(first.id, runs[0]);
            let cancelled = s.cancel_sweep(id).unwrap().unwrap();
            assert_eq!(
                cancelled,
                [
                    (runs[0], CancelOutcome::Requested),
                    (runs[1], CancelOutcome::Cancelled),
                    (runs[2], CancelOutcome::Cancelled)
                ]
            );
            assert!(
                s.claim_queued_run_of_sweep(id).unwrap().is_none(),
                "nothing left queued"
            );
            assert_eq!(
                s.claim_queued_run().unwrap().unwrap().id,
                other,
                "other runs are not the sweep's"
            );
            assert_eq!(s.cancel_sweep(id + 1).unwrap(), None);
            assert!(s.sweep(id + 1).unwrap().is_none());
        });
    }
}
