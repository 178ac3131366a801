//! Cancelling a run: a queued run is cancelled at once; a running one gets a request that its
//! runner polls ([`Store::cancel_requested`]) and honours by stopping its jobs.

use crate::backend::on_pool;
use crate::{Store, StoreError};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CancelOutcome {
    /// It was queued: it is cancelled and no worker will take it.
    Cancelled,
    /// It is running: its runner stops the jobs and marks it cancelled.
    Requested,
    /// Already over (succeeded, failed or cancelled): nothing to cancel.
    Finished(String),
    NotFound,
}

impl Store {
    /// Cancels a queued run or asks the runner of a running one to stop. Each step is a
    /// compare-and-set on the state, so a worker claiming the run at the same moment either
    /// never sees it or sees the request.
    pub fn request_cancel(&self, run: i64) -> Result<CancelOutcome, StoreError> {
        let cancel_queued = self.sql(
            "UPDATE runs SET state = 'cancelled', finished_at = {now} WHERE id = $1 AND state = 'queued'",
        );
        on_pool!(self, |pool| async {
            let queued = sqlx::query(&cancel_queued)
                .bind(run)
                .execute(pool)
                .await?
                .rows_affected();
            if queued == 1 {
                return Ok(CancelOutcome::Cancelled);
            }
            let running =
                sqlx::query("UPDATE runs SET cancel_requested = TRUE WHERE id = $1 AND state = 'running'")
                    .bind(run)
                    .execute(pool)
                    .await?
                    .rows_affected();
            if running == 1 {
                return Ok(CancelOutcome::Requested);
            }
            let state: Option<String> = sqlx::query_scalar("SELECT state FROM runs WHERE id = $1")
                .bind(run)
                .fetch_optional(pool)
                .await?;
            Ok(state.map_or(CancelOutcome::NotFound, CancelOutcome::Finished))
        })
    }

    /// Whether someone asked this run to stop (its runner polls this while jobs run).
    pub fn cancel_requested(&self, run: i64) -> Result<bool, StoreError> {
        let requested: Option<bool> = on_pool!(self, |pool| sqlx::query_scalar(
            "SELECT cancel_requested FROM runs WHERE id = $1"
        )
        .bind(run)
        .fetch_optional(pool))?;
        Ok(requested.unwrap_or(false))
    }
}

#[cfg(test)]
mod tests {
    use crate::backend::on_pool;
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use crate::CancelOutcome;

    #[test]
    fn queued_runs_cancel_at_once_and_running_ones_are_asked_to_stop() {
        each_backend(|s| {
            let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
            let queued = s.queue_run(e, &provenance()).unwrap();
            let running = s.queue_run(e, &provenance()).unwrap();
            assert_eq!(s.request_cancel(queued).unwrap(), CancelOutcome::Cancelled);
            // The cancelled run is skipped by the queue: the next claim is the second run.
            assert_eq!(s.claim_queued_run().unwrap().unwrap().id, running);
            assert!(!s.cancel_requested(running).unwrap());
            assert_eq!(s.request_cancel(running).unwrap(), CancelOutcome::Requested);
            assert!(s.cancel_requested(running).unwrap());
            assert_eq!(
                s.request_cancel(queued).unwrap(),
                CancelOutcome::Finished("cancelled".into())
            );
            assert_eq!(s.request_cancel(999).unwrap(), CancelOutcome::NotFound);
            // A requested run whose runner is gone is cancelled, never resumed (pretend its
            // lease ran out by clearing it).
            on_pool!(s, |pool| async {
                sqlx::query("UPDATE runs SET heartbeat_at = NULL WHERE id = $1")
                    .bind(running)
                    .execute(pool)
                    .await
                    .map(|_| ())
            })
            .unwrap();
            assert_eq!(s.claim_orphaned_run().unwrap(), None);
            let states: Vec<String> = s.runs().unwrap().into_iter().map(|r| r.state).collect();
            assert_eq!(states, ["cancelled", "cancelled"]);
            // Its runner, should it wake, owns it no more.
            assert!(s.finish_run(running, "succeeded").is_err());
            assert_eq!(s.run(running).unwrap().unwrap().state, "cancelled");
        });
    }
}
