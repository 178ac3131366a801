-- Experiments, runs, jobs, params, metrics, artifacts. Applied at start-up by dyad-store.
CREATE TABLE experiments (
    id           INTEGER PRIMARY KEY,
    name         TEXT NOT NULL,
    content_hash TEXT NOT NULL UNIQUE,
    content      TEXT NOT NULL,
    created_at   TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE TABLE runs (
    id            INTEGER PRIMARY KEY,
    experiment_id INTEGER NOT NULL REFERENCES experiments(id),
    state         TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at   TEXT,
    git_commit    TEXT NOT NULL,
    host          TEXT NOT NULL,
    provenance    TEXT NOT NULL,
    runner_pid    INTEGER,
    resumes       INTEGER NOT NULL DEFAULT 0
);

CREATE TABLE jobs (
    id          INTEGER PRIMARY KEY,
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    name        TEXT NOT NULL,
    stage       TEXT NOT NULL,
    cache_key   TEXT NOT NULL,
    state       TEXT NOT NULL CHECK (state IN ('pending', 'running', 'succeeded', 'cached', 'failed', 'skipped')),
    attempts    INTEGER NOT NULL DEFAULT 0,
    started_at  TEXT,
    finished_at TEXT,
    seconds     REAL,
    stderr_tail TEXT,
    UNIQUE (run_id, name)
);

CREATE TABLE params (
    run_id   INTEGER NOT NULL REFERENCES runs(id),
    job_name TEXT NOT NULL,
    key      TEXT NOT NULL,
    value    TEXT NOT NULL,
    PRIMARY KEY (run_id, job_name, key)
);

CREATE TABLE metrics (
    id     INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs(id),
    job_id INTEGER NOT NULL REFERENCES jobs(id),
    key    TEXT NOT NULL,
    value  REAL NOT NULL,
    step   INTEGER,
    labels TEXT NOT NULL
);
-- A metric is recorded once per run, whatever the number of resumes.
CREATE UNIQUE INDEX metrics_identity ON metrics (run_id, job_id, key, IFNULL(step, -1), labels);

CREATE TABLE artifacts (
    hash  TEXT PRIMARY KEY,
    path  TEXT NOT NULL,
    bytes INTEGER NOT NULL,
    kind  TEXT NOT NULL
);
