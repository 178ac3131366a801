//! Experiment files (`experiments/*.toml`) and the DAG runner: a plan of jobs with content-hash
//! cache keys, run as child processes against a content-addressed artifact store.
//! Runs, jobs and metrics are recorded in the SQLite store by the runner alone ([`Recorder`]).

mod artifacts;
mod backend;
mod child;
mod completion;
mod doorbell;
mod exec;
mod executor;
mod experiment;
mod job_lock;
mod job_slot;
mod lease;
mod local;
mod overrides;
mod plan;
mod provenance;
mod record;
mod run_loop;
mod run_table;
mod slurm;
mod slurm_exec;
mod spec;
mod sweep;
mod sweep_queue;
mod sweep_table;
mod wording;
mod worker;

pub use doorbell::Doorbell;
pub use dyad_table::{
    baseline_label, fold_label, fold_order, signed_rank, st_table, BaselineTable, ClosedLoopTable, RowBand,
    SignedRank, StTable, SweepHead, SweepMetric, SweepRunInput, SweepStage, SweepTable, TableRow,
};
pub use exec::{run_plan, JobOutcome, JobState, RunError, RunEvent, RunOptions, RunSummary};
pub use executor::{Executor, ExecutorConfig, ExecutorKind, Resources, SlurmConfig, SlurmResources};
pub use experiment::{queued_experiment, Dataset, Experiment, ExperimentError};
pub use lease::{keep_lease_while, run_plan_watched, watch_cancel, Watched};
pub use overrides::{file_value, set_keys, OverrideError};
pub use plan::{hash_folder, plan, ContentHash, PlannedJob, Stage};
pub use provenance::{dotted_keys, experiment_params, provenance, BuildInfo};
pub use record::Recorder;
pub use run_table::{missing_table, rendered_table, run_closed_loop, run_table, RunTable};
pub use slurm::cluster_is_up as slurm_cluster_is_up;
pub use spec::{JobSpec, Metric, Progress};
pub use sweep::{
    combination_text, sweep_in, sweep_of, Sweep, SweepError, SweepMode, SweepRun, SWEEP_MAX_RUNS,
    SWEEP_SEED_KEY,
};
pub use sweep_queue::queue_sweep;
pub use sweep_table::sweep_table;
pub use wording::plain as plain_wording;
pub use worker::{work_loop, Claim, Polling, RunEnd, Tally};
