//! SQLite's hottest reads (a page of runs/search, a metric's history) on the caller's own thread.
//! Through sqlx a read is handed to the connection's thread and its answer handed back, and the
//! pool pings the connection when it comes back: four thread hand-offs a statement, which on two
//! cores under 50 clients cost more than the statement (issue 26: ~170 µs a call against ~20 µs
//! for the HTTP of a request). A reader is a connection of this process's own, lent by a lock,
//! that runs the statement where it is asked: the same SQL, the same library (sqlx links it).

use rusqlite::types::ValueRef;
use rusqlite::{Connection, OpenFlags};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Duration;

/// A value bound to a placeholder (`$1`, `$2`, ... in order).
pub(crate) enum Bind {
    Text(String),
    Real(f64),
    Int(i64),
}

/// `$q` (a sqlx query of either backend, rows or scalar) with every value of `$binds` (a
/// slice of [`Bind`]) bound, in order.
macro_rules! bound {
    ($binds:expr, $q:expr) => {{
        let mut q = $q;
        for b in $binds {
            q = match b {
                $crate::readers::Bind::Text(t) => q.bind(t.clone()),
                $crate::readers::Bind::Real(f) => q.bind(*f),
                $crate::readers::Bind::Int(i) => q.bind(*i),
            };
        }
        q
    }};
}
pub(crate) use bound;

/// Readers of a SQLite store (none for PostgreSQL), each opened the first time it is lent.
pub(crate) struct Readers {
    path: Option<PathBuf>,
    slots: Vec<Mutex<Option<Connection>>>,
}

/// A row whose columns are all text or NULL.
pub(crate) type TextRow = Vec<Option<String>>;

impl Readers {
    pub(crate) fn new(path: Option<PathBuf>, count: usize) -> Readers {
        Readers {
            path,
            slots: (0..count).map(|_| Mutex::new(None)).collect(),
        }
    }

    /// The first row of `sql` (`columns` columns, each text or NULL) with `binds`, on a free
    /// reader; `None` when there is no reader to lend (PostgreSQL, or every one is busy): the
    /// caller reads through the pool instead.
    pub(crate) fn first_row(
        &self,
        sql: &str,
        binds: &[Bind],
        columns: usize,
    ) -> Option<Result<Option<TextRow>, String>> {
        let path = self.path.as_ref()?;
        for slot in &self.slots {
            // A slot poisoned by a panic mid-read is passed over, its connection never reused.
            let Ok(mut guard) = slot.try_lock() else {
                continue;
            };
            if guard.is_none() {
                match open(path) {
                    Ok(c) => *guard = Some(c),
                    Err(e) => return Some(Err(e.to_string())),
                }
            }
            let conn = guard.as_mut()?;
            return Some(first_row(conn, sql, binds, columns).map_err(|e| e.to_string()));
        }
        None
    }
}

/// As the pool's connections (`backend::open_sqlite`), minus what only writers need.
fn open(path: &PathBuf) -> rusqlite::Result<Connection> {
    let conn = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )?;
    conn.busy_timeout(Duration::from_secs(10))?;
    conn.set_prepared_statement_cache_capacity(64);
    Ok(conn)
}

fn first_row(
    conn: &Connection,
    sql: &str,
    binds: &[Bind],
    columns: usize,
) -> rusqlite::Result<Option<TextRow>> {
    let mut stmt = conn.prepare_cached(sql)?;
    for (i, b) in binds.iter().enumerate() {
        let Some(at) = stmt.parameter_index(&format!("${}", i + 1))? else {
            continue;
        };
        match b {
            Bind::Text(t) => stmt.raw_bind_parameter(at, t)?,
            Bind::Real(f) => stmt.raw_bind_parameter(at, f)?,
            Bind::Int(n) => stmt.raw_bind_parameter(at, n)?,
        }
    }
    let mut rows = stmt.raw_query();
    let Some(row) = rows.next()? else {
        return Ok(None);
    };
    (0..columns)
        .map(|i| match row.get_ref(i)? {
            ValueRef::Null => Ok(None),
            ValueRef::Text(t) => Ok(Some(
                std::str::from_utf8(t)
                    .map_err(rusqlite::Error::Utf8Error)?
                    .to_string(),
            )),
            other => Err(rusqlite::Error::InvalidColumnType(
                i,
                format!("column {i} (a reader's columns are text)"),
                other.data_type(),
            )),
        })
        .collect::<rusqlite::Result<TextRow>>()
        .map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{each_backend, TestStore};
    use crate::tests::provenance;

    const SQL: &str = "SELECT e.name, r.created_at FROM runs r JOIN experiments e ON e.id = r.experiment_id \
                       WHERE r.id = $1 AND e.name = $2";

    /// The same row whichever way the read goes: by a reader, through the pool when every
    /// reader is lent, or on PostgreSQL (which has none).
    #[test]
    fn a_read_by_a_reader_is_the_read_through_the_pool() {
        each_backend(|s: &mut TestStore| {
            let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            let binds = [Bind::Int(run), Bind::Text("quick".into())];
            let first = s.read_row(SQL, &binds, 2).unwrap().expect("the run's row");
            assert_eq!(first[0].as_deref(), Some("quick"));
            assert!(first[1].is_some());
            let lent: Vec<_> = s.readers.slots.iter().map(|m| m.lock().unwrap()).collect();
            assert_eq!(s.read_row(SQL, &binds, 2).unwrap(), Some(first.clone()));
            drop(lent);
            assert_eq!(s.read_row(SQL, &binds, 2).unwrap(), Some(first));
            let other = [Bind::Int(run), Bind::Text("other".into())];
            assert_eq!(s.read_row(SQL, &other, 2).unwrap(), None);
        });
    }

    /// A reader sees what the pool has committed the moment it is committed.
    #[test]
    fn a_reader_sees_each_write_of_the_pool() {
        each_backend(|s: &mut TestStore| {
            let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
            for _ in 0..3 {
                let run = s.create_run(e, &provenance()).unwrap();
                let binds = [Bind::Int(run), Bind::Text("quick".into())];
                assert!(s.read_row(SQL, &binds, 2).unwrap().is_some(), "run {run}");
            }
        });
    }

    #[test]
    fn a_column_that_is_not_text_is_refused_with_its_place() {
        each_backend(|s: &mut TestStore| {
            let e = s.experiment("quick", "name = \"quick\"", "abc").unwrap();
            let run = s.create_run(e, &provenance()).unwrap();
            let err = s
                .read_row(
                    "SELECT r.created_at, r.id FROM runs r WHERE r.id = $1",
                    &[Bind::Int(run)],
                    2,
                )
                .unwrap_err()
                .to_string();
            assert!(err.contains("index: 1") || err.contains("column 1"), "{err}");
        });
    }
}
