-- A run's lease (issue 19.5): the PostgreSQL twin of migrations/sqlite/0003_lease.sql. Its
-- runner renews `heartbeat_at` every `lease_s` seconds; a running run whose lease is older than
-- three of its intervals is orphaned, on whatever host its runner was. `owner_token` is the
-- runner's random token: renewals and the runner's writes are compare-and-set on it. Times are
-- on the server's clock (dyad_now(), statement_timestamp()), never a client's.
ALTER TABLE runs ADD COLUMN owner_token TEXT;
ALTER TABLE runs ADD COLUMN heartbeat_at TEXT;
ALTER TABLE runs ADD COLUMN lease_s DOUBLE PRECISION;
