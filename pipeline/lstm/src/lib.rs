//! The Synthetic Therapist's model: eight single-output LSTMs as one grouped recurrence,
//! trained per fold with checkpoints, evaluated as rMSE over whole target windows, and traced
//! to one TorchScript module in raw units.

mod adam;
mod allocator;
mod checkpoint;
mod grouped;
mod inference;
mod native;
mod params;
mod stage;
mod train;
mod trained;

pub use adam::Adam;
pub use allocator::{keep_freed_memory, THRESHOLD_BYTES as ALLOCATOR_THRESHOLD_BYTES};
pub use checkpoint::FILE as CHECKPOINT_FILE;
pub use grouped::{one_hot, GroupedLstm, GROUPS, HIDDEN, INPUTS};
pub use inference::{from_native_weights, native_weights, trace, Output, UnrolledLstm};
pub use params::{Engine, LstmError, LstmParams, Schedule, ValidLstmParams};
pub use stage::{
    feature_metrics, lstm_stage, FoldEvaluation, FoldJob, LstmJob, EVALUATION_FILE, FEATURE_UNITS,
};
pub use train::{raw_batch, train, EpochReport, LstmMeta, Normalisation, Progress, TrainedLstm};
