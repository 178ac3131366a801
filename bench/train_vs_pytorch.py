"""Training throughput of dyad's LSTM training (Rust: the native engine, dyad-bptt, and the
libtorch engine, tch) against a PyTorch-in-Python loop of the same architecture and
hyper-parameters, the way the authors trained: a Dataset of windows,
a shuffled DataLoader with batch 256, eight nn.LSTM(8, 50) + nn.Linear(50, 1) models, Adam,
MSE on normalised targets, then a validation pass each epoch. Same windows (a `windows` artifact),
same split (the all-dyads 70/20 per dyad, chronological), same thread count, one process each,
run back to back in this script.

The PyTorch loop runs twice, each time in a fresh interpreter: with glibc's allocator as it
comes, and with the mmap and trim thresholds that `dyad job` and `train_bench` set
(`dyad_lstm::keep_freed_memory`; without them libtorch and PyTorch train at about half speed on
the CPUs measured, BENCHMARKS.md "Session 22"), so the ratios are against both.

usage: train_vs_pytorch.py WINDOWS_DIR RUST_TRAIN_BENCH EPOCHS THREADS...
"""

import json
import os
import subprocess
import sys
import time

import torch
from torch import nn

import st_windows


def load(windows_dir):
    meta, series = st_windows.load(windows_dir)
    return meta, torch.from_numpy(series.copy())


class Windows(torch.utils.data.Dataset):
    def __init__(self, meta, series, idx, scales):
        p = meta["params"]
        self.w, self.off = p["window"], p["target_offset"]
        self.ends = [meta["window_end_row"][i] for i in idx]
        self.series = series
        self.im, self.isd, self.om, self.osd = scales

    def __len__(self):
        return len(self.ends)

    def __getitem__(self, k):
        t = self.ends[k]
        x = self.series[t + 1 - self.w : t + 1, :8]
        y = self.series[t + self.off : t + self.off + self.w, 8:]
        return (x - self.im) / self.isd, (y - self.om) / self.osd


class Eight(nn.Module):
    def __init__(self):
        super().__init__()
        self.lstms = nn.ModuleList(nn.LSTM(8, 50, batch_first=True) for _ in range(8))
        self.heads = nn.ModuleList(nn.Linear(50, 1) for _ in range(8))

    def forward(self, x):
        return torch.cat([h(l(x)[0]) for l, h in zip(self.lstms, self.heads)], dim=-1)


def python_side(meta, series, epochs, threads):
    torch.set_num_threads(threads)
    torch.manual_seed(7)
    train, val, _ = st_windows.all_dyads_split(meta)
    p = meta["params"]
    w, off = p["window"], p["target_offset"]
    rows_x = torch.cat([series[t + 1 - w : t + 1, :8] for t in (meta["window_end_row"][i] for i in train)])
    rows_y = torch.cat([series[t + off : t + off + w, 8:] for t in (meta["window_end_row"][i] for i in train)])
    scales = (rows_x.mean(0), rows_x.std(0, unbiased=False), rows_y.mean(0), rows_y.std(0, unbiased=False))
    loader = torch.utils.data.DataLoader(Windows(meta, series, train, scales), batch_size=256, shuffle=True)
    val_loader = torch.utils.data.DataLoader(Windows(meta, series, val, scales), batch_size=1024)
    model = Eight()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    seconds, last_val = 0.0, None
    for _ in range(epochs):
        started = time.perf_counter()
        for x, y in loader:
            opt.zero_grad()
            loss = nn.functional.mse_loss(model(x), y)
            loss.backward()
            opt.step()
        with torch.no_grad():
            sq = sum(((model(x) - y) ** 2).sum().item() for x, y in val_loader)
        last_val = sq / (len(val) * w * 8)
        seconds += time.perf_counter() - started
    return {
        "implementation": "PyTorch DataLoader loop",
        "threads": threads,
        "epochs": epochs,
        "train_windows": len(train),
        "seconds": seconds,
        "windows_per_s": len(train) * epochs / seconds,
        "final_validation_loss": last_val,
    }


def pytorch_in_own_process(windows_dir, epochs, threads, threshold):
    """The PyTorch loop in a fresh interpreter: with glibc's allocator as it comes (threshold
    None), or with its mmap and trim thresholds at `threshold` bytes, as `dyad job` runs."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    if threshold is not None:
        env["MALLOC_MMAP_THRESHOLD_"] = env["MALLOC_TRIM_THRESHOLD_"] = str(threshold)
    out = subprocess.run([sys.executable, __file__, "--pytorch", windows_dir, str(epochs), str(threads)],
                         check=True, capture_output=True, text=True, env=env).stdout
    r = json.loads(out)
    r["implementation"] += " (glibc default)" if threshold is None else " (dyad's allocator)"
    return r


def main():
    if sys.argv[1] == "--pytorch":
        windows_dir, epochs, threads = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
        meta, series = load(windows_dir)
        print(json.dumps(python_side(meta, series, epochs, threads)))
        return
    windows_dir, rust, epochs = sys.argv[1], sys.argv[2], int(sys.argv[3])
    for threads in [int(t) for t in sys.argv[4:]]:
        ours = {
            engine: json.loads(subprocess.run([rust, windows_dir, str(epochs), str(threads), engine],
                                              check=True, capture_output=True, text=True).stdout)
            for engine in ("native", "libtorch")
        }
        # The threshold dyad's side ran with, from the one place that defines it.
        threshold = ours["native"]["allocator_threshold_bytes"]
        theirs = [pytorch_in_own_process(windows_dir, epochs, threads, t) for t in (None, threshold)]
        for r in (*ours.values(), *theirs):
            print(f"threads {threads}: {r['implementation']:>42}: {r['windows_per_s']:7.0f} windows/s "
                  f"({r['train_windows']} windows x {epochs} epochs in {r['seconds']:.1f} s, "
                  f"final validation MSE {r['final_validation_loss']:.4f})")
        for engine, r in ours.items():
            for t in theirs:
                mse = r["final_validation_loss"] / t["final_validation_loss"] - 1
                print(f"threads {threads}: dyad {engine} / {t['implementation']} throughput = "
                      f"{r['windows_per_s'] / t['windows_per_s']:.2f}x, final validation MSE {mse:+.1%}")


if __name__ == "__main__":
    main()
