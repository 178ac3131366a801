//! The windows stage: every window of the synced tables, and how many each dyad has.

use crate::{build_windows, WindowError, WindowParams, WindowSet};
use dyad_params::Valid;
use dyad_stage::{Folders, Metric, Sink};
use std::collections::BTreeMap;

/// Builds the window set from the `synced` input into the output folder; an empty set is an
/// error (no later stage could train on it).
pub fn windows_stage(
    params: &Valid<WindowParams>,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<WindowSet, WindowError> {
    let p = params.get();
    let set = build_windows(io.input("synced")?, &io.output, p)?;
    if set.is_empty() {
        return Err(WindowError::Empty {
            samples: p.window as i64 + p.lookahead(),
        });
    }
    let mut per_dyad = BTreeMap::new();
    for d in &set.window_dyad {
        *per_dyad.entry(*d).or_insert(0usize) += 1;
    }
    for (d, n) in per_dyad {
        sink.metric(Metric::new("windows", n as f64).label("dyad", d));
    }
    sink.metric(Metric::new("segments", set.segments.len() as f64));
    Ok(set)
}
