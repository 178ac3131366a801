//! Experiment files (`experiments/*.toml`): what to run, validated before anything runs.
//! The DAG runner that turns them into jobs builds on this (issue 4).

mod experiment;

pub use experiment::{Dataset, Experiment, ExperimentError, IngestStage, SimulateDataset, SyncStage};
