#!/usr/bin/env python3
"""Fits the simulator's normative hip/knee curves to the real treadmill fixtures.

Reads ../shared/data/real-gait/*.csv (+ .events.csv), cuts every right- and left-leg stride
heel strike to heel strike, resamples each to 200 points, averages them, and fits a Fourier
series with NH harmonics (knee: right legs only, see below). Prints the coefficients as Rust constants for
pipeline/sim/src/normative.rs. Run: .venv/bin/python scripts/fit_normative.py
"""
import pathlib
import sys

import numpy as np

NH = 6
root = pathlib.Path(__file__).resolve().parent.parent
data = root.parent / "shared" / "data" / "real-gait"
trials = ["fukuchi_WBDS42walkT03", "fukuchi_WBDS19walkT01"]

strides = {"hip": [], "knee": []}
for trial in trials:
    table = np.genfromtxt(data / f"{trial}.csv", delimiter=",", names=True)
    events = np.genfromtxt(data / f"{trial}.events.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    t = table["time"]
    for side in ("left", "right"):
        hs = sorted(float(e[1]) for e in events if e[0] == side)
        for a, b in zip(hs[:-1], hs[1:]):
            grid = np.linspace(a, b, 200, endpoint=False)
            for joint in ("hip", "knee"):
                # WBDS42's left knee reads ~13 deg less swing flexion than its right because of
                # lateral-marker artefacts (PROVENANCE.md, Limitations): knees use right legs only.
                if joint == "knee" and side == "left":
                    continue
                strides[joint].append(np.interp(grid, t, table[f"{side}_{joint}"]))

phase = np.arange(200) / 200.0
out = []
for joint in ("hip", "knee"):
    mean = np.mean(strides[joint], axis=0)
    cols = [np.ones_like(phase)]
    for k in range(1, NH + 1):
        cols += [np.cos(2 * np.pi * k * phase), np.sin(2 * np.pi * k * phase)]
    basis = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(basis, mean, rcond=None)
    fit = basis @ coef
    rms_deg = np.degrees(np.sqrt(np.mean((fit - mean) ** 2)))
    print(f"// {joint}: {len(strides[joint])} strides, fit rMSE {rms_deg:.3f} deg", file=sys.stderr)
    a = [coef[0]] + [coef[1 + 2 * (k - 1)] for k in range(1, NH + 1)]
    b = [0.0] + [coef[2 + 2 * (k - 1)] for k in range(1, NH + 1)]
    out.append((joint, a, b, len(strides[joint]), rms_deg))

for joint, a, b, n, rms in out:
    name = joint.upper()
    print(f"/// {joint}: mean of {n} strides, Fourier fit rMSE {rms:.3f} deg.")
    print(f"pub const {name}_COS: [f64; {NH + 1}] = [{', '.join(f'{x:.6}' for x in a)}];")
    print(f"pub const {name}_SIN: [f64; {NH + 1}] = [{', '.join(f'{x:.6}' for x in b)}];")
