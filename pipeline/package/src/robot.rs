//! What the package stage needs from the robot side. A pipeline crate may not link a deploy
//! crate (the two sides share only the leaf crates), so the caller, the binary at the top of
//! the ladder, hands the stage the robot node's own reader.

use dyad_lstm_weights::LstmWeights;
use std::path::Path;

/// How the finished bundle opened.
#[derive(Clone, Debug, PartialEq)]
pub struct Opened {
    /// Largest |difference| of model.pt's outputs from golden.json.
    pub module_max_abs_diff: f32,
    /// The same for the native kernel on the weights file, and the instruction set it ran on.
    pub native: Option<(f32, String)>,
}

pub trait RobotSide {
    /// Writes the native kernel's weights file in the format the node reads.
    fn write_weights(&self, weights: &LstmWeights, path: &Path) -> Result<(), String>;
    /// Opens the bundle folder as the node does; `Err` says why the node would refuse it
    /// (a module, a row module or the kernel does not reproduce golden.json).
    fn open(&self, bundle: &Path) -> Result<Opened, String>;
}
