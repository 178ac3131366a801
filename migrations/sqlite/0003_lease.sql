-- A run's lease (issue 19.5): its runner renews `heartbeat_at` every `lease_s` seconds; a
-- running run whose lease is older than three of its intervals is orphaned, on whatever host
-- its runner was. `owner_token` is the runner's random token: renewals and the runner's writes
-- are compare-and-set on it, so a runner whose run was taken over writes nothing more.
-- Times are on the database's clock ({now} in store/src/dialect.rs), never a client's.
ALTER TABLE runs ADD COLUMN owner_token TEXT;
ALTER TABLE runs ADD COLUMN heartbeat_at TEXT;
ALTER TABLE runs ADD COLUMN lease_s REAL;
