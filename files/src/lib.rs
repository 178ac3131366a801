//! How every crate of dyad writes and hashes files, written once (ARCHITECTURE 4.4).
//!
//! A file is written to a temporary name beside its final one, flushed to disk, renamed over
//! the final name and its folder flushed, so a reader never sees half a file and a crash (or a
//! full disk) leaves the old file or none. A folder is built beside the one it replaces and
//! swapped in only once complete. Digests are lowercase hex SHA-256, the form the completion
//! records, provenance and bundles print.

mod atomic;
mod digest;

pub use atomic::{is_temporary, replace_dir, sync_dir, sync_tree, temporary, write, write_with};
pub use digest::{sha256_file, sha256_hex, Sha256Writer};
