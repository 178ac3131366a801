#!/usr/bin/env python3
"""Checks `dyad sync` output against the simulator's truth.json, reading only files:
recovered clock offset within one sample (3 ms) of the truth for every session, drift,
episodes matching the greenButton truth, a uniform grid, mirrored pairs side by side, and
therapist values equal to the raw therapist log interpolated at the reported clock map.

Usage: check_sync.py SIM_DIR SYNCED_DIR
"""
import json
import pathlib
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]
MIRROR = [2, 3, 0, 1]


def main():
    sim, synced = map(pathlib.Path, sys.argv[1:3])
    truth = json.loads((sim / "truth.json").read_text())
    report = json.loads((synced / "sync_report.json").read_text())
    by_key = {(s["dyad"], s["session"]): s for s in report["sessions"]}
    failures = []
    worst = 0.0
    drifting = dropped = 0
    for d in truth["dyads"]:
        for s in d["sessions"]:
            key = (d["dyad"], s["session"])
            r = by_key.get(key)
            if r is None:
                failures.append(f"dyad {key[0]} session {key[1]} missing from the sync report")
                continue
            c = s["clock"]
            err = abs(r["offset_s"] - c["offset_s"])
            worst = max(worst, err)
            if err > 0.003:
                failures.append(f"dyad {key[0]} session {key[1]}: offset {r['offset_s']:.5f} s vs truth {c['offset_s']:.5f} s")
            if abs(r["drift_ppm"] - c["drift_ppm"]) > 5:
                failures.append(f"dyad {key[0]}: drift {r['drift_ppm']:.1f} ppm vs truth {c['drift_ppm']:.1f}")
            drifting += abs(c["drift_ppm"]) > 50
            dropped += s["rows"]["patient_dropped"] > 0 and s["rows"]["therapist_dropped"] > 0
            eps = s["episodes"]
            if len(r["episodes"]) != len(eps):
                failures.append(f"dyad {key[0]}: {len(r['episodes'])} episodes, truth has {len(eps)}")
            else:
                for got, want in zip(r["episodes"], eps):
                    on, off = want["green_button_patient_s"][-1]
                    if abs(got["start_s"] - on) > 0.004 or abs(got["end_s"] - off) > 0.004:
                        failures.append(f"dyad {key[0]} episode {got['episode']}: {got['start_s']:.3f}-{got['end_s']:.3f} vs truth {on:.3f}-{off:.3f}")
            path = synced / r["output"]
            meta = {k.decode(): v.decode() for k, v in (pq.ParquetFile(path).metadata.metadata or {}).items()}
            if "units" not in meta:
                failures.append(f"{path.name}: no units metadata")
            df = pd.read_parquet(path)
            cols = list(df.columns)
            for j, name in enumerate(JOINTS):
                pc, tc = f"patient_{name}_rad", f"therapist_{JOINTS[MIRROR[j]]}_rad"
                if cols.index(tc) != cols.index(pc) + 1:
                    failures.append(f"{path.name}: {tc} does not sit beside {pc}")
            t = df["time_s"].to_numpy()
            steps = np.diff(t)
            same_episode = np.diff(df["episode"].to_numpy()) == 0
            grid = steps[same_episode]
            if np.max(np.abs(grid - np.round(grid * 333) / 333)) > 1e-6:
                failures.append(f"{path.name}: grid is not uniform at 333 Hz")
            # Resampling: the therapist value equals the raw CSV interpolated independently at the
            # reported clock map (the alignment itself is checked against the truth above).
            raw = pd.read_csv(sim / s["files"]["therapist_csv"], skipinitialspace=True).drop_duplicates("time")
            tb = r["offset_s"] + (1 + r["drift_ppm"] * 1e-6) * t
            expect = np.interp(tb, raw["time"], raw["JointPositions_3"])
            diff = np.abs(df["therapist_right_hip_rad"].to_numpy() - expect)
            if np.percentile(diff, 99) > 0.0005:
                failures.append(f"{path.name}: therapist right hip off the raw log at the reported clock map by {np.percentile(diff, 99):.4f} rad (99th pct)")
            if r["rows_kept"] != len(df) or r["rows_kept"] == 0:
                failures.append(f"{path.name}: report says {r['rows_kept']} rows, file has {len(df)}")
    print(json.dumps({"worst_offset_error_ms": worst * 1e3, "sessions_with_drift_over_50ppm": int(drifting), "sessions_with_dropped_rows": int(dropped)}))
    if drifting == 0 or dropped == 0:
        failures.append("the data set must include sessions with drift and with dropped rows")
    if failures:
        print(f"{len(failures)} sync checks failed:")
        for f in failures[:30]:
            print(" -", f)
        sys.exit(1)
    print("sync checks passed")


if __name__ == "__main__":
    main()
