//! Experiment files (`experiments/*.toml`) and the DAG runner: a plan of jobs with content-hash
//! cache keys, run as child processes against a content-addressed artifact store.
//! Runs, jobs and metrics are recorded in the SQLite store by the runner alone ([`Recorder`]).

mod child;
mod exec;
mod experiment;
mod plan;
mod record;
mod spec;
mod table;

pub use exec::{run_plan, JobOutcome, JobState, RunError, RunEvent, RunOptions, RunSummary};
pub use experiment::{
    Dataset, Experiment, ExperimentError, ForcefieldStage, GmmStage, IngestStage, OutliersStage,
    SegmentStage, SimulateDataset, StrikeSource, SyncStage, VaeStage,
};
pub use plan::{hash_folder, plan, ContentHash, PlannedJob, Stage};
pub use record::Recorder;
pub use spec::{JobSpec, Metric, Progress};
pub use table::{st_table, BaselineTable, StTable, TableRow};
