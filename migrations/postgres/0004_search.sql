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

CREATE TABLE run_latest_pending (
    run_id BIGINT PRIMARY KEY REFERENCES runs(id)
);
INSERT INTO run_latest_pending (run_id) SELECT id FROM runs;

-- A new run is pending; a run whose state, resumes or end changes loses its values and is
-- pending again (`UPDATE OF` fires only when one of those columns is set, not on renewals).
CREATE FUNCTION dyad_run_latest_pending() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    IF TG_OP = 'UPDATE' THEN
        DELETE FROM run_latest WHERE run_id = NEW.id;
    END IF;
    INSERT INTO run_latest_pending (run_id) VALUES (NEW.id) ON CONFLICT DO NOTHING;
    RETURN NEW;
END
$$;

CREATE TRIGGER runs_latest_pending AFTER INSERT OR UPDATE OF state, resumes, finished_at ON runs
    FOR EACH ROW EXECUTE FUNCTION dyad_run_latest_pending();
