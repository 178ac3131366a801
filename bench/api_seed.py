"""Fills a dyad database (already migrated, e.g. by `dyad serve`) with RUNS finished runs of
1,000 metric rows each, shaped like real Synthetic Therapist runs: per-epoch losses of nine
LSTM folds, the evaluate job's st_rmse per fold/joint/quantity, the simulator's noise floor.

usage: api_seed.py DB [RUNS]
"""
import json
import random
import sqlite3
import sys


def labels_json(d):
    """Canonical labels as the runner writes them: sorted keys, no spaces."""
    return json.dumps(d, sort_keys=True, separators=(",", ":"))


db, runs = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1000
FOLDS = ["all"] + [f"PT{i}" for i in range(1, 9)]
EPOCHS = 34  # 9 folds x 3 keys x 34 epochs + 72 st_rmse + 8 noise_floor + 2 = 1,000 rows

con = sqlite3.connect(db)
con.execute("PRAGMA journal_mode=WAL")
rng = random.Random(7)
cur = con.cursor()
cur.execute(
    "INSERT INTO experiments (name, content_hash, content) VALUES ('bench', ?, 'name = \"bench\"')",
    (f"bench-{rng.random()}",),
)
experiment = cur.lastrowid
rows = 0
for r in range(runs):
    cur.execute(
        "INSERT INTO runs (experiment_id, state, git_commit, host, provenance, finished_at) "
        "VALUES (?, 'succeeded', 'bench', 'bench', '{}', strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))",
        (experiment,),
    )
    run = cur.lastrowid

    def job(name, stage):
        cur.execute(
            "INSERT INTO jobs (run_id, name, stage, cache_key, state, attempts, seconds) "
            "VALUES (?, ?, ?, ?, 'succeeded', 1, 1.0)",
            (run, name, stage, f"{run:08d}{name:>56}"),
        )
        return cur.lastrowid

    metrics = []
    sim = job("simulate", "simulate")
    for j in range(1, 5):
        metrics.append((sim, "noise_floor", 0.02, None, labels_json({"joint": str(j), "unit": "rad"})))
        metrics.append((sim, "noise_floor", 0.08, None, labels_json({"joint": str(j), "unit": "rad/s"})))
    windows = job("windows", "windows")
    metrics.append((windows, "segments", 24.0, None, "{}"))
    metrics.append((windows, "windows", 9000.0, None, "{}"))
    for fold in FOLDS:
        lstm = job(f"lstm_{fold}", "lstm")
        for e in range(EPOCHS):
            for key, v in [("st_train_loss", 1 / (e + 1)), ("st_validation_loss", 1.2 / (e + 1)), ("st_learning_rate", 3e-3)]:
                metrics.append((lstm, key, v, e, labels_json({"fold": fold})))
    evaluate = job("evaluate", "evaluate")
    base = 3.0 + rng.random()
    for fold in FOLDS:
        for j in range(1, 5):
            for q, unit, scale in [("position", "deg", 1.0), ("velocity", "deg/s", 10.0)]:
                labels = labels_json({"fold": fold, "joint": str(j), "quantity": q, "unit": unit})
                metrics.append((evaluate, "st_rmse", scale * (base + rng.random()), None, labels))
    # Each value with the time it was recorded, as the runner records them (migration 0005).
    cur.executemany(
        "INSERT INTO metrics (run_id, job_id, key, value, step, labels, recorded_at) "
        "VALUES (?, ?, ?, ?, ?, ?, strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))",
        [(run, *m) for m in metrics],
    )
    rows += len(metrics)
con.commit()
print(f"seeded {runs} runs, {rows} metric rows into {db}")
