//! Fresh stores for tests, on every backend under test: a SQLite file always, and a PostgreSQL
//! database when `DYAD_TEST_POSTGRES_URL` names a server (e.g.
//! `postgres://postgres@localhost:5433/postgres`, as `scripts/postgres start` prints). Each
//! store gets a database of its own, dropped when the test ends. Without the URL, PostgreSQL
//! is skipped with one line on stderr, unless `DYAD_REQUIRE_POSTGRES=1` (CI), which makes the
//! tests fail instead.

use crate::{DbLocation, Store};
use sqlx::Connection;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

pub const POSTGRES_URL_VAR: &str = "DYAD_TEST_POSTGRES_URL";
pub const REQUIRE_POSTGRES_VAR: &str = "DYAD_REQUIRE_POSTGRES";

#[derive(Clone, Debug)]
pub enum Backend {
    Sqlite,
    /// A server; tests make their databases on it.
    Postgres(url::Url),
}

/// The backends to test: SQLite, and PostgreSQL when its server is given. Panics when
/// PostgreSQL is required but not given, or given as something that is not a postgres:// URL.
pub fn backends() -> Vec<Backend> {
    let mut all = vec![Backend::Sqlite];
    match std::env::var(POSTGRES_URL_VAR) {
        Ok(url) if !url.is_empty() => match url.parse::<DbLocation>() {
            Ok(DbLocation::Postgres(url)) => all.push(Backend::Postgres(url)),
            other => {
                panic!("{POSTGRES_URL_VAR}: want a postgres://USER@HOST:PORT/DB server URL, got {other:?}")
            }
        },
        _ if std::env::var(REQUIRE_POSTGRES_VAR).is_ok_and(|v| v == "1") => panic!(
            "{REQUIRE_POSTGRES_VAR}=1 but {POSTGRES_URL_VAR} is not set: start a server \
             (scripts/postgres start /tmp/pgdata 5433) and set {POSTGRES_URL_VAR} to the URL it prints"
        ),
        _ => {
            static SAID: std::sync::Once = std::sync::Once::new();
            // Straight to stderr: the test harness captures eprintln!, and this line is for
            // whoever runs the tests.
            SAID.call_once(|| {
                use std::io::Write;
                let _ = writeln!(
                    std::io::stderr(),
                    "dyad-store tests: PostgreSQL skipped ({POSTGRES_URL_VAR} is not set)"
                );
            });
        }
    }
    all
}

/// Runs `test` on a fresh store of each backend in turn; the backend's name is printed first,
/// so a failure's captured output says which one failed.
pub fn each_backend(test: impl Fn(&mut TestStore)) {
    for backend in backends() {
        eprintln!("backend: {}", backend.name());
        test(&mut backend.fresh());
    }
}

impl Backend {
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Sqlite => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }

    /// A new, empty, migrated store.
    pub fn fresh(&self) -> TestStore {
        match self {
            Backend::Sqlite => {
                let dir = tempfile::tempdir().expect("a temporary folder");
                let path = dir.path().join("store.sqlite");
                TestStore {
                    store: Some(Store::open(&path).unwrap_or_else(|e| panic!("{e}"))),
                    location: DbLocation::Sqlite(path),
                    _dir: Some(dir),
                    _database: None,
                }
            }
            Backend::Postgres(server) => {
                let db = ScratchDatabase::create(server);
                let mut url = server.clone();
                url.set_path(&db.name);
                let location = DbLocation::Postgres(url);
                TestStore {
                    store: Some(Store::open_at(&location).unwrap_or_else(|e| panic!("{e}"))),
                    location,
                    _dir: None,
                    _database: Some(db),
                }
            }
        }
    }
}

/// A store that goes away with its file or database when dropped.
pub struct TestStore {
    store: Option<Store>,
    location: DbLocation,
    _dir: Option<tempfile::TempDir>,
    _database: Option<ScratchDatabase>,
}

impl TestStore {
    pub fn location(&self) -> &DbLocation {
        &self.location
    }

    /// Closes the store and opens it again (migrations already applied must not run twice).
    pub fn reopen(&mut self) {
        drop(self.store.take());
        self.store = Some(Store::open_at(&self.location).unwrap_or_else(|e| panic!("{e}")));
    }

    /// The store itself, for a caller that must own it (an API server); its database stays
    /// until this guard is dropped.
    pub fn take(&mut self) -> Store {
        self.store.take().expect("the store was taken already")
    }
}

impl std::ops::Deref for TestStore {
    type Target = Store;

    fn deref(&self) -> &Store {
        self.store.as_ref().expect("the store was taken")
    }
}

impl Drop for TestStore {
    fn drop(&mut self) {
        // The store's connections close before its database is dropped.
        drop(self.store.take());
    }
}

struct ScratchDatabase {
    server: url::Url,
    name: String,
}

fn block_on<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a tokio runtime")
        .block_on(f)
}

impl ScratchDatabase {
    fn create(server: &url::Url) -> ScratchDatabase {
        static SEQ: AtomicU64 = AtomicU64::new(0);
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let name = format!(
            "dyad_test_{}_{}_{nanos}",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        );
        // A database name cannot be a bound parameter; this one is made of [a-z0-9_] only.
        block_on(async {
            let mut conn = sqlx::PgConnection::connect(server.as_str()).await?;
            sqlx::query(&format!("CREATE DATABASE \"{name}\"")).execute(&mut conn).await?;
            conn.close().await
        })
        .unwrap_or_else(|e| {
            panic!(
                "creating test database {name} on {}: {e} (is the server up? scripts/postgres start DIR PORT)",
                DbLocation::Postgres(server.clone())
            )
        });
        ScratchDatabase {
            server: server.clone(),
            name,
        }
    }
}

impl Drop for ScratchDatabase {
    fn drop(&mut self) {
        let dropped = block_on(async {
            let mut conn = sqlx::PgConnection::connect(self.server.as_str()).await?;
            sqlx::query(&format!("DROP DATABASE IF EXISTS \"{}\" WITH (FORCE)", self.name))
                .execute(&mut conn)
                .await?;
            conn.close().await
        });
        // No panic in a drop (it may run while a failed test unwinds): say it and go on.
        if let Err(e) = dropped {
            eprintln!("test database {} was not dropped: {e}", self.name);
        }
    }
}
