//! Where the store lives, as given on a command line (`--db`): a SQLite file (a plain path or
//! `sqlite://PATH`) or a PostgreSQL server (`postgres://` / `postgresql://` URL). Shown, it
//! never carries a password, so error messages and logs can print it.

use crate::StoreError;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

#[derive(Clone, PartialEq, Eq)]
pub enum DbLocation {
    Sqlite(PathBuf),
    /// The URL as given (passed to the driver as is; shown without its password).
    Postgres(url::Url),
}

impl DbLocation {
    /// The SQLite file, when the store is one.
    pub fn sqlite_path(&self) -> Option<&Path> {
        match self {
            DbLocation::Sqlite(p) => Some(p),
            DbLocation::Postgres(_) => None,
        }
    }

    /// Whether this is a SQLite file that does not exist yet (a server is never "missing"
    /// before it is asked).
    pub fn is_missing_file(&self) -> bool {
        self.sqlite_path().is_some_and(|p| !p.exists())
    }

    /// Like `Path::display`, so a `--db` argument prints the same whether path or URL.
    pub fn display(&self) -> &Self {
        self
    }
}

impl From<&Path> for DbLocation {
    fn from(path: &Path) -> DbLocation {
        DbLocation::Sqlite(path.into())
    }
}

impl FromStr for DbLocation {
    type Err = StoreError;

    fn from_str(s: &str) -> Result<DbLocation, StoreError> {
        let bad = |reason: String| StoreError::Location {
            given: redact_unparsed(s),
            reason,
        };
        if s.is_empty() {
            return Err(bad(
                "empty: give a file path, sqlite://PATH or postgres://HOST/DB".into(),
            ));
        }
        if let Some(path) = s.strip_prefix("sqlite://") {
            if path.is_empty() {
                return Err(bad("no file after sqlite://: write sqlite://PATH".into()));
            }
            return Ok(DbLocation::Sqlite(path.into()));
        }
        let Some((scheme, _)) = s.split_once("://") else {
            return Ok(DbLocation::Sqlite(s.into()));
        };
        if scheme != "postgres" && scheme != "postgresql" {
            return Err(bad(format!(
                "unknown scheme {scheme}://: use a file path, sqlite://PATH or postgres://HOST/DB"
            )));
        }
        let url = url::Url::parse(s).map_err(|e| bad(format!("not a valid URL: {e}")))?;
        // The driver's own reading of the URL, so a bad option fails here, not at first use.
        sqlx::postgres::PgConnectOptions::from_str(url.as_str())
            .map_err(|e| bad(format!("not a usable PostgreSQL URL: {e}")))?;
        Ok(DbLocation::Postgres(url))
    }
}

impl fmt::Display for DbLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DbLocation::Sqlite(p) => write!(f, "{}", p.display()),
            DbLocation::Postgres(url) => write!(f, "{}", redact(url)),
        }
    }
}

/// Debug shows the redacted form too: a `{:?}` in a log must not leak the password either.
impl fmt::Debug for DbLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DbLocation::Sqlite(p) => f.debug_tuple("Sqlite").field(p).finish(),
            DbLocation::Postgres(url) => f.debug_tuple("Postgres").field(&redact(url)).finish(),
        }
    }
}

/// The URL with any password (in the user part or a `password=` option) replaced by `***`.
fn redact(url: &url::Url) -> String {
    let mut shown = url.clone();
    if shown.password().is_some() {
        let _ = shown.set_password(Some("***"));
    }
    if shown.query_pairs().any(|(k, _)| k == "password") {
        let pairs: Vec<(String, String)> = url
            .query_pairs()
            .map(|(k, v)| {
                let v = if k == "password" {
                    "***".into()
                } else {
                    v.into_owned()
                };
                (k.into_owned(), v)
            })
            .collect();
        shown.query_pairs_mut().clear().extend_pairs(pairs);
    }
    shown.to_string()
}

/// A location that did not parse, shown without what could be a password: everything from
/// the user part's `:` to its `@`, and every query string, is dropped.
fn redact_unparsed(s: &str) -> String {
    let Some((scheme, rest)) = s.split_once("://") else {
        return s.to_string();
    };
    let rest = rest.split('?').next().unwrap_or_default();
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    let authority = match authority.rsplit_once('@') {
        Some((user, host)) => format!("{}:***@{host}", user.split(':').next().unwrap_or_default()),
        None => authority.to_string(),
    };
    let query = if s.contains('?') { "?..." } else { "" };
    format!("{scheme}://{authority}{path}{query}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> DbLocation {
        s.parse().unwrap()
    }

    #[test]
    fn paths_and_sqlite_urls_are_files_postgres_urls_are_servers() {
        assert_eq!(
            parse(".dyad/dyad.sqlite"),
            DbLocation::Sqlite(".dyad/dyad.sqlite".into())
        );
        assert_eq!(
            parse("sqlite:///tmp/a b.sqlite"),
            DbLocation::Sqlite("/tmp/a b.sqlite".into())
        );
        assert_eq!(parse("sqlite://rel/x.db"), DbLocation::Sqlite("rel/x.db".into()));
        for url in ["postgres://u@localhost:5433/dyad", "postgresql://localhost/dyad"] {
            assert!(matches!(parse(url), DbLocation::Postgres(_)), "{url}");
            assert_eq!(parse(url).to_string(), url);
            assert!(!parse(url).is_missing_file());
        }
        assert!(parse("/surely/not/here.sqlite").is_missing_file());
        for (bad, says) in [
            ("", "give a file path"),
            ("sqlite://", "write sqlite://PATH"),
            ("mysql://localhost/x", "unknown scheme mysql://"),
            ("postgres://host:notaport/db", "not a valid URL"),
        ] {
            let e = bad.parse::<DbLocation>().unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn passwords_are_never_shown() {
        let loc = parse("postgres://alice:s3cret@db.lab:5432/dyad?sslmode=prefer&password=s3cret");
        for shown in [loc.to_string(), format!("{loc:?}")] {
            assert!(!shown.contains("s3cret"), "{shown}");
            assert!(
                shown.contains("alice") && shown.contains("db.lab:5432/dyad"),
                "{shown}"
            );
        }
        let e = "postgres://alice:s3cret@db.lab:notaport/dyad?password=s3cret"
            .parse::<DbLocation>()
            .unwrap_err()
            .to_string();
        assert!(!e.contains("s3cret") && e.contains("alice:***@db.lab"), "{e}");
    }
}
