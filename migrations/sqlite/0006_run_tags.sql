-- What a lab member says about a run (issue 26.10): tags and notes (MLflow's runs/set-tag;
-- `mlflow.note.content` is MLflow's note), and soft deletion (runs/delete, runs/restore): a
-- deleted run leaves the default listings and searches until it is restored. `revision` counts
-- these changes, so a finished run's view kept in memory is made again after one.
CREATE TABLE run_tags (
    run_id INTEGER NOT NULL REFERENCES runs(id),
    key    TEXT NOT NULL,
    value  TEXT NOT NULL,
    PRIMARY KEY (run_id, key)
);
ALTER TABLE runs ADD COLUMN deleted_at TEXT;
ALTER TABLE runs ADD COLUMN revision INTEGER NOT NULL DEFAULT 0;
