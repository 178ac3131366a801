#!/usr/bin/env python3
"""Benchmark: `dyad ingest` against pandas read_csv + to_parquet (pyarrow) on the same CORC
CSVs, in one script, on the same machine. Prints wall time and peak RSS of both and the ratio.

Usage: bench/ingest_vs_pandas.py RAW_DIR DYAD_BINARY WORK_DIR
"""
import pathlib
import resource
import shutil
import subprocess
import sys
import time


def main():
    raw, dyad, work = pathlib.Path(sys.argv[1]), sys.argv[2], pathlib.Path(sys.argv[3])
    csvs = sorted(raw.glob("*.csv"))
    size = sum(f.stat().st_size for f in csvs)
    out = work / "dyad-out"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run([dyad, "ingest", str(raw), "--out", str(out), "--quiet"], check=True)
    dyad_s = time.perf_counter() - t0
    dyad_rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024

    import pandas as pd  # imported after the child ran, so its RSS is pandas' own

    pdir = work / "pandas-out"
    shutil.rmtree(pdir, ignore_errors=True)
    pdir.mkdir(parents=True)
    t0 = time.perf_counter()
    for f in csvs:
        df = pd.read_csv(f, skipinitialspace=True)
        df = df[~df["time"].duplicated()]
        df.to_parquet(pdir / (f.stem + ".parquet"), engine="pyarrow", compression="zstd")
        del df
    pandas_s = time.perf_counter() - t0
    pandas_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{len(csvs)} CSV files, {size / 1e9:.2f} GB")
    print(f"dyad ingest : {dyad_s:7.1f} s, peak RSS {dyad_rss:6.0f} MB")
    print(f"pandas      : {pandas_s:7.1f} s, peak RSS {pandas_rss:6.0f} MB")
    print(f"dyad is {pandas_s / dyad_s:.1f}x faster than pandas")


if __name__ == "__main__":
    main()
