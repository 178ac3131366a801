//! The robot side the package stage checks its bundle with: the node's own reader, which only
//! the binary may hand to a pipeline stage (the crate ladder keeps the two sides apart).

use dyad_lstm_weights::LstmWeights;
use dyad_package::{Opened, RobotSide};
use std::path::Path;

pub struct Node;

impl RobotSide for Node {
    fn write_weights(&self, weights: &LstmWeights, path: &Path) -> Result<(), String> {
        dyad_torchscript::write_weights(weights, path).map_err(|e| e.to_string())
    }

    fn open(&self, bundle: &Path) -> Result<Opened, String> {
        let mut b =
            dyad_node::Bundle::open(&dyad_node::Source::Bundle(bundle.into())).map_err(|e| e.to_string())?;
        b.check_calibrations().map_err(|e| e.to_string())?;
        Ok(Opened {
            module_max_abs_diff: b.golden_max_abs_diff,
            native: b
                .native
                .map(|n| (n.max_abs_diff, n.kernel.isa().name().to_string())),
        })
    }
}
