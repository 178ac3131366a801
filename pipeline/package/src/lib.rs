//! The package stage: the robot bundle of one trained fold. The TorchScript window module in
//! raw units, one row module per horizon, the native kernel's weights, golden vectors and the
//! typed manifest (`dyad-bundle`), each file checked by opening the bundle the way the robot
//! node does before the stage succeeds.

mod error;
mod robot;
mod stage;

pub use error::PackageError;
pub use robot::{Opened, RobotSide};
pub use stage::{package_stage, LIBTORCH_VERSION};
