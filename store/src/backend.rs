//! The two connection pools a store can have, opened with their settings and migrations
//! (`migrations/sqlite/`, `migrations/postgres/`: the same files, each in its dialect).

use crate::dialect::Dialect;
use crate::{DbLocation, StoreError};
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions};
use sqlx::Connection;
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

/// Connections a store's pool holds (either backend): more callers at once than this wait.
pub const CONNECTIONS: u32 = 4;

pub(crate) enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

pub(crate) static SQLITE_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/sqlite");
pub(crate) static POSTGRES_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("../migrations/postgres");

/// Runs `$body`, an async expression using the pool bound to `$pool`, on whichever pool the
/// store has, and turns its `sqlx::Error` into the store's error. The body is written once and
/// compiled once per backend, each copy with that backend's concrete types; it must evaluate
/// to the same `Result<T, sqlx::Error>` on both (so no driver-specific row or result types).
macro_rules! on_pool {
    ($store:expr, |$pool:ident| $body:expr) => {{
        let store: &$crate::Store = $store;
        let result = match &store.pool {
            $crate::backend::Pool::Sqlite($pool) => store.rt.block_on($body),
            $crate::backend::Pool::Postgres($pool) => store.rt.block_on($body),
        };
        result.map_err(|e| store.err(e))
    }};
}
pub(crate) use on_pool;

impl crate::Store {
    /// The first row of a read of one statement whose `columns` columns are all text or NULL,
    /// its `$N` placeholders bound to `binds`: on SQLite on the caller's thread by one of the
    /// store's readers ([`crate::readers`]) where one is free, else through the pool.
    pub(crate) fn read_row(
        &self,
        sql: &str,
        binds: &[crate::readers::Bind],
        columns: usize,
    ) -> Result<Option<crate::readers::TextRow>, StoreError> {
        if let Some(read) = self.readers.first_row(sql, binds, columns) {
            return read.map_err(|e| self.fail(e));
        }
        on_pool!(self, |pool| async move {
            let row = crate::readers::bound!(binds, sqlx::query(sql))
                .fetch_optional(pool)
                .await?;
            row.map(|r| {
                (0..columns)
                    .map(|i| sqlx::Row::try_get::<Option<String>, _>(&r, i))
                    .collect::<Result<Vec<_>, _>>()
            })
            .transpose()
        })
    }
}

impl Pool {
    pub(crate) fn dialect(&self) -> Dialect {
        match self {
            Pool::Sqlite(_) => Dialect::Sqlite,
            Pool::Postgres(_) => Dialect::Postgres,
        }
    }

    pub(crate) async fn open(location: &DbLocation) -> Result<Pool, StoreError> {
        match location {
            DbLocation::Sqlite(path) => open_sqlite(path).await.map(Pool::Sqlite),
            DbLocation::Postgres(url) => open_postgres(location, url).await.map(Pool::Postgres),
        }
    }
}

fn error(path: &Path, e: &dyn std::fmt::Display) -> StoreError {
    StoreError::Db {
        location: path.into(),
        message: e.to_string(),
    }
}

/// WAL so readers (the HTTP API) never wait on the writer; a busy timeout so two writers
/// queue instead of failing; foreign keys, which SQLite leaves off by default.
async fn open_sqlite(path: &Path) -> Result<SqlitePool, StoreError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| error(path, &e))?;
    }
    let options = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true);
    // A SQLite connection is a file this process has open: nothing to test before lending it,
    // and the test is a round trip to the connection's thread on every query.
    let pool = SqlitePoolOptions::new()
        .max_connections(CONNECTIONS)
        .test_before_acquire(false)
        .connect_with(options)
        .await
        .map_err(|e| error(path, &e))?;
    SQLITE_MIGRATIONS.run(&pool).await.map_err(|e| error(path, &e))?;
    Ok(pool)
}

/// One connection first, so an unreachable server fails at once with the driver's reason
/// (the pool would retry a refused connection until its acquire timeout and then only say
/// it timed out); it applies the migrations, then the pool takes over.
async fn open_postgres(location: &DbLocation, url: &url::Url) -> Result<PgPool, StoreError> {
    let err = |message: String| StoreError::Db {
        location: location.clone(),
        message,
    };
    let options = PgConnectOptions::from_str(url.as_str()).map_err(|e| err(e.to_string()))?;
    let mut conn = sqlx::PgConnection::connect_with(&options).await.map_err(|e| {
        let fix = match e {
            sqlx::Error::Database(_) => {
                "check the user, password and database name in the URL (`createdb NAME` makes a database)"
            }
            _ => "is the server running? start one with `scripts/postgres start DIR [PORT]`",
        };
        err(format!("cannot connect: {e}; {fix}"))
    })?;
    POSTGRES_MIGRATIONS
        .run(&mut conn)
        .await
        .map_err(|e| err(format!("migrations/postgres: {e}")))?;
    conn.close().await.map_err(|e| err(e.to_string()))?;
    PgPoolOptions::new()
        .max_connections(CONNECTIONS)
        .connect_with(options)
        .await
        .map_err(|e| err(e.to_string()))
}
