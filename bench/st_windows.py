"""A `windows` artifact read from Python (`windows.json` + `series.f32`, 16 little-endian f32 per
row: the 8 inputs then the 8 targets) and the all-dyads split of pipeline/windows/src/folds.rs,
for the bench scripts."""
import json

import numpy as np


def load(windows_dir):
    meta = json.load(open(f"{windows_dir}/windows.json"))
    series = np.fromfile(f"{windows_dir}/series.f32", dtype="<f4").reshape(-1, 16)
    return meta, series


def all_dyads_split(meta):
    """Window indices (train, validation, test): each dyad's windows in order, 70 / 20 / 10."""
    dyads = meta["window_dyad"]
    count = {}
    for d in dyads:
        count[d] = count.get(d, 0) + 1
    seen, splits = {}, ([], [], [])
    for i, d in enumerate(dyads):
        frac = seen.get(d, 0) / count[d]
        seen[d] = seen.get(d, 0) + 1
        splits[0 if frac < 0.7 else 1 if frac < 0.9 else 2].append(i)
    return splits
