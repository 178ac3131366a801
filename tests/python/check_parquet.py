#!/usr/bin/env python3
"""Opens every stream of a `dyad ingest` output with pyarrow and pandas and checks it against
its source CSV (read independently with pandas): columns, dtypes, units metadata, sorted unique
time, and values equal to the source rows after dropping repeated times.

Usage: check_parquet.py DATA_DIR
"""
import json
import pathlib
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

CORC = {
    "time_s": "time",
    **{f"position_{j}_rad": f"JointPositions_{i}" for i, j in enumerate(["left_hip", "left_knee", "right_hip", "right_knee"], 1)},
    **{f"velocity_{j}_rad_s": f"JointVelocities_{i}" for i, j in enumerate(["left_hip", "left_knee", "right_hip", "right_knee"], 1)},
    "green_button": "greenButton",
    "partner_time_s": "TimeInteractionSubscription",
    "foot_state_left": "AnklePositionActual_1",
    "stiffness_left_hip_nm_per_rad": "DyadicJointStiffness_1",
}


def main():
    out = pathlib.Path(sys.argv[1])
    manifest = json.loads((out / "manifest.json").read_text())
    failures = []
    for s in manifest["streams"]:
        path = out / s["output"]
        table = pq.read_table(path)
        # File-level key-value metadata (pyarrow's schema.metadata shows only ARROW:schema's).
        meta = {k.decode(): v.decode() for k, v in (pq.ParquetFile(path).metadata.metadata or {}).items()}
        units = json.loads(meta.get("units", "{}"))
        if units.get("position_left_hip_rad") != "rad" or meta.get("role") != s["role"]:
            failures.append(f"{path.name}: metadata {sorted(meta)} lacks units/role")
        types = {f.name: str(f.type) for f in table.schema}
        for name in ("time_s", "position_left_hip_rad", "velocity_right_knee_rad_s"):
            if types.get(name) != "double":
                failures.append(f"{path.name}: {name} is {types.get(name)}, expected double")
        for name in ("green_button", "foot_state_left", "foot_state_right"):
            if types.get(name) != "uint8":
                failures.append(f"{path.name}: {name} is {types.get(name)}, expected uint8")
        df = pd.read_parquet(path)
        t = df["time_s"].to_numpy()
        if not np.all(np.diff(t) > 0):
            failures.append(f"{path.name}: time not strictly increasing")
        if len(df) != s["rows_kept"]:
            failures.append(f"{path.name}: {len(df)} rows, manifest says {s['rows_kept']}")
        if s["format"] == "csv":
            src = pd.read_csv(s["source"], skipinitialspace=True)
            src = src[~src["time"].duplicated()].reset_index(drop=True)
            for ours, theirs in CORC.items():
                if theirs in src and not np.array_equal(df[ours].to_numpy(dtype=float), src[theirs].to_numpy(dtype=float)):
                    failures.append(f"{path.name}: {ours} differs from the source column {theirs}")
    if failures:
        print(f"{len(failures)} Parquet checks failed:")
        for f in failures[:30]:
            print(" -", f)
        sys.exit(1)
    print(f"Parquet checks passed: {len(manifest['streams'])} streams")


if __name__ == "__main__":
    main()
