-- MLflow's run search in SQL (issue 19.12): the PostgreSQL twin of migrations/sqlite/0004_search.sql.
-- The search orders `created_at` by byte order (COLLATE "C", store/src/search.rs), so the index
-- does too, or the planner could not use it.
CREATE INDEX runs_by_created ON runs ((created_at COLLATE "C"), id, experiment_id, state);

CREATE TABLE run_latest (
    run_id BIGINT NOT NULL REFERENCES runs(id),
    name   TEXT NOT NULL,
    value  DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (run_id, name)
);
CREATE INDEX run_latest_by_value ON run_latest (name, value, run_id);

CREATE TABLE run_latest_made (
    run_id      BIGINT PRIMARY KEY REFERENCES runs(id),
    state       TEXT NOT NULL,
    resumes     BIGINT NOT NULL,
    finished_at TEXT NOT NULL
);
