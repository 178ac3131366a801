-- MLflow's run search in SQL (issue 19.12).
--
-- The default order (newest first, then the highest id): a covering index, so a page of an
-- experiment's runs walks the index from the newest run and stops after the page, reading the
-- experiment and state from the index, instead of reading and sorting every run on each request.
CREATE INDEX runs_by_created ON runs (created_at, id, experiment_id, state);

-- The latest value of each metric of a finished run as MLflow names it (the run's view in the
-- API: its `key/label=value` names and the table's summary values), so a clause or an order on
-- a metric is an indexed join. Written by the API from the run's view, which a finished run
-- never changes.
CREATE TABLE run_latest (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    name   TEXT NOT NULL,
    value  REAL NOT NULL,
    PRIMARY KEY (run_id, name)
);
CREATE INDEX run_latest_by_value ON run_latest (name, value, run_id);

-- The runs whose latest values are not made from their current row: every new run, and every
-- run whose state, resumes or end changes (its values are dropped then). A search on a metric
-- reads these few runs' views instead, and the API takes a finished one off once it has written
-- its values.
CREATE TABLE run_latest_pending (
    run_id INTEGER PRIMARY KEY REFERENCES runs(id)
);
INSERT INTO run_latest_pending (run_id) SELECT id FROM runs;

CREATE TRIGGER runs_latest_pending_new AFTER INSERT ON runs
BEGIN
    INSERT OR IGNORE INTO run_latest_pending (run_id) VALUES (NEW.id);
END;

CREATE TRIGGER runs_latest_pending_changed AFTER UPDATE OF state, resumes, finished_at ON runs
BEGIN
    DELETE FROM run_latest WHERE run_id = NEW.id;
    INSERT OR IGNORE INTO run_latest_pending (run_id) VALUES (NEW.id);
END;
