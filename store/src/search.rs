//! The run search behind MLflow's `runs/search`, as SQL: the experiments, the clauses on a run's
//! attributes, tags and parameters, the order and the page are all one query, so a request
//! reads only the runs it returns (the API used to load every run and every metric row, then
//! filter, sort and page in memory). A metric is searched on the latest values of finished runs
//! (`run_latest`, [`crate::latest`]): each metric named joins that table once, so a clause and an
//! order on a metric walk its `(name, value)` index; such a search covers only the runs whose
//! values are made ([`LatestSide::Made`]), and the API searches the others on their views.
//!
//! Every value is a bound parameter; the two dialects differ only in the expressions of
//! [`Store::search_field`].

use crate::backend::on_pool;
use crate::dialect::Dialect;
use crate::readers::Bind;
use crate::{MetricRow, Page, RunRow, Store, StoreError};

/// The values of a [`SearchRow`] in its fields' order (`r`: runs, `e`: experiments).
const SEARCH_VALUES: &str =
    "r.id, e.name, r.state, r.created_at, r.finished_at, r.git_commit, r.resumes, r.revision, r.deleted_at, \
     r.sweep_id";
/// A run as the search returns it: the columns MLflow's run view is made of.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow, serde::Deserialize)]
pub struct SearchRow {
    pub id: i64,
    pub experiment: String,
    pub state: String,
    pub created_at: String,
    pub finished_at: Option<String>,
    pub git_commit: String,
    pub resumes: i64,
    /// Changes of its tags or deletion: a view made from an older revision is stale.
    pub revision: i64,
    pub deleted_at: Option<String>,
    /// The sweep it is one combination of (migration 0008).
    pub sweep_id: Option<i64>,
}

impl From<RunRow> for SearchRow {
    fn from(r: RunRow) -> SearchRow {
        SearchRow {
            id: r.id,
            experiment: r.experiment,
            state: r.state,
            created_at: r.created_at,
            finished_at: r.finished_at,
            git_commit: r.git_commit,
            resumes: r.resumes,
            revision: r.revision,
            deleted_at: r.deleted_at,
            sweep_id: r.sweep_id,
        }
    }
}

/// Which runs a search sees by their deletion (MLflow's `run_view_type`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Lifecycle {
    /// Runs not deleted (`ACTIVE_ONLY`, the default).
    #[default]
    Active,
    /// Deleted runs only (`DELETED_ONLY`).
    Deleted,
    /// Both (`ALL`).
    All,
}

/// What a clause or a sort key reads of a run, as MLflow names it.
#[derive(Clone, Debug, PartialEq)]
pub enum SearchField {
    /// MLflow's status of the run's state (`SCHEDULED`, `RUNNING`, `FINISHED`, `FAILED`,
    /// `KILLED`).
    Status,
    /// The id as text.
    RunId,
    /// `<experiment>-<id>`.
    RunName,
    /// `submitted_by` of the provenance, `""` without one.
    User,
    GitCommit,
    Experiment,
    /// The run's own state (`queued`, ...).
    State,
    /// The id of the sweep it belongs to, as text; missing for a run of no sweep.
    Sweep,
    /// Milliseconds since the epoch of `created_at`.
    StartMs,
    /// Milliseconds since the epoch of `finished_at`; missing while the run is unfinished.
    EndMs,
    /// `created_at` as stored: it sorts as [`StartMs`](SearchField::StartMs) does (one fixed
    /// ISO form, UTC, on both backends), without computing a time per run.
    StartText,
    /// `finished_at` as stored, sorting as [`EndMs`](SearchField::EndMs).
    EndText,
    /// A job parameter `<job>.<key>`, as MLflow shows it: a JSON string's text, any other value
    /// as its JSON. Missing when the run has no such parameter.
    Param(String),
    /// A tag set on the run (`run_tags`); missing when it has none of that key.
    Tag(String),
    /// Missing on every run: matches no clause, sorts as missing.
    Missing,
    /// The latest value of a metric, by its MLflow name; only in a [`LatestSide::Made`] search.
    Metric(String),
}

/// Which runs a search covers, by whether their latest metric values are made (see
/// [`crate::latest`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LatestSide {
    #[default]
    All,
    /// Only runs whose values are made from their current row: a search on a metric.
    Made,
    /// The rest: the runs a search on a metric leaves to the caller.
    NotMade,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SearchValue {
    Number(f64),
    Text(String),
    List(Vec<String>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SearchOp {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    /// SQL LIKE, case-sensitive: `%` any run of characters, `_` one, no escape character.
    Like,
    /// LIKE with ASCII letters of either case (the caller sends only ASCII patterns here).
    ILike,
    In,
    NotIn,
}

/// `field op value`; a run whose field is missing never matches (as in MLflow).
#[derive(Clone, Debug, PartialEq)]
pub struct SearchClause {
    pub field: SearchField,
    pub op: SearchOp,
    pub value: SearchValue,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunSearch {
    /// Experiment names; none matches no run.
    pub experiments: Vec<String>,
    /// All must hold.
    pub clauses: Vec<SearchClause>,
    /// Sort keys (`true`: descending), a run without the value after every other in either
    /// direction (as MLflow); then the newest run first, then the highest id.
    pub order: Vec<(SearchField, bool)>,
    /// `None`: every matching run, unordered.
    pub page: Option<Page>,
    pub latest: LatestSide,
    pub lifecycle: Lifecycle,
}

/// The `$N` placeholders of one query and their values, in order.
#[derive(Default)]
struct Binds(Vec<Bind>);

impl Binds {
    fn push(&mut self, b: Bind) -> String {
        self.0.push(b);
        format!("${}", self.0.len())
    }
}

/// An SQL LIKE pattern as a GLOB pattern (SQLite's LIKE ignores ASCII case; GLOB does not).
fn like_to_glob(pattern: &str) -> String {
    let mut out = String::with_capacity(pattern.len() + 8);
    for c in pattern.chars() {
        match c {
            '%' => out.push('*'),
            '_' => out.push('?'),
            '*' | '?' | '[' => {
                out.push('[');
                out.push(c);
                out.push(']');
            }
            c => out.push(c),
        }
    }
    out
}

/// What MLflow's view of one run is made of, read in one query with others.
#[derive(Clone, Debug, PartialEq)]
pub struct RunViewData {
    pub id: i64,
    pub provenance: Option<String>,
    /// In recording order.
    pub metrics: Vec<MetricRow>,
    /// `(job, key, value)` in job and key order; values are JSON.
    pub params: Vec<(String, String, String)>,
    /// The tags set on the run (`runs/set-tag`), in key order.
    pub tags: Vec<(String, String)>,
}

impl Store {
    /// The SQL expression of `field` for a run `r` of experiment `e`, with its placeholders.
    fn search_field(&self, field: &SearchField, binds: &mut Binds, metrics: &[String]) -> String {
        let d = self.pool.dialect();
        match field {
            SearchField::Metric(name) => {
                let i = metrics.iter().position(|m| m == name).unwrap_or(usize::MAX);
                format!("l{i}.value")
            }
            SearchField::Status => {
                "(CASE r.state WHEN 'queued' THEN 'SCHEDULED' WHEN 'running' THEN 'RUNNING' \
                 WHEN 'succeeded' THEN 'FINISHED' WHEN 'failed' THEN 'FAILED' ELSE 'KILLED' END)"
                    .into()
            }
            SearchField::RunId => "CAST(r.id AS TEXT)".into(),
            SearchField::RunName => "(e.name || '-' || CAST(r.id AS TEXT))".into(),
            SearchField::User => match d {
                Dialect::Sqlite => "COALESCE(CASE WHEN json_valid(r.provenance) THEN \
                     CASE WHEN json_type(r.provenance, '$.submitted_by') = 'text' \
                     THEN json_extract(r.provenance, '$.submitted_by') END END, '')"
                    .into(),
                Dialect::Postgres => {
                    "COALESCE(CASE WHEN json_typeof(CAST(r.provenance AS JSON) -> 'submitted_by') = 'string' \
                     THEN CAST(r.provenance AS JSON) ->> 'submitted_by' END, '')"
                        .into()
                }
            },
            SearchField::GitCommit => "r.git_commit".into(),
            SearchField::Experiment => "e.name".into(),
            SearchField::State => "r.state".into(),
            SearchField::Sweep => "CAST(r.sweep_id AS TEXT)".into(),
            SearchField::StartMs => millis(d, "r.created_at"),
            SearchField::EndMs => millis(d, "r.finished_at"),
            SearchField::StartText => "r.created_at".into(),
            SearchField::EndText => "r.finished_at".into(),
            SearchField::Param(key) => {
                let key = binds.push(Bind::Text(key.clone()));
                let value = match d {
                    Dialect::Sqlite => {
                        "CASE WHEN json_valid(p.value) THEN CASE WHEN json_type(p.value) = 'text' \
                         THEN json_extract(p.value, '$') ELSE p.value END ELSE p.value END"
                    }
                    Dialect::Postgres => {
                        "CASE WHEN p.value LIKE '\"%' THEN CAST(p.value AS JSON) #>> '{}' ELSE p.value END"
                    }
                };
                // The MLflow name of a run's own parameter is its key, of a job's `job.key`. Of
                // two parameters with one name, the run's own wins, else the last in job and key
                // order, as in the run's view.
                format!(
                    "(SELECT {value} FROM params p WHERE p.run_id = r.id AND \
                     (CASE WHEN p.job_name = '' THEN p.key ELSE p.job_name || '.' || p.key END) = {key} \
                     ORDER BY p.job_name = '' DESC, p.job_name DESC, p.key DESC LIMIT 1)"
                )
            }
            SearchField::Tag(key) => {
                let key = binds.push(Bind::Text(key.clone()));
                format!("(SELECT t.value FROM run_tags t WHERE t.run_id = r.id AND t.key = {key})")
            }
            SearchField::Missing => "NULL".into(),
        }
    }

    fn is_text(field: &SearchField) -> bool {
        !matches!(
            field,
            SearchField::StartMs | SearchField::EndMs | SearchField::Missing | SearchField::Metric(_)
        )
    }

    fn search_clause(&self, c: &SearchClause, binds: &mut Binds, metrics: &[String]) -> String {
        let d = self.pool.dialect();
        let x = self.search_field(&c.field, binds, metrics);
        let scalar = |binds: &mut Binds| match &c.value {
            SearchValue::Number(n) => binds.push(Bind::Real(*n)),
            SearchValue::Text(t) => binds.push(Bind::Text(t.clone())),
            SearchValue::List(_) => "NULL".into(),
        };
        let text = |binds: &mut Binds, f: fn(&str) -> String| match &c.value {
            SearchValue::Text(t) => binds.push(Bind::Text(f(t))),
            _ => "NULL".into(),
        };
        match c.op {
            SearchOp::Eq => format!("{x} = {}", scalar(binds)),
            SearchOp::Ne => format!("{x} <> {}", scalar(binds)),
            SearchOp::Lt => format!("{x} < {}", scalar(binds)),
            SearchOp::Le => format!("{x} <= {}", scalar(binds)),
            SearchOp::Gt => format!("{x} > {}", scalar(binds)),
            SearchOp::Ge => format!("{x} >= {}", scalar(binds)),
            SearchOp::Like => match d {
                Dialect::Sqlite => format!("{x} GLOB {}", text(binds, like_to_glob)),
                Dialect::Postgres => format!("{x} LIKE {} ESCAPE ''", text(binds, str::to_string)),
            },
            SearchOp::ILike => match d {
                Dialect::Sqlite => format!(
                    "lower({x}) GLOB {}",
                    text(binds, |p| like_to_glob(&p.to_ascii_lowercase()))
                ),
                Dialect::Postgres => format!("{x} ILIKE {} ESCAPE ''", text(binds, str::to_string)),
            },
            SearchOp::In | SearchOp::NotIn => {
                let items: Vec<String> = match &c.value {
                    SearchValue::List(l) => l.iter().map(|s| binds.push(Bind::Text(s.clone()))).collect(),
                    _ => vec![],
                };
                let not = if c.op == SearchOp::NotIn { "NOT " } else { "" };
                if items.is_empty() {
                    // No list: nothing is in it, and a missing field still matches nothing.
                    format!(
                        "({x} IS NOT NULL AND {})",
                        if not.is_empty() { "1 = 0" } else { "1 = 1" }
                    )
                } else {
                    format!("{x} {not}IN ({})", items.join(", "))
                }
            }
        }
    }

    /// The runs of `search`: one page of them in its order, or (`page: None`) every matching
    /// run in no particular order, for a caller that orders them itself.
    pub fn search_runs(&self, search: &RunSearch) -> Result<Vec<SearchRow>, StoreError> {
        if search.experiments.is_empty() {
            return Ok(vec![]);
        }
        let d = self.pool.dialect();
        let mut binds = Binds::default();
        let names: Vec<String> = search
            .experiments
            .iter()
            .map(|n| binds.push(Bind::Text(n.clone())))
            .collect();
        let metrics = metric_names(search);
        // The metrics a clause reads: present on every match, so their joins are inner and their
        // order needs no missing-first term.
        let clause_metrics: Vec<&String> = search
            .clauses
            .iter()
            .filter_map(|c| match &c.field {
                SearchField::Metric(m) => Some(m),
                _ => None,
            })
            .collect();
        if !metrics.is_empty() && search.latest != LatestSide::Made {
            return Err(self.fail(format!(
                "a run search on metrics ({}) covers only runs whose latest values are made",
                metrics.join(", ")
            )));
        }
        let mut conditions = vec![format!("e.name IN ({})", names.join(", "))];
        match search.lifecycle {
            Lifecycle::Active => conditions.push("r.deleted_at IS NULL".into()),
            Lifecycle::Deleted => conditions.push("r.deleted_at IS NOT NULL".into()),
            Lifecycle::All => {}
        }
        match search.latest {
            LatestSide::All => {}
            LatestSide::Made => conditions.push(format!("NOT {}", crate::latest::LATEST_PENDING)),
            LatestSide::NotMade => conditions.push(crate::latest::LATEST_PENDING.into()),
        }
        for c in &search.clauses {
            let sql = self.search_clause(c, &mut binds, &metrics);
            conditions.push(format!("({sql})"));
        }
        // A metric with a clause is present on every match (a missing value matches nothing),
        // so its join is inner, and the planner may walk its (name, value) index.
        let mut joins = String::new();
        for (i, name) in metrics.iter().enumerate() {
            let kind = if clause_metrics.contains(&name) {
                "JOIN"
            } else {
                "LEFT JOIN"
            };
            let name = binds.push(Bind::Text(name.clone()));
            joins.push_str(&format!(
                " {kind} run_latest l{i} ON l{i}.run_id = r.id AND l{i}.name = {name}"
            ));
        }
        let from = format!(
            "FROM runs r JOIN experiments e ON e.id = r.experiment_id{joins} WHERE {}",
            conditions.join(" AND ")
        );
        let Some(page) = search.page else {
            // Every match as one row of JSON text: sqlx hands SQLite's rows over one at a
            // time, which for a thousand runs costs more than the query.
            let sql = format!("SELECT {} {from}", Self::rows_json(d, None));
            return self.search_rows(&sql, &binds);
        };
        // Byte order for text on both (PostgreSQL's default collation follows the locale).
        let collate = match d {
            Dialect::Sqlite => "",
            Dialect::Postgres => " COLLATE \"C\"",
        };
        // One query: the page's ids and sort keys (the sort carries nothing wider), then their
        // rows, in the same order (the keys are the inner query's columns `k0`, `k1`, ...).
        let mut keys = String::new();
        let mut order = Vec::new();
        let mut outer = Vec::new();
        let mut terms: &[(SearchField, bool)] = &search.order;
        // Newest first is the order every search ends with anyway.
        while let [rest @ .., (SearchField::StartText, true) | (SearchField::Missing, _)] = terms {
            terms = rest;
        }
        for (i, (field, desc)) in terms.iter().enumerate() {
            if *field == SearchField::Missing {
                // The same on every run: it orders nothing.
                continue;
            }
            let x = self.search_field(field, &mut binds, &metrics);
            let k = format!("k{i}");
            keys.push_str(&format!(", {x} AS {k}"));
            let dir = if *desc { "DESC" } else { "ASC" };
            let present = matches!(field, SearchField::Metric(m) if clause_metrics.contains(&m));
            if !present {
                // As MLflow: runs without the key last, whichever the direction.
                order.push(format!("({x} IS NULL) ASC"));
                outer.push(format!("(p.{k} IS NULL) ASC"));
            }
            let c = if Self::is_text(field) { collate } else { "" };
            order.push(format!("{x}{c} {dir}"));
            outer.push(format!("p.{k}{c} {dir}"));
        }
        for o in [&mut order, &mut outer] {
            o.push(format!("r.created_at{collate} DESC"));
            o.push("r.id DESC".into());
        }
        let sql = format!(
            "SELECT {} FROM (SELECT r.id{keys} {from} ORDER BY {} LIMIT {} OFFSET {}) p \
             JOIN runs r ON r.id = p.id JOIN experiments e ON e.id = r.experiment_id",
            Self::rows_json(d, Some(&outer.join(", "))),
            order.join(", "),
            binds.push(Bind::Int(page.limit)),
            binds.push(Bind::Int(page.offset)),
        );
        self.search_rows(&sql, &binds)
    }

    /// The aggregate of a search's rows as one JSON text: an array of [`SearchRow`]s, each an
    /// array in the struct's field order, in `order` where given.
    fn rows_json(d: Dialect, order: Option<&str>) -> String {
        let order = order.map(|o| format!(" ORDER BY {o}")).unwrap_or_default();
        match d {
            Dialect::Sqlite => format!("json_group_array(json_array({SEARCH_VALUES}){order})"),
            Dialect::Postgres => {
                format!("CAST(COALESCE(json_agg(json_build_array({SEARCH_VALUES}){order}), '[]') AS TEXT)")
            }
        }
    }

    /// The rows of a search whose SQL is [`Store::rows_json`]'s aggregate (one statement, by
    /// a reader on SQLite).
    fn search_rows(&self, sql: &str, binds: &Binds) -> Result<Vec<SearchRow>, StoreError> {
        let row = self.read_row(sql, &binds.0, 1)?;
        let text = row
            .and_then(|r| r.into_iter().next().flatten())
            .unwrap_or_else(|| "[]".into());
        serde_json::from_str(&text).map_err(|e| self.fail(format!("the run search's rows: {e}")))
    }

    /// Each experiment name with the first id of its versions (MLflow's experiment id).
    pub fn experiment_ids(&self) -> Result<Vec<(i64, String)>, StoreError> {
        on_pool!(self, |pool| sqlx::query_as(
            "SELECT MIN(id), name FROM experiments GROUP BY name ORDER BY MIN(id)"
        )
        .fetch_all(pool))
    }

    /// The provenance, metric rows and parameters of each of `runs` (that exists), a few
    /// queries for all of them rather than three per run, each run's rows aggregated to one
    /// JSON text by the database.
    pub fn run_view_data(&self, runs: &[i64]) -> Result<Vec<RunViewData>, StoreError> {
        let params = match self.pool.dialect() {
            Dialect::Sqlite => {
                "json_group_array(json_array(p.job_name, p.key, p.value) ORDER BY p.job_name, p.key)"
            }
            Dialect::Postgres => {
                "CAST(COALESCE(json_agg(json_build_array(p.job_name, p.key, p.value) \
                 ORDER BY p.job_name, p.key), '[]') AS TEXT)"
            }
        };
        let tags = match self.pool.dialect() {
            Dialect::Sqlite => "json_group_array(json_array(t.key, t.value) ORDER BY t.key)",
            Dialect::Postgres => {
                "CAST(COALESCE(json_agg(json_build_array(t.key, t.value) ORDER BY t.key), '[]') AS TEXT)"
            }
        };
        let mut out = Vec::with_capacity(runs.len());
        for chunk in runs.chunks(50) {
            let list: Vec<String> = (1..=chunk.len()).map(|i| format!("${i}")).collect();
            let sql = self
                .sql(&format!(
                    "SELECT r.id, r.provenance, \
                     (SELECT {{metric_rows_json}} FROM metrics m WHERE m.run_id = r.id), \
                     (SELECT {params} FROM params p WHERE p.run_id = r.id), \
                     (SELECT {tags} FROM run_tags t WHERE t.run_id = r.id) \
                     FROM runs r WHERE r.id IN ({}) ORDER BY r.id",
                    list.join(", ")
                ))
                .into_owned();
            let rows: Vec<(i64, Option<String>, String, String, String)> = on_pool!(self, |pool| {
                let mut q = sqlx::query_as(&sql);
                for id in chunk {
                    q = q.bind(*id);
                }
                q.fetch_all(pool)
            })?;
            for (id, provenance, metrics, params, tags) in rows {
                let metrics = self.metric_rows_from_json(id, &metrics)?;
                let params: Vec<(String, String, String)> = serde_json::from_str(&params)
                    .map_err(|e| self.fail(format!("parameters of run {id}: {e}")))?;
                let tags: Vec<(String, String)> =
                    serde_json::from_str(&tags).map_err(|e| self.fail(format!("tags of run {id}: {e}")))?;
                out.push(RunViewData {
                    id,
                    provenance,
                    metrics,
                    params,
                    tags,
                });
            }
        }
        Ok(out)
    }
}

/// The metrics a search names, each once, in the order they first appear.
fn metric_names(search: &RunSearch) -> Vec<String> {
    let fields = search
        .clauses
        .iter()
        .map(|c| &c.field)
        .chain(search.order.iter().map(|(f, _)| f));
    let mut names: Vec<String> = Vec::new();
    for f in fields {
        if let SearchField::Metric(m) = f {
            if !names.contains(m) {
                names.push(m.clone());
            }
        }
    }
    names
}

/// Milliseconds since the epoch of a timestamp column (`YYYY-MM-DDTHH:MM:SS.fffZ`, UTC).
fn millis(d: Dialect, column: &str) -> String {
    match d {
        Dialect::Sqlite => {
            format!("CAST(ROUND((julianday({column}) - 2440587.5) * 86400000.0) AS INTEGER)")
        }
        Dialect::Postgres => {
            format!("CAST(ROUND(EXTRACT(EPOCH FROM CAST({column} AS TIMESTAMPTZ)) * 1000) AS BIGINT)")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::each_backend;
    use crate::tests::provenance;

    fn clause(field: SearchField, op: SearchOp, value: SearchValue) -> SearchClause {
        SearchClause { field, op, value }
    }

    fn text(s: &str) -> SearchValue {
        SearchValue::Text(s.into())
    }

    #[test]
    fn globs_match_like_patterns_literally() {
        assert_eq!(like_to_glob("a%b_c"), "a*b?c");
        assert_eq!(like_to_glob("x*y?[z]"), "x[*]y[?][[]z]");
    }

    #[test]
    fn runs_search_filters_orders_and_pages_in_sql() {
        each_backend(|s| {
            let quick = s.experiment("quick", "a", "h1").unwrap();
            let paper = s.experiment("paper", "b", "h2").unwrap();
            let mut p = provenance();
            p.details = r#"{"submitted_by": "alice"}"#.into();
            let r1 = s.create_run(quick, &p).unwrap();
            let r2 = s.queue_run(paper, &provenance()).unwrap();
            let r3 = s.queue_run(quick, &provenance()).unwrap();
            let r4 = s.create_run(quick, &provenance()).unwrap();
            s.finish_run(r1, "succeeded").unwrap();
            s.finish_run(r4, "failed").unwrap();
            let j1 = s
                .job(
                    r1,
                    "lstm_all",
                    "lstm",
                    "k1",
                    &[("epochs".into(), "5".into()), ("device".into(), "\"cpu\"".into())],
                )
                .unwrap();
            let _ = j1;
            s.job(r4, "lstm_all", "lstm", "k4", &[("epochs".into(), "20".into())])
                .unwrap();
            // Every search twice: as one page in its order, and unpaged (the same runs, in no
            // particular order).
            let ids = |mut search: RunSearch| -> Vec<i64> {
                let mut all: Vec<i64> = s.search_runs(&search).unwrap().iter().map(|r| r.id).collect();
                if search.page.is_some() {
                    return all;
                }
                search.page = Some(Page {
                    limit: 100,
                    offset: 0,
                });
                let page: Vec<i64> = s.search_runs(&search).unwrap().iter().map(|r| r.id).collect();
                let mut sorted = page.clone();
                sorted.sort_unstable();
                all.sort_unstable();
                assert_eq!(all, sorted, "{search:?}");
                page
            };
            let both = || RunSearch {
                experiments: vec!["quick".into(), "paper".into()],
                ..Default::default()
            };
            assert_eq!(ids(both()), [r4, r3, r2, r1], "newest first, then the highest id");
            assert_eq!(ids(RunSearch::default()), Vec::<i64>::new());
            let quick_only = RunSearch {
                experiments: vec!["quick".into()],
                ..Default::default()
            };
            assert_eq!(ids(quick_only.clone()), [r4, r3, r1]);
            let with = |clauses: Vec<SearchClause>| ids(RunSearch { clauses, ..both() });
            assert_eq!(
                with(vec![clause(SearchField::Status, SearchOp::Eq, text("FINISHED"))]),
                [r1]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::Status,
                    SearchOp::In,
                    SearchValue::List(vec!["FAILED".into(), "SCHEDULED".into()])
                )]),
                [r4, r3, r2]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::Status,
                    SearchOp::NotIn,
                    SearchValue::List(vec!["SCHEDULED".into()])
                )]),
                [r4, r1]
            );
            assert_eq!(
                with(vec![clause(SearchField::User, SearchOp::Eq, text("alice"))]),
                [r1]
            );
            assert_eq!(
                with(vec![clause(SearchField::User, SearchOp::Eq, text(""))]),
                [r4, r3, r2]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::RunName,
                    SearchOp::Like,
                    text("quick-%")
                )]),
                [r4, r3, r1]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::RunName,
                    SearchOp::Like,
                    text("QUICK-%")
                )]),
                Vec::<i64>::new(),
                "LIKE is case-sensitive"
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::RunName,
                    SearchOp::ILike,
                    text("QUICK-_")
                )]),
                [r4, r3, r1]
            );
            assert_eq!(
                with(vec![clause(SearchField::RunName, SearchOp::Like, text("quick*"))]),
                Vec::<i64>::new(),
                "GLOB characters are literal"
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::RunId,
                    SearchOp::Eq,
                    text(&r2.to_string())
                )]),
                [r2]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::Param("lstm_all.epochs".into()),
                    SearchOp::Eq,
                    text("5")
                )]),
                [r1]
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::Param("lstm_all.device".into()),
                    SearchOp::Eq,
                    text("cpu")
                )]),
                [r1],
                "a JSON string parameter compares as its text"
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::Param("lstm_all.epochs".into()),
                    SearchOp::Ne,
                    text("5")
                )]),
                [r4],
                "a run without the parameter never matches"
            );
            assert_eq!(
                with(vec![clause(SearchField::Missing, SearchOp::Ne, text("x"))]),
                Vec::<i64>::new()
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::StartMs,
                    SearchOp::Gt,
                    SearchValue::Number(0.0)
                )])
                .len(),
                4
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::EndMs,
                    SearchOp::Gt,
                    SearchValue::Number(0.0)
                )]),
                [r4, r1],
                "unfinished runs have no end time"
            );
            let start = s.run(r1).unwrap().unwrap().created_at;
            let day = &start[..10];
            let midnight = (chrono_like_days(day) * 86_400_000) as f64;
            assert_eq!(
                with(vec![clause(
                    SearchField::StartMs,
                    SearchOp::Ge,
                    SearchValue::Number(midnight)
                )])
                .len(),
                4
            );
            assert_eq!(
                with(vec![clause(
                    SearchField::StartMs,
                    SearchOp::Lt,
                    SearchValue::Number(midnight)
                )]),
                Vec::<i64>::new()
            );
            // A value is data, never SQL.
            assert_eq!(
                with(vec![clause(
                    SearchField::Experiment,
                    SearchOp::Eq,
                    text("quick' OR '1'='1")
                )]),
                Vec::<i64>::new()
            );
            // Order: a missing parameter (r3's) last in either direction, as MLflow; then the
            // default.
            let by = |field: SearchField, desc: bool| {
                ids(RunSearch {
                    order: vec![(field, desc)],
                    ..quick_only.clone()
                })
            };
            let epochs = || SearchField::Param("lstm_all.epochs".into());
            assert_eq!(by(epochs(), false), [r4, r1, r3], "'20' < '5' as text");
            assert_eq!(by(epochs(), true), [r1, r4, r3]);
            // r3 is queued: no end, so last both ways.
            for field in [SearchField::EndMs, SearchField::EndText] {
                for desc in [false, true] {
                    assert_eq!(by(field.clone(), desc).last(), Some(&r3), "{field:?} {desc}");
                }
            }
            assert_eq!(by(SearchField::StartText, true), [r4, r3, r1]);
            assert_eq!(by(SearchField::Status, false), [r4, r1, r3]);
            assert_eq!(by(SearchField::Missing, true), [r4, r3, r1]);
            let page = |limit, offset| {
                ids(RunSearch {
                    page: Some(Page { limit, offset }),
                    ..both()
                })
            };
            assert_eq!(page(2, 0), [r4, r3]);
            assert_eq!(page(2, 3), [r1]);
            assert_eq!(page(2, 9), Vec::<i64>::new());
            let rows = s.search_runs(&quick_only).unwrap();
            let row = rows.into_iter().find(|r| r.id == r1).unwrap();
            assert_eq!(row, SearchRow::from(s.run(r1).unwrap().unwrap()));
            let paged = RunSearch {
                page: Some(Page { limit: 1, offset: 2 }),
                ..quick_only.clone()
            };
            assert_eq!(
                s.search_runs(&paged).unwrap(),
                [row],
                "a page's rows are whole too"
            );
            assert_eq!(
                s.experiment_ids().unwrap(),
                [(quick, "quick".to_string()), (paper, "paper".to_string())]
            );

            let job = s.job(r3, "evaluate", "evaluate", "k3", &[]).unwrap();
            let rows = [
                MetricRow {
                    key: "loss".into(),
                    value: 0.1 + 0.2,
                    step: Some(1),
                    labels: r#"{"fold":"all"}"#.into(),
                },
                MetricRow {
                    key: "loss".into(),
                    value: 1e300,
                    step: Some(2),
                    labels: r#"{"fold":"all"}"#.into(),
                },
            ];
            s.metrics_seen(r3, job, &rows).unwrap();
            let data = s.run_view_data(&[r3, r1, 999]).unwrap();
            assert_eq!(data.iter().map(|d| d.id).collect::<Vec<_>>(), [r1, r3]);
            assert_eq!(data[1].metrics, rows, "values exact, in recording order");
            assert_eq!(
                data[0].params,
                [
                    ("lstm_all".into(), "device".into(), "\"cpu\"".into()),
                    ("lstm_all".into(), "epochs".into(), "5".into())
                ]
            );
            assert!(data[0].provenance.as_deref().unwrap().contains("alice"));
            assert!(data[0].metrics.is_empty());
        });
    }

    /// Days since the epoch of `YYYY-MM-DD`.
    fn chrono_like_days(date: &str) -> i64 {
        let mut d = date.split('-').map(|x| x.parse::<i64>().unwrap());
        let (y, m, day) = (d.next().unwrap(), d.next().unwrap(), d.next().unwrap());
        let y = if m <= 2 { y - 1 } else { y };
        let era = y.div_euclid(400);
        let yoe = y - era * 400;
        let doy = (153 * ((m + 9) % 12) + 2) / 5 + day - 1;
        let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
        era * 146_097 + doe - 719_468
    }
}
