//! The two migration folders must describe one schema: the same files, and once applied the
//! same tables, columns, nullability, primary keys and named indexes. And the SQLite files must
//! never change: sqlx refuses a database whose applied migration's checksum differs.

use crate::backend::{Pool, POSTGRES_MIGRATIONS, SQLITE_MIGRATIONS};
use crate::testing::backends;
use crate::Store;
use std::collections::BTreeSet;
use std::path::Path;

#[derive(Debug, PartialEq)]
struct Schema {
    /// (table, column, nullable)
    columns: BTreeSet<(String, String, bool)>,
    /// (table, column) of each primary key
    primary_keys: BTreeSet<(String, String)>,
    /// Indexes created by name (not those behind a UNIQUE or PRIMARY KEY constraint).
    indexes: BTreeSet<String>,
}

fn schema(s: &Store) -> Schema {
    let (columns, primary_keys, indexes) = match &s.pool {
        Pool::Sqlite(pool) => s.rt.block_on(async {
            let cols: Vec<(String, String, bool, i64)> = sqlx::query_as(
                "SELECT m.name, p.name, p.\"notnull\", p.pk FROM sqlite_master m, pragma_table_info(m.name) p \
                 WHERE m.type = 'table' AND m.name NOT LIKE 'sqlite_%' AND m.name != '_sqlx_migrations'",
            )
            .fetch_all(pool)
            .await
            .unwrap();
            let indexes: Vec<String> =
                sqlx::query_scalar("SELECT name FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL")
                    .fetch_all(pool)
                    .await
                    .unwrap();
            // A SQLite primary key column may hold NULL unless declared NOT NULL; no row here
            // ever has one, and PostgreSQL's key columns are NOT NULL by definition.
            let columns = cols.iter().map(|(t, c, notnull, pk)| (t.clone(), c.clone(), !notnull && *pk == 0));
            let keys = cols.iter().filter(|(.., pk)| *pk > 0).map(|(t, c, ..)| (t.clone(), c.clone()));
            (columns.collect(), keys.collect(), indexes.into_iter().collect())
        }),
        Pool::Postgres(pool) => s.rt.block_on(async {
            let cols: Vec<(String, String, bool)> = sqlx::query_as(
                "SELECT CAST(table_name AS TEXT), CAST(column_name AS TEXT), is_nullable = 'YES' \
                 FROM information_schema.columns \
                 WHERE table_schema = current_schema() AND table_name != '_sqlx_migrations'",
            )
            .fetch_all(pool)
            .await
            .unwrap();
            let keys: Vec<(String, String)> = sqlx::query_as(
                "SELECT CAST(k.table_name AS TEXT), CAST(k.column_name AS TEXT) \
                 FROM information_schema.table_constraints c JOIN information_schema.key_column_usage k \
                 ON k.constraint_name = c.constraint_name AND k.table_schema = c.table_schema \
                 WHERE c.constraint_type = 'PRIMARY KEY' AND c.table_schema = current_schema() \
                 AND c.table_name != '_sqlx_migrations'",
            )
            .fetch_all(pool)
            .await
            .unwrap();
            let indexes: Vec<String> = sqlx::query_scalar(
                "SELECT CAST(indexname AS TEXT) FROM pg_indexes WHERE schemaname = current_schema() \
                 AND indexname NOT IN (SELECT conname FROM pg_constraint)",
            )
            .fetch_all(pool)
            .await
            .unwrap();
            (
                cols.into_iter().collect(),
                keys.into_iter().collect(),
                indexes.into_iter().collect(),
            )
        }),
    };
    Schema {
        columns,
        primary_keys,
        indexes,
    }
}

fn file_names(folder: &str) -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../migrations")
        .join(folder);
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|f| f.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn both_folders_have_the_same_migrations() {
    assert_eq!(file_names("sqlite"), file_names("postgres"));
    let versions = |m: &sqlx::migrate::Migrator| -> Vec<(i64, String)> {
        m.iter().map(|m| (m.version, m.description.to_string())).collect()
    };
    assert_eq!(versions(&SQLITE_MIGRATIONS), versions(&POSTGRES_MIGRATIONS));
    assert!(!SQLITE_MIGRATIONS.migrations.is_empty());
}

/// SHA-384 of the SQLite files as first applied (when they lived in `migrations/`): databases
/// made since then record these, and open only while the files still match.
#[test]
fn applied_sqlite_migrations_are_unchanged() {
    let applied = [
        "fab004a8328c6631a978622bcdf22370576581fe1db974818110f3500f23880286f81835af66ef4c2e7c1a19e94f0435",
        "0e336fde7fbc5c78023ed6ea9f26eab490ce3b8e0389d98fb03c8468fe30bd033879eea3243da511bc0af8108fb31720",
        "ff354a4ac2bae6e790d478fe357457f2f75bd5c9ac57a03b823bae2ea94660998c0cdb1b129d980877b2f4fed1c7860f",
        "ebe6ad31ae01c257403b4af43ec4dd73624574d8198cc4ac2b440bbca30bcd1885f036b51370d1c54f8b01018824ca74",
        "fbd85770c64cb2014e9f8f1c1651e20847c5442126c21bac54fc85792a921b87173efd734a272dfd1511849ed68f54e1",
        "6ef7b1ce085646980a0a175a54b92374770cec6c1587176aa65d83f5ebe6ff0605adab1e712cfa2ef497178f1ab56116",
        "83491f00accc5a1fdc76088da538b6c7a2da701455888ec615c3a40d18cf02cbae67561d0905c62479495c6becbe2403",
        "3d8c7d78eac13fcbec9d76dfa62c27d058c993dc064129266a2907db6ef5f579bcd9203ef64640847a3fbccb6bac1d86",
    ];
    assert_eq!(
        SQLITE_MIGRATIONS.iter().count(),
        applied.len(),
        "a new migration's checksum goes here once applied"
    );
    for (m, want) in SQLITE_MIGRATIONS.iter().zip(applied) {
        let got: String = m.checksum.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(
            got, want,
            "migrations/sqlite/{:04}_{}.sql changed: existing databases would no longer open; \
             add a new migration instead",
            m.version, m.description
        );
    }
}

#[test]
fn both_backends_migrate_to_the_same_schema() {
    let mut schemas = backends().into_iter().map(|b| {
        let store = b.fresh();
        (b.name(), schema(&store))
    });
    let (_, sqlite) = schemas.next().unwrap();
    assert!(sqlite
        .columns
        .contains(&("metrics".into(), "labels".into(), false)));
    assert!(
        sqlite.indexes.contains("metrics_identity"),
        "{:?}",
        sqlite.indexes
    );
    for (name, other) in schemas {
        assert_eq!(sqlite, other, "sqlite (left) and {name} (right) schemas differ");
    }
}
