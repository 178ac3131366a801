-- The HTTP API: cancelling runs, and the model registry (versions of a run's robot bundle,
-- aliases such as `robot`, and the append-only log of every alias change).

-- Set by a cancel request while the run executes; its runner stops the jobs and marks the run
-- cancelled. A run whose runner died with this set is cancelled, not resumed.
ALTER TABLE runs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0;

CREATE TABLE models (
    id         INTEGER PRIMARY KEY,
    name       TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE model_versions (
    id            INTEGER PRIMARY KEY,
    model_id      INTEGER NOT NULL REFERENCES models(id),
    version       INTEGER NOT NULL,
    run_id        INTEGER NOT NULL REFERENCES runs(id),
    artifact_hash TEXT NOT NULL REFERENCES artifacts(hash),
    registered_by TEXT NOT NULL,
    created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    -- The latest golden-vector check of the bundle (at registration, again at each promotion).
    golden_passed       INTEGER NOT NULL,
    golden_max_abs_diff REAL,
    golden_message      TEXT NOT NULL,
    golden_checked_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    UNIQUE (model_id, version)
);

CREATE TABLE model_aliases (
    model_id   INTEGER NOT NULL REFERENCES models(id),
    alias      TEXT NOT NULL,
    version_id INTEGER NOT NULL REFERENCES model_versions(id),
    PRIMARY KEY (model_id, alias)
);

CREATE TABLE deployments (
    id           INTEGER PRIMARY KEY,
    model_id     INTEGER NOT NULL REFERENCES models(id),
    alias        TEXT NOT NULL,
    from_version INTEGER,
    to_version   INTEGER NOT NULL,
    actor        TEXT NOT NULL,
    at           TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- Filters of the API's metric listing.
CREATE INDEX metrics_run_key ON metrics (run_id, key);
