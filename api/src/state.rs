//! What every handler shares: the store, the folders, the tokens, the bundle verifier and the
//! queue's doorbell; and the one way handlers reach the (blocking) store.

use crate::error::ApiError;
use crate::table_cache::TableCache;
use dyad_runner::BuildInfo;
use dyad_store::{GoldenCheck, Store};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use subtle::ConstantTimeEq;

/// What the registry does with a robot bundle that needs libtorch, which the API must not
/// link: the binary provides it.
pub trait BundleTools: Send + Sync {
    /// Runs the bundle's module on its golden input. `Err` only when the check itself could not
    /// run; a bundle that does not reproduce is `Ok` with `passed: false`.
    fn verify(&self, bundle: &Path) -> Result<GoldenCheck, String>;
    /// Builds the robot package for the bundle (the bundle, the node binary, its parameter
    /// file, a launch script, a README) as the folder `out`, which must not exist yet; `Err`
    /// says why not (e.g. the bundle no longer reproduces its golden vectors).
    fn package(&self, bundle: &Path, out: &Path) -> Result<(), String>;
}

/// Bearer tokens and the names they stand for (the deployments log records the name).
#[derive(Clone, Default)]
pub struct Tokens(Vec<(String, [u8; 32])>);

/// Names only: a token never reaches a log through `{:?}`.
impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.0.iter().map(|(name, _)| name))
            .finish()
    }
}

impl Tokens {
    /// `(name, token)` pairs. Only each token's SHA-256 digest is kept: the text is not held
    /// (so it cannot be logged), and a check's time does not depend on a token's length.
    pub fn new(entries: Vec<(String, String)>) -> Tokens {
        Tokens(
            entries
                .into_iter()
                .map(|(name, token)| (name, Sha256::digest(token.as_bytes()).into()))
                .collect(),
        )
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The name of the token presented. It is hashed to a fixed-length digest and compared with
    /// every token's (made once, in [`Tokens::new`]) by `subtle`: the time taken depends neither
    /// on how much of a guess was right, nor on a token's length, nor on which token matched.
    pub fn name_of(&self, presented: &str) -> Option<&str> {
        let presented: [u8; 32] = Sha256::digest(presented.as_bytes()).into();
        let mut found = None;
        for (name, digest) in &self.0 {
            let hit = same_digest(digest, &presented);
            if hit && found.is_none() {
                found = Some(name.as_str());
            }
        }
        found
    }
}

/// The one comparison of a presented token: both digests in full, in constant time.
fn same_digest(stored: &[u8; 32], presented: &[u8; 32]) -> bool {
    #[cfg(test)]
    COMPARED.with(|c| c.borrow_mut().push(stored.len()));
    stored.ct_eq(presented).into()
}

#[cfg(test)]
thread_local! {
    /// Bytes each comparison of the last checks covered (the tests' window on the timing).
    static COMPARED: std::cell::RefCell<Vec<usize>> = const { std::cell::RefCell::new(Vec::new()) };
}

pub struct ApiConfig {
    pub store: Store,
    pub artifacts: PathBuf,
    /// Where named experiments (`{"experiment": "quick"}`) are looked up.
    pub experiments: PathBuf,
    /// The only folders (canonical: [`data_root`](crate::data_root) makes them) under which an
    /// experiment submitted over HTTP may name raw data, besides the artifact store; empty:
    /// HTTP runs use simulated data or data in the artifact store only.
    pub data_roots: Vec<PathBuf>,
    pub build: BuildInfo,
    pub tokens: Tokens,
    /// Reads need a token too (the server listens beyond loopback).
    pub reads_need_token: bool,
    pub max_body_bytes: usize,
    pub verifier: Arc<dyn BundleTools>,
    /// Called after a run is queued, so idle workers start at once instead of at their next poll.
    pub on_queued: Arc<dyn Fn() + Send + Sync>,
    pub table_cache: TableCache,
    /// MLflow's views of finished runs (runs/search, runs/get).
    pub run_views: crate::RunViews,
}

#[derive(Clone)]
pub struct AppState {
    config: Arc<ApiConfig>,
    /// One permit per store connection (see [`AppState::db`]).
    db_calls: Arc<tokio::sync::Semaphore>,
    /// The dashboard's drawing of finished runs' loss curves (HTML), as many as the table cache.
    pub(crate) loss_curves: Arc<crate::table_cache::FinalCache<String>>,
}

impl AppState {
    pub fn new(config: ApiConfig) -> AppState {
        let db_calls = Arc::new(tokio::sync::Semaphore::new(config.store.connections()));
        let loss_curves = Arc::new(crate::table_cache::FinalCache::new(config.table_cache.capacity()));
        AppState {
            config: Arc::new(config),
            db_calls,
            loss_curves,
        }
    }
}

impl std::ops::Deref for AppState {
    type Target = ApiConfig;
    fn deref(&self) -> &ApiConfig {
        &self.config
    }
}

impl AppState {
    /// Runs `f` with the store on a blocking thread: the store blocks, and an async worker
    /// thread must never wait on SQLite.
    pub async fn db<T, F>(&self, f: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&ApiConfig) -> Result<T, ApiError> + Send + 'static,
    {
        // As many store calls at once as it has connections: the rest wait here as tasks, not
        // as blocking threads queued on the pool (measured: 50 clients' blocking threads waking
        // each other cost a third of a trivial request's time).
        let _permit = self
            .db_calls
            .acquire()
            .await
            .map_err(|e| ApiError::Internal(format!("the store's gate: {e}")))?;
        self.work(f).await
    }

    /// Runs `f` on a blocking thread without waiting for a store connection first: for calls
    /// that spend their time outside the store (a bundle's golden check, a robot package's
    /// build: registering a model and setting an alias), which must not hold back the reads
    /// of [`AppState::db`].
    pub async fn work<T, F>(&self, f: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&ApiConfig) -> Result<T, ApiError> + Send + 'static,
    {
        let state = self.config.clone();
        tokio::task::spawn_blocking(move || f(&state))
            .await
            .map_err(|e| ApiError::Internal(format!("a database task failed: {e}")))?
    }
}

/// The authenticated caller of a write, put in the request by the auth layer.
#[derive(Clone, Debug)]
pub struct Caller(pub String);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_match_exactly_and_never_print() {
        let t = Tokens::new(vec![("alice".into(), "0123456789abcdef".into())]);
        assert_eq!(t.name_of("0123456789abcdef"), Some("alice"));
        assert_eq!(t.name_of("0123456789abcde"), None);
        assert_eq!(t.name_of("0123456789abcdefg"), None);
        assert_eq!(format!("{t:?}"), r#"["alice"]"#);
    }

    /// What the time of a check can reveal: a check compares every token's digest in full,
    /// whatever was presented — a wrong length, a right prefix, the right token, a huge one.
    /// (The hand-written fold this replaced returned at the first length mismatch: with this
    /// hook in it, "" and "x" showed no bytes compared.)
    #[test]
    fn a_check_compares_every_token_in_full_whatever_is_presented() {
        let t = Tokens::new(vec![
            ("alice".into(), "0123456789abcdef".into()),
            ("bob".into(), "fedcba9876543210fedcba".into()),
        ]);
        let long = "y".repeat(10_000);
        for presented in [
            "",
            "x",
            "0123",
            "0123456789abcdef",
            "fedcba9876543210fedcba",
            &long,
        ] {
            COMPARED.with(|c| c.borrow_mut().clear());
            t.name_of(presented);
            let compared = COMPARED.with(|c| c.borrow().clone());
            assert_eq!(compared, [32, 32], "{:?}", &presented[..presented.len().min(8)]);
        }
    }

    #[test]
    fn every_token_is_checked_and_the_first_match_names_the_caller() {
        let t = Tokens::new(vec![
            ("alice".into(), "0123456789abcdef".into()),
            ("bob".into(), "fedcba9876543210fedcba".into()),
            ("carol".into(), "fedcba9876543210fedcba".into()),
        ]);
        assert_eq!(t.name_of("fedcba9876543210fedcba"), Some("bob"));
        assert_eq!(t.name_of(""), None);
        assert_eq!(t.name_of("Bearer 0123456789abcdef"), None);
        assert_eq!(Tokens::default().name_of("0123456789abcdef"), None);
    }
}
