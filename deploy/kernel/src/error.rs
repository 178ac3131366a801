#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    #[error(transparent)]
    Weights(#[from] dyad_lstm_weights::WeightsError),

    #[error("window has {got} values, expected a multiple of {STEPS} x {INPUTS} = {}", STEPS * INPUTS)]
    Window { got: usize },

    #[error("output row {row} is past the window; use 0..={}", STEPS - 1)]
    Row { row: usize },

    #[error("instruction set {isa} is not available on this CPU; unset {KERNEL_VAR} (or set it to auto) to use the fastest this CPU runs")]
    Unsupported { isa: &'static str },

    #[error("{KERNEL_VAR}={value:?} is not a kernel instruction set; use auto (the fastest this CPU runs), portable or avx2+fma")]
    Setting { value: String },
}

use crate::kernel::KERNEL_VAR;
use dyad_lstm_weights::{INPUTS, STEPS};
