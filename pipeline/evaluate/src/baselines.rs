//! The two baselines every fold's model is compared with, on the fold's own test windows.

use dyad_windows::{Fold, WindowSet};

/// Per fold: the mirrored patient copy, and the per-phase mean fitted on the fold's own
/// training windows; rMSE per feature in raw units.
pub fn baselines(set: &WindowSet, folds: &[(String, Fold)]) -> Vec<(&'static str, String, [f64; 8])> {
    let bins = dyad_windows::phase_bins(set);
    let mut out = Vec::new();
    for (name, fold) in folds {
        let split = dyad_windows::fold_split(set, *fold);
        out.push((
            "mirrored_copy",
            name.clone(),
            dyad_windows::mirrored_copy_rmse(set, &split.test),
        ));
        let phase = dyad_windows::PhaseMean::fit(set, &bins, &split.train);
        out.push(("phase_mean", name.clone(), phase.rmse(set, &bins, &split.test)));
    }
    out
}
