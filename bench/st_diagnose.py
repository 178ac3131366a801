"""Where the all-dyads Synthetic Therapist's position error comes from, for one `dyad run`.

Reads the run's `windows` and `lstm_all` artifacts (found through the run's jobs in the
database), rebuilds the eight LSTMs in PyTorch from `model.safetensors` + `model.json`, and
predicts the all-dyads test windows (and the training windows, every 10th). The PyTorch
predictions must reproduce the lstm job's per-joint test rMSE (`evaluation.json`) to 1e-4
relative, or the script stops: the decomposition is of the model the run scored.

Position residuals on rows 10-49 (rows with 10+ samples of history) split into nested means,
whose squares add up to the total mean square:
  dyad       the dyad's constant bias over the split,
  segment    a synced segment's mean (seconds) minus its dyad's,
  window     a window's mean over its 40 rows (<= 120 ms) minus its segment's,
  within     what is left inside the window (the trajectory's shape).
A model that knew which dyad it was looking at would have no dyad bias on its own training
windows. On a simulated data set (the run has a `simulate` job with truth.json), the test
dyad biases are regressed on the simulated therapist's per-dyad joint offsets c_j.

Then: how well can the dyad be named from the same 150-ms input at all? A free multilayer
perceptron (400 inputs, three hidden layers of 512, seeded) is trained to classify the dyad on
the training windows and scored on the test windows.

With --longer-inputs, the same classifier also sees longer stretches of patient kinematics
(subsampled to 50 time points), on the windows that have that much history in their segment.

usage: st_diagnose.py --db DB --artifacts DIR [--run N] [--classifier-epochs E] [--threads T]
                      [--longer-inputs SAMPLES ...]
"""

import argparse
import json
import math
import sqlite3
import sys
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "python"))
from lstm_weights import eight_lstms, read_safetensors  # noqa: E402
import st_windows  # noqa: E402

HISTORY_ROWS = 10


def artifacts_of(db, run):
    con = sqlite3.connect(db)
    if run is None:
        row = con.execute("select max(run_id) from jobs where name = 'lstm_all'").fetchone()
        if row[0] is None:
            sys.exit(f"{db}: no run has an lstm_all job; run an experiment with a [lstm] section first")
        run = row[0]
    keys = dict(con.execute("select name, cache_key from jobs where run_id = ?", (run,)).fetchall())
    for need in ("windows", "lstm_all"):
        if need not in keys:
            sys.exit(f"{db}: run {run} has no '{need}' job (jobs: {sorted(keys)}); pick a run with --run")
    return run, keys


class Model:
    """The lstm job's eight LSTM(8, 50) + Linear(50, 1), normalisation outside, raw units."""

    def __init__(self, model_dir):
        w = read_safetensors(f"{model_dir}/model.safetensors")
        norm = json.load(open(f"{model_dir}/model.json"))["normalisation"]
        self.norm = {k: torch.tensor(v, dtype=torch.float32) for k, v in norm.items()}
        self.groups = eight_lstms(w)

    def predict(self, x):
        n = self.norm
        out = []
        with torch.no_grad():
            for b in range(0, len(x), 4096):
                xn = (torch.from_numpy(x[b : b + 4096]) - n["input_mean"]) / n["input_std"]
                y = torch.cat([h(l(xn)[0]) for l, h in self.groups], dim=2)
                out.append((y * n["target_std"] + n["target_mean"]).numpy())
        return np.concatenate(out).astype(np.float64)


class Windows:
    def __init__(self, d):
        self.meta, self.series = st_windows.load(d)
        p = self.meta["params"]
        self.length, self.offset = p["window"], p["target_offset"]
        self.ends = np.array(self.meta["window_end_row"])
        self.dyad = np.array(self.meta["window_dyad"])
        self.segment_start = np.array([s["first_row"] for s in self.meta["segments"]])
        self.segment = np.searchsorted(self.segment_start, self.ends, side="right") - 1
        train, _, test = st_windows.all_dyads_split(self.meta)
        self.splits = {"train": np.array(train), "test": np.array(test)}

    def split(self, name):
        return self.splits[name]

    def inputs(self, idx, samples=None, every=1):
        """The patient inputs of windows `idx`; `samples` > window reaches further back into the
        window's segment (every `every`-th sample), for windows in `with_history(samples)`."""
        n = samples or self.length
        rows = self.ends[idx, None] - (n - 1) + np.arange(0, n, every)[None, :]
        return self.series[rows, :8]

    def with_history(self, samples):
        return self.ends - (samples - 1) >= self.segment_start[self.segment]

    def targets(self, idx):
        rows = self.ends[idx, None] + self.offset + np.arange(self.length)[None, :]
        return self.series[rows, 8:].astype(np.float64)


def nested_means(r, groups):
    """Per nesting level the RMS (deg) of the level's mean minus its parent's, per joint."""
    parts, parent = {}, np.zeros_like(r)
    for name, labels in groups:
        level = np.zeros_like(r)
        for g in np.unique(labels):
            k = labels == g
            level[k] = r[k].mean(axis=(0, 1), keepdims=True)
        parts[name] = np.sqrt(((level - parent) ** 2).mean(axis=(0, 1)))
        parent = level
    parts["within"] = np.sqrt(((r - parent) ** 2).mean(axis=(0, 1)))
    parts["total"] = np.sqrt((r**2).mean(axis=(0, 1)))
    return parts


def decomposition(w, idx, predicted):
    resid = np.degrees(predicted - w.targets(idx))[:, HISTORY_ROWS:, :4]
    window_id = np.arange(len(idx))
    groups = [("dyad", w.dyad[idx]), ("segment", w.segment[idx]), ("window", window_id)]
    return nested_means(resid, groups), resid


def check_against_run(w, idx, predicted, evaluation):
    want = np.array(evaluation["rmse_raw"], dtype=np.float64)
    got = np.sqrt(((predicted - w.targets(idx)) ** 2).mean(axis=(0, 1)))
    worst = np.max(np.abs(got / want - 1.0))
    if worst > 1e-4:
        sys.exit(f"PyTorch rebuild disagrees with evaluation.json rmse_raw by {worst:.2e} relative: "
                 f"got {got}, want {want}; the layout of model.safetensors may have changed")
    return worst


def offsets_against_bias(truth_path, parts_bias):
    """Per (dyad, therapist joint): the model's dyad bias against the therapist's own offset c_j
    (truth.json), centred on the cohort mean. Slope -1 would mean no offset learned at all, 0
    every offset learned."""
    truth = json.load(open(truth_path))
    offsets = {d["dyad"]: [math.degrees(j["offset_rad"]) for j in d["policy"]["joints"]] for d in truth["dyads"]}
    dyads = sorted(parts_bias)
    c = np.array([offsets[d] for d in dyads])
    b = np.array([parts_bias[d] for d in dyads])
    x, y = (c - c.mean(0)).ravel(), b.ravel()
    return (x * y).sum() / (x * x).sum(), np.corrcoef(x, y)[0, 1], c.std(0).mean()


def classifier_accuracy(w, epochs, train, test, samples=None, seed=7):
    """Best test accuracy over the epochs of a seeded MLP naming the dyad from `samples` input
    samples (default the window), 50 of them evenly spaced."""
    torch.manual_seed(seed)
    classes = np.unique(w.dyad)
    every = max(1, (samples or w.length) // w.length)
    xtr = w.inputs(train, samples, every).reshape(len(train), -1)
    mean, std = xtr.mean(0), xtr.std(0) + 1e-6
    xtr = torch.tensor((xtr - mean) / std)
    xte = torch.tensor((w.inputs(test, samples, every).reshape(len(test), -1) - mean) / std)
    ytr = torch.tensor(np.searchsorted(classes, w.dyad[train]))
    yte = torch.tensor(np.searchsorted(classes, w.dyad[test]))
    width = xtr.shape[1]
    net = nn.Sequential(nn.Linear(width, 512), nn.ReLU(), nn.Linear(512, 512), nn.ReLU(),
                        nn.Linear(512, 512), nn.ReLU(), nn.Linear(512, len(classes)))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    best = (0.0, 0.0, None)
    for epoch in range(epochs):
        perm = torch.randperm(len(train))
        for b in range(0, len(train), 256):
            i = perm[b : b + 256]
            loss = nn.functional.cross_entropy(net(xtr[i]), ytr[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            right = (net(xte).argmax(1) == yte).numpy()
            acc_te = right.mean().item()
            acc_tr = (net(xtr[:20000]).argmax(1) == ytr[:20000]).float().mean().item()
        print(f"  classifier epoch {epoch + 1}: train accuracy {acc_tr:.3f}, test accuracy {acc_te:.3f}",
              file=sys.stderr, flush=True)
        if acc_te > best[0]:
            best = (acc_te, acc_tr, right)
    return best, len(classes)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--artifacts", required=True)
    ap.add_argument("--run", type=int)
    ap.add_argument("--classifier-epochs", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--longer-inputs", type=int, nargs="*", default=[],
                    help="also name the dyad from this many input samples (e.g. 200 400)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    run, keys = artifacts_of(a.db, a.run)
    obj = lambda name: f"{a.artifacts}/objects/{keys[name]}"
    w, model = Windows(obj("windows")), Model(obj("lstm_all"))
    evaluation = json.load(open(f"{obj('lstm_all')}/evaluation.json"))
    test = w.split("test")
    predicted_test = model.predict(w.inputs(test))
    worst = check_against_run(w, test, predicted_test, evaluation)
    dyads = len(np.unique(w.dyad))
    print(f"run {run}: {dyads} dyads, {len(test)} test windows, window {w.length}, "
          f"shift {w.meta['params']['shift']}; PyTorch rebuild matches the run's rMSE to {worst:.1e}\n")
    print(f"position residual of the all-dyads model, rows {HISTORY_ROWS}-{w.length - 1}, "
          "RMS of each nested part (deg, mean of the 4 joints; per joint the squares add up to the total):\n")
    print("| split | total | dyad bias | segment | window offset | within window |")
    print("|---|---|---|---|---|---|")
    train_sample = w.split("train")[::10]
    for name, idx, predicted in [("test", test, predicted_test),
                                 ("train (every 10th)", train_sample, model.predict(w.inputs(train_sample)))]:
        parts, resid = decomposition(w, idx, predicted)
        if name == "test":
            test_resid = resid
            test_bias = {int(d): resid[w.dyad[idx] == d].mean(axis=(0, 1)) for d in np.unique(w.dyad[idx])}
        cells = [f"{parts[k].mean():.2f}" for k in ["total", "dyad", "segment", "window", "within"]]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if "simulate" in keys and dyads > 2:
        slope, corr, spread = offsets_against_bias(f"{obj('simulate')}/truth.json", test_bias)
        print(f"\ntest dyad bias against the simulated therapist's per-dyad joint offset c_j (truth.json, "
              f"sd {spread:.2f} deg across dyads): slope {slope:.2f}, correlation {corr:.2f} "
              f"(slope -1: no offset learned, 0: all learned)")
    if a.classifier_epochs > 0 and dyads > 1:
        (acc, acc_tr, right), n = classifier_accuracy(w, a.classifier_epochs, w.split("train")[::2], test)
        window_ms = w.length / w.meta["rate_hz"] * 1000
        print(f"\ndyad named from one {window_ms:.0f}-ms input window by a free MLP (best of {a.classifier_epochs} epochs): "
              f"test accuracy {acc:.3f} (train {acc_tr:.3f}; chance {1 / n:.3f})\n")
        print("| test windows whose dyad the MLP | share | LSTM position rMSE, rows 10+ (deg) |")
        print("|---|---|---|")
        for label, k in [("names", right), ("misnames", ~right)]:
            rmse = np.sqrt((test_resid[k] ** 2).mean(axis=(0, 1))).mean()
            print(f"| {label} | {k.mean():.3f} | {rmse:.2f} |")
        if a.longer_inputs:
            # Same windows for every length: those with the longest history inside their segment.
            longest = max(a.longer_inputs)
            ok = w.with_history(longest)
            train = np.intersect1d(w.split("train"), np.where(ok)[0])[::2]
            test_ok = np.intersect1d(test, np.where(ok)[0])
            print(f"\nthe same MLP on longer inputs (windows with {longest} samples of history in their segment: "
                  f"{len(train)} training, {len(test_ok)} test):\n")
            print("| input | test accuracy |")
            print("|---|---|")
            for samples in [w.length] + sorted(a.longer_inputs):
                (acc, _, _), _ = classifier_accuracy(w, a.classifier_epochs, train, test_ok, samples)
                print(f"| {samples} samples ({samples / w.meta['rate_hz'] * 1000:.0f} ms) | {acc:.3f} |")


if __name__ == "__main__":
    main()
