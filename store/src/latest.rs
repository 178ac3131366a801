//! The latest metric values of finished runs, under the names the API's MLflow view gives them
//! (migration 0004: `run_latest`, `run_latest_pending`), so that the run search filters and
//! orders on a metric with an indexed join instead of reading every candidate's view. The store
//! does not compute them: the API writes the values of a run's view, which a finished run never
//! changes. A run is pending until its values are made from its current row: every new run is,
//! and the database's triggers drop a run's values and make it pending again whenever its state,
//! resumes or end change, so the pending runs are always few and found without a scan.

use crate::backend::on_pool;
use crate::search::SearchRow;
use crate::{Store, StoreError};

/// One run's latest values, and the row of the run they were made from.
#[derive(Clone, Debug, PartialEq)]
pub struct RunLatest {
    pub row: SearchRow,
    /// MLflow names and values; every value finite (a comparison with NaN differs between the
    /// backends and the view), names distinct.
    pub values: Vec<(String, f64)>,
}

/// Rows of one INSERT: three placeholders each, well under both drivers' limits.
const ROWS_PER_INSERT: usize = 400;

impl Store {
    /// Records the latest values of each of `runs` in one transaction, replacing what a run had.
    /// A run whose row has changed since it was read (resumed, say), or that is not finished, is
    /// left without values (its view is read again by the next search); so is one holding a
    /// value that is not finite. Returns the ids of the runs recorded.
    pub fn put_latest(&self, runs: &[RunLatest]) -> Result<Vec<i64>, StoreError> {
        let current =
            "SELECT id FROM runs WHERE id = $1 AND state = $2 AND resumes = $3 AND finished_at = $4 {lock}";
        let current = self.sql(current).into_owned();
        on_pool!(self, |pool| async {
            let mut tx = pool.begin_with(self.begin_write()).await?;
            let mut recorded = Vec::new();
            for run in runs {
                let Some(finished_at) = run.row.finished_at.as_deref() else {
                    continue;
                };
                if run.values.iter().any(|(_, v)| !v.is_finite()) {
                    continue;
                }
                let still: Option<i64> = sqlx::query_scalar(&current)
                    .bind(run.row.id)
                    .bind(&run.row.state)
                    .bind(run.row.resumes)
                    .bind(finished_at)
                    .fetch_optional(&mut *tx)
                    .await?;
                if still.is_none() {
                    continue;
                }
                for table in ["run_latest", "run_latest_pending"] {
                    sqlx::query(&format!("DELETE FROM {table} WHERE run_id = $1"))
                        .bind(run.row.id)
                        .execute(&mut *tx)
                        .await?;
                }
                for chunk in run.values.chunks(ROWS_PER_INSERT) {
                    let rows: Vec<String> = (0..chunk.len())
                        .map(|i| format!("(${}, ${}, ${})", 3 * i + 1, 3 * i + 2, 3 * i + 3))
                        .collect();
                    let sql = format!(
                        "INSERT INTO run_latest (run_id, name, value) VALUES {}",
                        rows.join(", ")
                    );
                    let mut q = sqlx::query(&sql);
                    for (name, value) in chunk {
                        q = q.bind(run.row.id).bind(name.as_str()).bind(*value);
                    }
                    q.execute(&mut *tx).await?;
                }
                recorded.push(run.row.id);
            }
            tx.commit().await?;
            Ok(recorded)
        })
    }
}

/// The condition "run `r`'s latest values are pending" (not made from its current row), as a
/// list the query can drive from: there are few.
pub(crate) const LATEST_PENDING: &str = "r.id IN (SELECT p.run_id FROM run_latest_pending p)";

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::{LatestSide, RunSearch, SearchClause, SearchField, SearchOp, SearchValue};
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use crate::Page;

    fn row(s: &Store, id: i64) -> SearchRow {
        let all = RunSearch {
            experiments: vec!["quick".into()],
            ..RunSearch::default()
        };
        s.search_runs(&all)
            .unwrap()
            .into_iter()
            .find(|r| r.id == id)
            .unwrap()
    }

    fn bump_resumes(s: &Store, id: i64) {
        on_pool!(s, |pool| async {
            sqlx::query("UPDATE runs SET resumes = resumes + 1 WHERE id = $1")
                .bind(id)
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })
        .unwrap();
    }

    #[test]
    fn latest_values_are_searched_in_sql_while_the_run_is_unchanged() {
        each_backend(|s| {
            let quick = s.experiment("quick", "a", "h1").unwrap();
            let runs: Vec<i64> = (0..3)
                .map(|_| s.create_run(quick, &provenance()).unwrap())
                .collect();
            for r in &runs {
                s.finish_run(*r, "succeeded").unwrap();
            }
            let running = s.create_run(quick, &provenance()).unwrap();
            let latest = |id: i64, v: f64| RunLatest {
                row: row(s, id),
                values: vec![("rmse".into(), v), ("loss/fold=PT1".into(), 1.0)],
            };
            let mut nan = latest(runs[2], 1.5);
            nan.values.push(("other".into(), f64::NAN));
            let put = vec![
                latest(runs[0], 4.0),
                latest(runs[1], 2.0),
                nan,
                latest(running, 0.5),
            ];
            // The NaN run and the unfinished one are left out.
            assert_eq!(s.put_latest(&put).unwrap(), vec![runs[0], runs[1]]);
            let search = |latest: LatestSide, clauses: Vec<SearchClause>| RunSearch {
                experiments: vec!["quick".into()],
                clauses,
                order: vec![(SearchField::Metric("rmse".into()), false)],
                page: Some(Page { limit: 10, offset: 0 }),
                latest,
                ..RunSearch::default()
            };
            let ids =
                |q: &RunSearch| -> Vec<i64> { s.search_runs(q).unwrap().iter().map(|r| r.id).collect() };
            assert_eq!(ids(&search(LatestSide::Made, vec![])), vec![runs[1], runs[0]]);
            let below = SearchClause {
                field: SearchField::Metric("rmse".into()),
                op: SearchOp::Lt,
                value: SearchValue::Number(3.0),
            };
            assert_eq!(ids(&search(LatestSide::Made, vec![below])), vec![runs[1]]);
            let mut rest = ids(&RunSearch {
                order: vec![],
                page: None,
                ..search(LatestSide::NotMade, vec![])
            });
            rest.sort();
            assert_eq!(rest, vec![runs[2], running]);
            // A metric needs the side whose values are made.
            assert!(s.search_runs(&search(LatestSide::All, vec![])).is_err());
            // A run whose row changes (no code path changes a finished run's row today: this
            // stands for one that would) loses its values, until they are made again.
            bump_resumes(s, runs[1]);
            assert_eq!(ids(&search(LatestSide::Made, vec![])), vec![runs[0]]);
            // Values made from a row that has changed since are not recorded.
            assert_eq!(s.put_latest(&[latest(runs[0], 9.0)]).unwrap(), vec![runs[0]]);
            let stale = RunLatest {
                row: SearchRow {
                    resumes: 7,
                    ..row(s, runs[0])
                },
                values: vec![("rmse".into(), 1.0)],
            };
            assert!(s.put_latest(&[stale]).unwrap().is_empty());
            assert_eq!(ids(&search(LatestSide::Made, vec![])), vec![runs[0]]);
        });
    }
}
