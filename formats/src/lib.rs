//! The on-disk layouts that `dyad` reads and writes, shared by the simulator (writer) and
//! the ingest stage (reader) so that both sides agree on one definition.
//!
//! - [`corc`]: CORC controller CSV logs: file-name scheme, columns, units, decimals.
//! - [`fixed`]: fixed-point decimal formatting (what the CSV writer prints) and the matching
//!   quantisation, so that a value written to CSV and to MCAP compares equal after parsing.
//! - [`cdr`] and [`ros2`]: ROS 2 messages in CDR little-endian and the MCAP topic layout.

pub mod cdr;
pub mod corc;
mod dyads;
pub mod fixed;
pub mod ros2;

pub use corc::{CorcFileName, FileNameError, Role, COLUMNS};
pub use dyads::{dyad_ids, dyads_in_folder, PAPER_DYAD_IDS};
