#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    #[error("LSTM weight `{field}` has {got} values, expected {expected} ({}); export the weights in PyTorch's layout (weight_ih_l0 is (4H, I), gates in the order input, forget, cell, output)", shape_text(.shape))]
    Shape {
        field: &'static str,
        got: usize,
        expected: usize,
        shape: &'static [usize],
    },

    #[error("LSTM weight `{field}` holds a non-finite value at index {index}; the weights file is damaged or the training diverged")]
    NonFinite { field: &'static str, index: usize },

    #[error("normalisation `{field}` has {value} at index {index}; a standard deviation must be positive and finite")]
    BadStd {
        field: &'static str,
        index: usize,
        value: f32,
    },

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
use crate::weights::{INPUTS, STEPS};

/// `(8, 200, 50)`
fn shape_text(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    format!("({})", dims.join(", "))
}
