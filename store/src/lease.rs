//! Leases on running runs (issue 19.5). The runner that owns a run renews `runs.heartbeat_at`
//! every [`LEASE_INTERVAL`]; a running run not renewed for [`LEASE_INTERVALS_TO_EXPIRY`] of its
//! owner's intervals (`runs.lease_s`, recorded with each claim) is orphaned, whatever host its
//! runner was on, and the next runner or worker takes it over. A pid says nothing across hosts
//! and can be reused; a lease needs only the database.
//!
//! Every time is the database's: `heartbeat_at` is written with `{now}` and its age is taken in
//! SQL (`{lease_age_s}`), so with PostgreSQL only the server's clock counts, and SQLite (one
//! host by design: WAL needs shared memory) has one clock anyway. Clients' clocks never meet.
//!
//! One shortcut, never a way to keep a run: when the owner's token says it ran on this very
//! machine (same boot id, same pid namespace) and its process is gone or its pid now belongs to
//! a process started at another time, the owner is provably dead and its run is orphaned at
//! once, so `dyad run` after a `kill -9` resumes without waiting out the lease. A stopped or
//! slow owner is alive there and keeps its run until the lease expires, like a remote one.
//!
//! The owner is a random token per store (one store per runner or worker), not a pid: two
//! workers of one `dyad serve` are two owners. Renewals and the owner's writes of the run
//! (jobs, metrics, provenance, its end) are compare-and-set on the token, so a runner that
//! was stopped past its lease and wakes up learns it lost the run (`renew_lease` is `false`,
//! a write is [`StoreError::LeaseLost`]) and has written nothing after the takeover.

use crate::backend::on_pool;
use crate::{Store, StoreError};
use std::time::Duration;

/// How often a runner renews the lease on its run.
pub const LEASE_INTERVAL: Duration = Duration::from_secs(5);

/// A run whose lease is older than this many of its owner's intervals is orphaned.
pub const LEASE_INTERVALS_TO_EXPIRY: u32 = 3;

/// Overrides [`LEASE_INTERVAL`] in milliseconds for the stores a process opens (tests: a
/// stopped runner's run is orphaned in about a second). Each claim records its interval, so
/// runners with different settings still judge each other's leases right.
pub const LEASE_INTERVAL_MS_VAR: &str = "DYAD_LEASE_INTERVAL_MS";

/// The interval the stores of this process use: [`LEASE_INTERVAL_MS_VAR`] or the default.
pub(crate) fn interval_from_env() -> Result<Duration, StoreError> {
    interval_from(std::env::var(LEASE_INTERVAL_MS_VAR).ok())
}

/// The interval a setting of [`LEASE_INTERVAL_MS_VAR`] (`None`: unset) asks for.
pub(crate) fn interval_from(setting: Option<String>) -> Result<Duration, StoreError> {
    let Some(value) = setting else {
        return Ok(LEASE_INTERVAL);
    };
    match value.trim().parse::<u64>() {
        Ok(ms) if (10..=3_600_000).contains(&ms) => Ok(Duration::from_millis(ms)),
        _ => Err(StoreError::Setting {
            var: LEASE_INTERVAL_MS_VAR,
            value,
            reason: format!(
                "want whole milliseconds from 10 to 3600000 (one hour), or unset for {} s",
                LEASE_INTERVAL.as_secs()
            ),
        }),
    }
}

/// Where a process runs and which one it is, as far as this machine can tell: the kernel's
/// boot id, the pid namespace, the pid and the process's start time (clock ticks since boot,
/// which tell a reused pid from the first). `None` where `/proc` does not say.
fn identity(pid: u32) -> Option<(String, String, String)> {
    let boot = std::fs::read_to_string("/proc/sys/kernel/random/boot_id").ok()?;
    let ns = std::fs::read_link(format!("/proc/{pid}/ns/pid")).ok()?;
    let machine = format!("{}~{}", boot.trim(), ns.display());
    Some((machine, pid.to_string(), start_ticks(pid)?))
}

/// The start time of process `pid` (field 22 of `/proc/<pid>/stat`, after the command name,
/// which may hold spaces); `None` when it is gone or a zombie (dead, not yet reaped).
fn start_ticks(pid: u32) -> Option<String> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let mut fields = stat[stat.rfind(')')? + 2..].split(' ');
    let state = fields.next()?;
    if state == "Z" || state == "X" {
        return None;
    }
    fields.nth(18).map(str::to_string)
}

/// A token no other store shares: this process's identity ([`identity`]) and 128 bits from
/// std's randomly seeded hasher keys (unique, not secret: it guards against mistakes, not
/// against attackers).
pub(crate) fn new_token() -> String {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static SEQ: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let seq = SEQ.fetch_add(1, Ordering::Relaxed);
    let word = |i: u64| {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u64(i);
        h.write_u64(seq);
        h.write_u128(nanos);
        h.finish()
    };
    let pid = std::process::id();
    let (machine, pid, start) = identity(pid).unwrap_or(("-".into(), pid.to_string(), "-".into()));
    format!("{machine}/{pid}/{start}/{:016x}{:016x}", word(0), word(1))
}

/// Whether the owner named by `token` provably died: it ran on this machine (same boot, same
/// pid namespace) and its pid is gone or belongs to a process started at another time. False
/// whenever that cannot be told (another machine, a token from before leases, no `/proc`).
pub(crate) fn owner_died_here(token: Option<&str>) -> bool {
    let Some(mut parts) = token.map(|t| t.split('/')) else {
        return false;
    };
    let (Some(machine), Some(pid), Some(start)) = (parts.next(), parts.next(), parts.next()) else {
        return false;
    };
    let Some((here, ..)) = identity(std::process::id()) else {
        return false;
    };
    let Ok(pid) = pid.parse::<u32>() else {
        return false;
    };
    machine == here && start != "-" && start_ticks(pid).is_none_or(|now| now != start)
}

/// SQL: the row of `runs` (columns unqualified) is a running run whose lease has expired. A
/// running run without a lease (recorded before leases existed) is orphaned too.
pub(crate) fn orphaned() -> String {
    format!(
        "(state = 'running' AND (heartbeat_at IS NULL OR lease_s IS NULL \
         OR {{lease_age_s}} > lease_s * {LEASE_INTERVALS_TO_EXPIRY}))"
    )
}

impl Store {
    /// How often the owner of a run this store claims must renew its lease.
    pub fn lease_interval(&self) -> Duration {
        self.lease_interval
    }

    /// This store with another lease interval for the runs it claims from now on (tests).
    pub fn with_lease_interval(mut self, interval: Duration) -> Store {
        self.lease_interval = interval;
        self
    }

    /// Renews this store's lease on `run`, compare-and-set on its token: `false` when the run
    /// is no longer this store's (another runner took it over, or it ended), and its runner
    /// must stop.
    pub fn renew_lease(&self, run: i64) -> Result<bool, StoreError> {
        let sql = self.sql(
            "UPDATE runs SET heartbeat_at = {now}, lease_s = $3 \
             WHERE id = $1 AND owner_token = $2 AND state = 'running'",
        );
        let updated = on_pool!(self, |pool| async {
            sqlx::query(&sql)
                .bind(run)
                .bind(&self.token)
                .bind(self.lease_interval.as_secs_f64())
                .execute(pool)
                .await
                .map(|r| r.rows_affected())
        })?;
        Ok(updated == 1)
    }

    /// `Ok` when a fenced write found the lease held, else [`StoreError::LeaseLost`].
    pub(crate) fn held(&self, run: i64, held: bool) -> Result<(), StoreError> {
        if held {
            Ok(())
        } else {
            Err(self.lease_lost(run))
        }
    }

    pub(crate) fn lease_lost(&self, run: i64) -> StoreError {
        StoreError::LeaseLost {
            location: self.location.clone(),
            run,
        }
    }
}
