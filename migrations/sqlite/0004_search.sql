-- MLflow's run search in SQL (issue 19.12).
--
-- The default order (newest first, then the highest id): a covering index, so a page of an
-- experiment's runs walks the index from the newest run and stops after the page, reading the
-- experiment and state from the index, instead of reading and sorting every run on each request.
CREATE INDEX runs_by_created ON runs (created_at, id, experiment_id, state);

-- The latest value of each metric of a finished run as MLflow names it (the run's view in the
-- API: its `key/label=value` names and the table's summary values), so a clause or an order on
-- a metric is an indexed join. Written by the API from the run's view, which a finished run
-- never changes; `run_latest_made` records the run's row it was made from, and the values count
-- only while the run's row still matches it (a resumed run's do not).
CREATE TABLE run_latest (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    name   TEXT NOT NULL,
    value  REAL NOT NULL,
    PRIMARY KEY (run_id, name)
);
CREATE INDEX run_latest_by_value ON run_latest (name, value, run_id);

CREATE TABLE run_latest_made (
    run_id      INTEGER PRIMARY KEY REFERENCES runs(id),
    state       TEXT NOT NULL,
    resumes     INTEGER NOT NULL,
    finished_at TEXT NOT NULL
);
