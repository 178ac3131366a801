//! TorchScript Synthetic Therapist models: loading a module, running it on windows of
//! patient kinematics `(B, 50, 8) -> (B, 50, 8)`, and checking it against golden vectors.
//!
//! This is the piece the packaging stage and the robot node share: the node refuses a model
//! whose golden outputs do not reproduce, and the tests check that the authors' published
//! models (`shared/models/authors/`) reproduce PyTorch's outputs here.

mod golden;
mod model;
mod native;

pub use golden::{max_abs_diff, sha256_file, GoldenFile, Verification};
pub use model::{Model, ModelError, Row, Window, FEATURES, WINDOW};
pub use native::{authors_weights, read_weights, write_weights};
