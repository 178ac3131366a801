//! The few places SQLite's and PostgreSQL's SQL differ. Every query is written once, with `$N`
//! placeholders (both drivers bind them by number) and `{token}`s for the differing pieces,
//! which [`Dialect::sql`] fills in. Keeping the differences here means two backends never
//! need two copies of a query.

use std::borrow::Cow;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dialect {
    Sqlite,
    Postgres,
}

impl Dialect {
    /// The statement that opens a transaction that writes. SQLite's default (deferred) takes
    /// the write lock only at the first write: a transaction that read first then finds the
    /// lock taken and fails at once with SQLITE_BUSY, as the busy timeout does not apply to
    /// that upgrade. `BEGIN IMMEDIATE` takes the lock first, waiting up to the busy timeout.
    /// PostgreSQL locks rows, not the database: its read-then-write transactions lock the rows
    /// they read with `{lock}` (FOR UPDATE) instead.
    pub(crate) fn begin_write(self) -> &'static str {
        match self {
            Dialect::Sqlite => "BEGIN IMMEDIATE",
            Dialect::Postgres => "BEGIN",
        }
    }

    /// The SQL of `template` for this backend. Panics on an unknown token: that is a typo in
    /// a query of this crate, which every test run on either backend finds.
    pub(crate) fn sql(self, template: &str) -> Cow<'_, str> {
        if !template.contains('{') {
            return Cow::Borrowed(template);
        }
        let mut out = String::with_capacity(template.len() + 128);
        let mut rest = template;
        while let Some(start) = rest.find('{') {
            let len = rest[start..]
                .find('}')
                .unwrap_or_else(|| panic!("unclosed token in SQL: {template}"));
            out.push_str(&rest[..start]);
            out.push_str(self.token(&rest[start + 1..start + len]));
            rest = &rest[start + len + 1..];
        }
        out.push_str(rest);
        Cow::Owned(out)
    }

    fn token(self, name: &str) -> &'static str {
        use Dialect::*;
        match (name, self) {
            // Timestamps are TEXT in one ISO form on both (PostgreSQL's in migrations/postgres).
            ("now", Sqlite) => "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
            ("now", Postgres) => "dyad_now()",
            // A run's wall seconds from its two timestamps (`r`: runs).
            ("run_seconds", Sqlite) => "(julianday(r.finished_at) - julianday(r.created_at)) * 86400.0",
            ("run_seconds", Postgres) => {
                "CAST(EXTRACT(EPOCH FROM CAST(r.finished_at AS TIMESTAMPTZ) - CAST(r.created_at AS TIMESTAMPTZ)) \
                 AS DOUBLE PRECISION)"
            }
            // Seconds since a run's lease was renewed (`heartbeat_at`, written with {now}), on
            // the database's clock: the server's for PostgreSQL; for SQLite the clock of the
            // one host whose processes share the file.
            ("lease_age_s", Sqlite) => "((julianday('now') - julianday(heartbeat_at)) * 86400.0)",
            ("lease_age_s", Postgres) => {
                "CAST(EXTRACT(EPOCH FROM statement_timestamp() - CAST(heartbeat_at AS TIMESTAMPTZ)) \
                 AS DOUBLE PRECISION)"
            }
            // The `fold` label of a metric row `m` (labels are JSON text).
            ("fold", Sqlite) => "json_extract(m.labels, '$.fold')",
            ("fold", Postgres) => "(CAST(m.labels AS JSON) ->> 'fold')",
            // `provenance` with key $1 set to the JSON text $2.
            ("provenance_with", Sqlite) => "json_set(provenance, '$.' || $1, json($2))",
            ("provenance_with", Postgres) => {
                "CAST(jsonb_set(CAST(provenance AS JSONB), ARRAY[CAST($1 AS TEXT)], CAST($2 AS JSONB)) AS TEXT)"
            }
            // Metric rows `m` as one JSON text `[[key, value, step, labels], ...]` in recording
            // order, `[]` when there are none. The value travels as text that round-trips the
            // f64 exactly: 17 significant digits in SQLite, PostgreSQL's shortest exact form.
            ("metric_rows_json", Sqlite) => {
                "json_group_array(json_array(m.key, printf('%!.17g', m.value), m.step, m.labels) ORDER BY m.id)"
            }
            ("metric_rows_json", Postgres) => {
                "CAST(COALESCE(json_agg(json_build_array(m.key, CAST(m.value AS TEXT), m.step, m.labels) \
                 ORDER BY m.id), '[]') AS TEXT)"
            }
            // A page of metric rows `m` (with their job's name, `job`) as one JSON text
            // `[[id, job, key, value, step, labels], ...]` in recording order, the values as in
            // `metric_rows_json`.
            ("metric_page_json", Sqlite) => {
                "json_group_array(json_array(m.id, m.job, m.key, printf('%!.17g', m.value), m.step, m.labels) \
                 ORDER BY m.id)"
            }
            ("metric_page_json", Postgres) => {
                "CAST(COALESCE(json_agg(json_build_array(m.id, m.job, m.key, CAST(m.value AS TEXT), m.step, \
                 m.labels) ORDER BY m.id), '[]') AS TEXT)"
            }
            // A metric's points `m` as one JSON text `[[labels, value, step, recorded_at], ...]`
            // in recording order, the values as in `metric_rows_json`.
            ("metric_points_json", Sqlite) => {
                "json_group_array(json_array(m.labels, printf('%!.17g', m.value), m.step, m.recorded_at) ORDER BY m.id)"
            }
            ("metric_points_json", Postgres) => {
                "CAST(COALESCE(json_agg(json_build_array(m.labels, CAST(m.value AS TEXT), m.step, m.recorded_at) \
                 ORDER BY m.id), '[]') AS TEXT)"
            }
            // Row locks where SQLite has none: its write transactions lock the whole database,
            // so a read-then-write there is already serialised.
            ("lock", Sqlite) => "",
            ("lock", Postgres) => "FOR UPDATE",
            // A worker passes over rows another worker is claiming instead of waiting on them.
            ("skip_locked", Sqlite) => "",
            ("skip_locked", Postgres) => "FOR UPDATE SKIP LOCKED",
            _ => panic!("unknown SQL token {{{name}}}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_filled_in_and_plain_sql_is_untouched() {
        let plain = "SELECT 1 WHERE x = $1";
        assert!(matches!(Dialect::Postgres.sql(plain), Cow::Borrowed(s) if s == plain));
        assert_eq!(
            Dialect::Sqlite.sql("UPDATE t SET at = {now} WHERE id = $1 {lock}"),
            "UPDATE t SET at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = $1 "
        );
        assert_eq!(Dialect::Postgres.sql("{now}{lock}"), "dyad_now()FOR UPDATE");
    }

    #[test]
    #[should_panic(expected = "unknown SQL token {nope}")]
    fn unknown_tokens_are_caught() {
        Dialect::Sqlite.sql("SELECT {nope}");
    }
}
