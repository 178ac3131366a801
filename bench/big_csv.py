#!/usr/bin/env python3
"""Makes one large CORC CSV (>= SIZE_GB) from a simulated log by repeating its rows with the
time shifted, for the bounded-memory ingest benchmark. Usage: big_csv.py SOURCE.csv OUT_DIR SIZE_GB
"""
import pathlib
import sys


def main():
    src, out_dir, size_gb = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), float(sys.argv[3])
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = src.read_text().splitlines()
    header, rows = lines[0], [r.split(",", 1) for r in lines[1:]]
    span = float(rows[-1][0]) + 0.003
    out = out_dir / "Patient1_X2_SRA_A_01-01-2024_10-00-00.csv"
    written, k = 0, 0
    with open(out, "w") as f:
        f.write(header + "\n")
        while written < size_gb * 1e9:
            shift = k * span
            chunk = "".join(f"{float(t) + shift:.6f},{rest}\n" for t, rest in rows)
            f.write(chunk)
            written += len(chunk)
            k += 1
    print(f"{out}: {written / 1e9:.2f} GB")


if __name__ == "__main__":
    main()
