//! What is made from the metrics of finished runs, kept in memory: a run that has ended
//! (succeeded, failed or cancelled) never gets another metric row, so its rMSE table (and the
//! dashboard's drawing of its loss curves) never changes and a repeated read needs no database
//! at all. Bounded; the oldest entry goes first.

use dyad_runner::StTable;
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

/// Values of finished runs by run id.
pub struct FinalCache<T> {
    capacity: usize,
    entries: Mutex<Entries<T>>,
}

/// The rMSE tables of finished runs.
pub type TableCache = FinalCache<StTable>;

struct Entries<T> {
    tables: HashMap<i64, Arc<T>>,
    /// Runs in the order their values came in.
    order: VecDeque<i64>,
}

impl<T> FinalCache<T> {
    /// Holds up to `capacity` values (0 turns the cache off).
    pub fn new(capacity: usize) -> FinalCache<T> {
        FinalCache {
            capacity,
            entries: Mutex::new(Entries {
                tables: HashMap::new(),
                order: VecDeque::new(),
            }),
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn get(&self, run: i64) -> Option<Arc<T>> {
        let e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        e.tables.get(&run).cloned()
    }

    /// Keeps the value of a run whose state is final.
    pub fn put(&self, run: i64, table: Arc<T>) {
        if self.capacity == 0 {
            return;
        }
        let mut e = self.entries.lock().unwrap_or_else(|p| p.into_inner());
        if e.tables.insert(run, table).is_none() {
            e.order.push_back(run);
        }
        while e.order.len() > self.capacity {
            if let Some(old) = e.order.pop_front() {
                e.tables.remove(&old);
            }
        }
    }
}

/// States after which a run's metrics are final.
pub fn is_final(state: &str) -> bool {
    matches!(state, "succeeded" | "failed" | "cancelled")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> Arc<StTable> {
        Arc::new(dyad_runner::st_table([("st_rmse", 1.0, r#"{"fold":"all","joint":"1"}"#)]).unwrap())
    }

    #[test]
    fn bounded_oldest_first_and_off_at_zero() {
        let c = TableCache::new(2);
        c.put(1, table());
        c.put(2, table());
        c.put(1, table());
        c.put(3, table());
        assert!(c.get(1).is_none() && c.get(2).is_some() && c.get(3).is_some());
        let off = TableCache::new(0);
        off.put(1, table());
        assert!(off.get(1).is_none());
        assert!(is_final("cancelled") && !is_final("running") && !is_final("queued"));
    }
}
