-- When each metric value was recorded (issue 26.6): a job's values are recorded as it prints
-- them, so a training curve's points carry the times of their epochs. Rows recorded before
-- this column existed have none (readers fall back to the run's start).
ALTER TABLE metrics ADD COLUMN recorded_at TEXT;
