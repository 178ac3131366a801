//! What the MLflow routes keep in memory between requests: the views of finished runs, and the
//! experiments' MLflow ids.

use crate::mlflow::MlflowRun;
use dyad_store::search::SearchRow;
use dyad_store::{Store, StoreError};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

/// MLflow views of finished runs, kept in memory: a run that has ended never gets another
/// metric row or parameter, so its view never changes (an entry counts only while the run's row,
/// state and resumes included, is the one it was made from). Bounded; the oldest entry goes
/// first. Also each experiment's MLflow id as last read.
pub struct RunViews {
    capacity: usize,
    entries: Mutex<ViewEntries>,
    /// `(MLflow id, name)` of every experiment name: the experiments table only grows and a
    /// name's id (its first version's) never changes, so the list is read again only when a
    /// request names an id it lacks.
    experiments: Mutex<Arc<Vec<(i64, String)>>>,
}

#[derive(Default)]
struct ViewEntries {
    views: HashMap<i64, Arc<MlflowRun>>,
    order: std::collections::VecDeque<i64>,
}

fn locked<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl RunViews {
    /// Holds up to `capacity` views (0 turns the cache off, the experiments' ids as well).
    pub fn new(capacity: usize) -> RunViews {
        RunViews {
            capacity,
            entries: Mutex::new(ViewEntries::default()),
            experiments: Mutex::new(Arc::default()),
        }
    }

    /// The kept view of each row, where it was made from that row.
    pub(crate) fn get_all(&self, rows: &[SearchRow]) -> Vec<Option<Arc<MlflowRun>>> {
        let e = locked(&self.entries);
        rows.iter()
            .map(|row| e.views.get(&row.id).filter(|v| v.row == *row).cloned())
            .collect()
    }

    pub(crate) fn put(&self, view: Arc<MlflowRun>) {
        if self.capacity == 0 {
            return;
        }
        let mut e = locked(&self.entries);
        let id = view.row.id;
        if e.views.insert(id, view).is_none() {
            e.order.push_back(id);
        }
        while e.order.len() > self.capacity {
            if let Some(old) = e.order.pop_front() {
                e.views.remove(&old);
            }
        }
    }

    /// `(MLflow id, name)` of every experiment name, by id, holding each of `wanted` that
    /// exists: the kept list when it has them all, else the store's (kept for the next).
    pub(crate) fn experiment_ids(
        &self,
        store: &Store,
        wanted: &[String],
    ) -> Result<Arc<Vec<(i64, String)>>, StoreError> {
        let known = locked(&self.experiments).clone();
        let has = |id: &String| known.iter().any(|(k, _)| k.to_string() == *id);
        if self.capacity > 0 && !wanted.is_empty() && wanted.iter().all(has) {
            return Ok(known);
        }
        let read = Arc::new(store.experiment_ids()?);
        if self.capacity > 0 {
            *locked(&self.experiments) = read.clone();
        }
        Ok(read)
    }

    /// How many views are kept.
    pub fn len(&self) -> usize {
        locked(&self.entries).views.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
