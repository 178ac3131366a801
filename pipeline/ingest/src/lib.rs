//! Raw exoskeleton logs to typed Parquet (`ingest`), and patient–therapist alignment (`sync`).
//!
//! Every stream gets the schema in [`schema::FIELDS`]: snake_case names with the unit in the
//! name (`position_left_hip_rad`), Float64 signals and UInt8 codes, fields a source lacks as
//! nulls, units in the Parquet key-value metadata (`units`, plus `dyad`, `session`, `role`,
//! `source`). Time is sorted and unique: a row repeating the previous row's time is a
//! duplicate and dropped; time going backwards is an error.

mod atomic;
mod csv_in;
mod error;
mod ingest;
mod mcap_frame;
mod mcap_in;
mod out_dir;
mod rows;
pub mod schema;
mod sink;
mod stage;
pub mod sync;

pub use error::IngestError;
pub use ingest::{
    ingest, stream_file_name, Failure, IngestOptions, IngestProgress, Manifest, SourceFormat, StreamEntry,
    MANIFEST,
};
pub use rows::RowStats;
pub use stage::{ingest_stage, sync_stage};
