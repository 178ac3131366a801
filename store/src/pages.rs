//! Filtered, paginated reads for the HTTP API: runs by experiment and state, one run, and a
//! run's metric rows by key, fold, step and job. Every filter is a bound parameter; a filter
//! left out matches everything.

use crate::backend::on_pool;
use crate::readers::Bind;
use crate::{ArtifactRow, RunRow, Store, StoreError, RUN_COLUMNS};

/// `limit` rows from `offset` (both already range-checked by the caller).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Page {
    pub limit: i64,
    pub offset: i64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunFilter {
    pub experiment: Option<String>,
    pub state: Option<String>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricFilter {
    pub key: Option<String>,
    /// The `fold` label (`all`, `PT1`, ...).
    pub fold: Option<String>,
    pub step: Option<i64>,
    /// The job name (`lstm_PT3`, `evaluate`, ...).
    pub job: Option<String>,
}

/// A metric row with its identity and the job that wrote it.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct MetricPageRow {
    pub id: i64,
    pub job: String,
    pub key: String,
    pub value: f64,
    pub step: Option<i64>,
    pub labels: String,
}

/// An experiment name with every stored version of its file taken together (the runs of all
/// of them), as a tracker that groups runs by name shows it.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ExperimentName {
    /// The id of its first version.
    pub id: i64,
    pub name: String,
    pub created_at: String,
    pub runs: i64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct MetricPage {
    pub rows: Vec<MetricPageRow>,
    /// Rows matching the filter, all pages together.
    pub total: i64,
}

/// `FROM ... WHERE` of run `run`'s metric rows matching `filter`, and its values for `$1`,
/// `$2`, ...: a condition for each filter given only, so the database seeks the `(run_id, key,
/// labels)` index when a key is given (an `$n IS NULL OR` term would keep it to the run's
/// rows); `jobs` joins the job names (the rows need them, a count only to filter on one).
fn metric_where(run: i64, filter: &MetricFilter, jobs: bool) -> (String, Vec<Bind>) {
    let mut sql = String::from("FROM metrics m");
    if jobs || filter.job.is_some() {
        sql.push_str(" JOIN jobs j ON j.id = m.job_id");
    }
    sql.push_str(" WHERE m.run_id = $1");
    let mut binds = vec![Bind::Int(run)];
    let given = [
        ("m.key", filter.key.clone().map(Bind::Text)),
        ("{fold}", filter.fold.clone().map(Bind::Text)),
        ("m.step", filter.step.map(Bind::Int)),
        ("j.name", filter.job.clone().map(Bind::Text)),
    ];
    for (column, value) in given {
        if let Some(v) = value {
            binds.push(v);
            sql.push_str(&format!(" AND {column} = ${}", binds.len()));
        }
    }
    (sql, binds)
}

impl Store {
    pub fn artifact_row(&self, hash: &str) -> Result<Option<ArtifactRow>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as::<_, ArtifactRow>(
            "SELECT hash, path, bytes, kind FROM artifacts WHERE hash = $1",
        )
        .bind(hash)
        .fetch_optional(pool))
    }

    pub fn run(&self, id: i64) -> Result<Option<RunRow>, StoreError> {
        let sql = self
            .sql(&format!("SELECT {RUN_COLUMNS} WHERE r.id = $1"))
            .into_owned();
        on_pool!(self, |pool| sqlx::query_as::<_, RunRow>(&sql)
            .bind(id)
            .fetch_optional(pool))
    }

    /// Runs matching `filter`, newest first, and how many match in all.
    pub fn runs_page(&self, filter: &RunFilter, page: Page) -> Result<(Vec<RunRow>, i64), StoreError> {
        // A deleted run leaves the listing (it is still readable by its id).
        let cond =
            "WHERE ($1 IS NULL OR e.name = $1) AND ($2 IS NULL OR r.state = $2) AND r.deleted_at IS NULL";
        let rows_sql = self
            .sql(&format!(
                "SELECT {RUN_COLUMNS} {cond} ORDER BY r.id DESC LIMIT $3 OFFSET $4"
            ))
            .into_owned();
        let total_sql =
            format!("SELECT COUNT(*) FROM runs r JOIN experiments e ON e.id = r.experiment_id {cond}");
        on_pool!(self, |pool| async {
            let rows = sqlx::query_as::<_, RunRow>(&rows_sql)
                .bind(&filter.experiment)
                .bind(&filter.state)
                .bind(page.limit)
                .bind(page.offset)
                .fetch_all(pool)
                .await?;
            let total: i64 = sqlx::query_scalar(&total_sql)
                .bind(&filter.experiment)
                .bind(&filter.state)
                .fetch_one(pool)
                .await?;
            Ok((rows, total))
        })
    }

    pub fn experiment_names(&self) -> Result<Vec<ExperimentName>, StoreError> {
        on_pool!(self, |pool| {
            sqlx::query_as::<_, ExperimentName>(
            "SELECT MIN(e.id) AS id, e.name, MIN(e.created_at) AS created_at, \
             (SELECT COUNT(*) FROM runs r JOIN experiments x ON x.id = r.experiment_id WHERE x.name = e.name) AS runs \
             FROM experiments e GROUP BY e.name ORDER BY MIN(e.id)",
        )
        .fetch_all(pool)
        })
    }

    /// `(job, key, value)` of a run's job parameters; values are JSON.
    pub fn params(&self, run: i64) -> Result<Vec<(String, String, String)>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as(
            "SELECT job_name, key, value FROM params WHERE run_id = $1 ORDER BY job_name, key",
        )
        .bind(run)
        .fetch_all(pool))
    }

    /// A run's metric rows matching `filter`, in the order they were recorded.
    pub fn metrics_page(
        &self,
        run: i64,
        filter: &MetricFilter,
        page: Page,
    ) -> Result<MetricPage, StoreError> {
        // One statement (by a reader on SQLite): the count, and the page as one JSON text.
        let (rows_where, mut binds) = metric_where(run, filter, true);
        let (count_where, _) = metric_where(run, filter, false);
        binds.push(Bind::Int(page.limit));
        binds.push(Bind::Int(page.offset));
        let sql = self
            .sql(&format!(
                "SELECT CAST((SELECT COUNT(*) {count_where}) AS TEXT), (SELECT {{metric_page_json}} FROM \
                 (SELECT m.id, j.name AS job, m.key, m.value, m.step, m.labels {rows_where} \
                 ORDER BY m.id LIMIT ${} OFFSET ${}) m)",
                binds.len() - 1,
                binds.len()
            ))
            .into_owned();
        let row = self.read_row(&sql, &binds, 2)?.unwrap_or_default();
        let text = |i: usize| row.get(i).cloned().flatten().unwrap_or_default();
        let total = text(0)
            .parse()
            .map_err(|e| self.fail(format!("metric rows of run {run}: count {:?}: {e}", text(0))))?;
        let rows: Vec<(i64, String, String, String, Option<i64>, String)> = serde_json::from_str(&text(1))
            .map_err(|e| self.fail(format!("metric rows of run {run}: {e}")))?;
        let rows = rows
            .into_iter()
            .map(|(id, job, key, value, step, labels)| {
                let value = self.metric_value(run, &key, &value)?;
                Ok(MetricPageRow {
                    id,
                    job,
                    key,
                    value,
                    step,
                    labels,
                })
            })
            .collect::<Result<Vec<_>, StoreError>>()?;
        Ok(MetricPage { rows, total })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::each_backend;
    use crate::tests::provenance;
    use crate::MetricRow;

    fn metric(key: &str, value: f64, step: Option<i64>, fold: &str) -> MetricRow {
        MetricRow {
            key: key.into(),
            value,
            step,
            labels: format!(r#"{{"fold":"{fold}"}}"#),
        }
    }

    #[test]
    fn runs_and_metrics_filter_and_paginate() {
        each_backend(|s| {
            let quick = s.experiment("quick", "a", "h1").unwrap();
            let paper = s.experiment("paper", "b", "h2").unwrap();
            let r1 = s.create_run(quick, &provenance()).unwrap();
            let r2 = s.queue_run(paper, &provenance()).unwrap();
            let r3 = s.queue_run(quick, &provenance()).unwrap();
            let all = Page { limit: 10, offset: 0 };
            let ids = |f: &RunFilter, p: Page| {
                let (rows, total) = s.runs_page(f, p).unwrap();
                (rows.iter().map(|r| r.id).collect::<Vec<_>>(), total)
            };
            assert_eq!(ids(&RunFilter::default(), all), (vec![r3, r2, r1], 3));
            let quick_only = RunFilter {
                experiment: Some("quick".into()),
                ..Default::default()
            };
            assert_eq!(ids(&quick_only, all), (vec![r3, r1], 2));
            let queued_quick = RunFilter {
                state: Some("queued".into()),
                ..quick_only.clone()
            };
            assert_eq!(ids(&queued_quick, all), (vec![r3], 1));
            assert_eq!(
                ids(&RunFilter::default(), Page { limit: 1, offset: 1 }),
                (vec![r2], 3)
            );
            // A filter value is data, never SQL.
            let injection = RunFilter {
                experiment: Some("quick' OR '1'='1".into()),
                ..Default::default()
            };
            assert_eq!(ids(&injection, all), (vec![], 0));
            assert_eq!(s.run(r2).unwrap().unwrap().experiment, "paper");
            assert_eq!(s.run(42).unwrap(), None);
            assert_eq!(s.artifact_row("nope").unwrap(), None);
            let names: Vec<(String, i64)> = s
                .experiment_names()
                .unwrap()
                .into_iter()
                .map(|e| (e.name, e.runs))
                .collect();
            assert_eq!(names, [("quick".to_string(), 2), ("paper".to_string(), 1)]);

            let lstm = s
                .job(r1, "lstm_PT1", "lstm", "k1", &[("epochs".into(), "5".into())])
                .unwrap();
            assert_eq!(
                s.params(r1).unwrap(),
                [("lstm_PT1".into(), "epochs".into(), "5".into())]
            );
            let eval = s.job(r1, "evaluate", "evaluate", "k2", &[]).unwrap();
            let curve: Vec<MetricRow> = (0..5).map(|i| metric("loss", i as f64, Some(i), "PT1")).collect();
            s.job_finished(r1, lstm, "succeeded", 1.0, None, &curve).unwrap();
            s.job_finished(
                r1,
                eval,
                "succeeded",
                1.0,
                None,
                &[
                    metric("st_rmse", 3.0, None, "PT1"),
                    metric("st_rmse", 2.0, None, "all"),
                ],
            )
            .unwrap();
            let page = |f: MetricFilter, p: Page| s.metrics_page(r1, &f, p).unwrap();
            let everything = page(MetricFilter::default(), all);
            assert_eq!((everything.rows.len(), everything.total), (7, 7));
            let loss = page(
                MetricFilter {
                    key: Some("loss".into()),
                    ..Default::default()
                },
                Page { limit: 2, offset: 2 },
            );
            assert_eq!(loss.total, 5);
            assert_eq!(
                loss.rows.iter().map(|r| r.step).collect::<Vec<_>>(),
                [Some(2), Some(3)]
            );
            assert!(loss.rows.iter().all(|r| r.job == "lstm_PT1"));
            let all_fold = page(
                MetricFilter {
                    fold: Some("all".into()),
                    ..Default::default()
                },
                all,
            );
            assert_eq!((all_fold.total, all_fold.rows[0].value), (1, 2.0));
            let step3 = page(
                MetricFilter {
                    step: Some(3),
                    job: Some("lstm_PT1".into()),
                    ..Default::default()
                },
                all,
            );
            assert_eq!((step3.total, step3.rows[0].value), (1, 3.0));
            assert_eq!(
                s.metrics_page(r2, &MetricFilter::default(), all).unwrap().total,
                0
            );
        });
    }
}
