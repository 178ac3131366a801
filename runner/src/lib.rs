//! Experiment files (`experiments/*.toml`) and the DAG runner: a plan of jobs with content-hash
//! cache keys, run as child processes against a content-addressed artifact store.
//! The SQLite store of runs, jobs and metrics follows (issue 4).

mod exec;
mod experiment;
mod plan;
mod spec;

pub use exec::{run_plan, JobOutcome, JobState, RunError, RunEvent, RunOptions, RunSummary};
pub use experiment::{Dataset, Experiment, ExperimentError, IngestStage, SimulateDataset, SyncStage};
pub use plan::{hash_folder, plan, ContentHash, PlannedJob, Stage};
pub use spec::{JobSpec, Metric};
