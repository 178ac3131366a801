-- The two reads a loaded API serves most (issue 26's latency target), each from its index alone.
--
-- A page of runs/search walks `runs_by_created` from the newest run; since runs could be deleted
-- (0006) every search also asks `deleted_at IS NULL`, which the index did not hold, so each run
-- walked (up to the page's offset) was a lookup in the table. The index now holds it.
DROP INDEX runs_by_created;
CREATE INDEX runs_by_created ON runs (created_at, id, experiment_id, state, deleted_at);

-- One label set's points of a metric (an MLflow metric history, one fold's curve): the index
-- ends at the labels, so the database seeks the label set instead of reading every label set's
-- rows of the key (306 rows a run for a leave-one-out run's training loss, to keep 34).
DROP INDEX metrics_run_key;
CREATE INDEX metrics_run_key ON metrics (run_id, key, labels);
