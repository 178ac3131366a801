-- Sweeps (issue 25): one experiment file whose [sweep] stands for many runs. The sweep keeps the
-- file as written and the keys it sweeps (a JSON list, in the file's order); each of its runs is
-- an ordinary run of the file with that combination's values set, tied to the sweep by sweep_id.
CREATE TABLE sweeps (
    id         INTEGER PRIMARY KEY,
    name       TEXT NOT NULL,
    content    TEXT NOT NULL,
    mode       TEXT NOT NULL CHECK (mode IN ('grid', 'zip')),
    keys       TEXT NOT NULL,
    created_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
ALTER TABLE runs ADD COLUMN sweep_id INTEGER REFERENCES sweeps(id);
CREATE INDEX runs_by_sweep ON runs (sweep_id);
