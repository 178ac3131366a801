//! The manifest's descriptive fields as the package stage writes them: one wording for every
//! bundle, kept beside the format so a writer and a test use the same text.

/// `signature`: the window module's contract.
pub const MODULE_SIGNATURE: &str = "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 50, 8] float32";

/// `units.inputs` and `units.outputs`: positions of the four joints, then their velocities.
pub const UNITS: [&str; crate::FEATURES] = ["rad", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s", "rad/s"];

/// `normalisation`: the module takes and returns raw units.
pub const NORMALISATION: &str = "inside the module (training-split statistics)";

/// `horizon.rule`: which output row a horizon reads.
pub const HORIZON_RULE: &str =
    "the prediction k samples (k * 1000 / rate_hz ms) ahead is output row (newest-input index + k)";

/// `mirroring`: the therapist's joint numbering against the patient's.
pub const MIRRORING: &str = "outputs are the therapist's joints in their own numbering: therapist joint 1 pairs with patient joint 3, 2 with 4, 3 with 1, 4 with 2";

/// `row_modules.signature`.
pub const ROW_MODULE_SIGNATURE: &str = "forward(x: Tensor[B, 50, 8] float32) -> Tensor[B, 8] float32: output row r of model.pt, computing steps 0..=r only";

/// `row_modules.use`.
pub const ROW_MODULES_USE: &str = "a node that publishes one horizon k runs the module of row (newest-input index + k): the LSTM is causal, so it skips the later steps";

/// `native.layout`: the safetensors file the node's kernel reads.
pub const NATIVE_LAYOUT: &str = "safetensors, float32: w_ih (8, 200, 8), w_hh (8, 200, 50), b_ih and b_hh (8, 200), head_w (8, 50), head_b (8): PyTorch's nn.LSTM / nn.Linear parameters of the eight models stacked, gates in the order input, forget, cell, output; input_mean, input_std (8) and output_mean, output_std (8): y = head(LSTM((x - input_mean) / input_std)) * output_std + output_mean";

/// `native.use`, for weights checked against model.pt's golden outputs to `tolerance`.
pub fn native_use(tolerance: f32) -> String {
    format!("the same numbers as model.pt (its golden outputs reproduce to {tolerance:e}); the node runs them with its own kernel instead of the TorchScript interpreter")
}

/// golden.json's `note`.
pub const GOLDEN_NOTE: &str =
    "Outputs of model.pt on the input below (raw units, float32, CPU), written by dyad package.";
