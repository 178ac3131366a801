"""Adds a registered model to a store seeded by api_seed.py, for the dashboard's models page
under load: model `st` with VERSIONS versions (each from run k, its own bundle artifact, golden
check passed) and a deployments log of that many alias moves, `robot` on the last version.

usage: api_seed_models.py DB [VERSIONS]
"""
import sqlite3
import sys

db, versions = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 20
con = sqlite3.connect(db)
cur = con.cursor()
cur.execute("INSERT INTO models (name) VALUES ('st')")
model = cur.lastrowid
last = None
for v in range(1, versions + 1):
    digest = f"{v:064x}"
    cur.execute(
        "INSERT INTO artifacts (hash, path, bytes, kind) VALUES (?, ?, 1000, 'package')",
        (digest, f"/nonexistent/{digest}"),
    )
    cur.execute(
        "INSERT INTO model_versions (model_id, version, run_id, artifact_hash, registered_by, "
        "golden_passed, golden_max_abs_diff, golden_message) VALUES (?, ?, ?, ?, 'bench', 1, 1e-7, 'ok')",
        (model, v, v, digest),
    )
    last = cur.lastrowid
    cur.execute(
        "INSERT INTO deployments (model_id, alias, from_version, to_version, actor) VALUES (?, 'robot', ?, ?, 'bench')",
        (model, v - 1 if v > 1 else None, v),
    )
cur.execute("INSERT INTO model_aliases (model_id, alias, version_id) VALUES (?, 'robot', ?)", (model, last))
con.commit()
print(f"seeded model st with {versions} versions and {versions} deployments into {db}")
