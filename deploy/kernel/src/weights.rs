//! The weights as PyTorch holds them, one model after another; validated before packing.

use crate::error::KernelError;

/// Inputs per sample: the patient's four joint positions then four velocities.
pub const INPUTS: usize = 8;
/// Models, one per therapist feature.
pub const GROUPS: usize = 8;
/// Hidden units per model.
pub const HIDDEN: usize = 50;
/// Samples per window, and so recurrent steps of a whole-window forward.
pub const STEPS: usize = 50;

/// Eight LSTMs' weights in PyTorch's layout (gates in the order input, forget, cell, output),
/// stacked on a leading model axis, with the normalisation the module applies around them.
#[derive(Clone, Debug, PartialEq)]
pub struct LstmWeights {
    /// (G, 4H, I): each model's `weight_ih_l0`.
    pub w_ih: Vec<f32>,
    /// (G, 4H, H): `weight_hh_l0`.
    pub w_hh: Vec<f32>,
    /// (G, 4H) each: `bias_ih_l0`, `bias_hh_l0`.
    pub b_ih: Vec<f32>,
    pub b_hh: Vec<f32>,
    /// (G, H) and (G): each model's `Linear(50 → 1)`.
    pub head_w: Vec<f32>,
    pub head_b: Vec<f32>,
    /// (I): inputs are `(x − mean) / std` before the LSTMs.
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    /// (G): outputs are `y · std + mean` after the heads.
    pub output_mean: Vec<f32>,
    pub output_std: Vec<f32>,
}

impl LstmWeights {
    /// Normalisation that changes nothing (the authors' models take raw inputs).
    pub fn identity_normalisation(&mut self) {
        self.input_mean = vec![0.0; INPUTS];
        self.input_std = vec![1.0; INPUTS];
        self.output_mean = vec![0.0; GROUPS];
        self.output_std = vec![1.0; GROUPS];
    }

    pub(crate) fn check(&self) -> Result<(), KernelError> {
        let g4h = GROUPS * 4 * HIDDEN;
        let fields: [(&'static str, &[f32], usize, &'static str); 10] = [
            ("w_ih", &self.w_ih, g4h * INPUTS, "(8, 200, 8)"),
            ("w_hh", &self.w_hh, g4h * HIDDEN, "(8, 200, 50)"),
            ("b_ih", &self.b_ih, g4h, "(8, 200)"),
            ("b_hh", &self.b_hh, g4h, "(8, 200)"),
            ("head_w", &self.head_w, GROUPS * HIDDEN, "(8, 50)"),
            ("head_b", &self.head_b, GROUPS, "(8)"),
            ("input_mean", &self.input_mean, INPUTS, "(8)"),
            ("input_std", &self.input_std, INPUTS, "(8)"),
            ("output_mean", &self.output_mean, GROUPS, "(8)"),
            ("output_std", &self.output_std, GROUPS, "(8)"),
        ];
        for (field, values, expected, shape) in fields {
            if values.len() != expected {
                return Err(KernelError::Shape {
                    field,
                    got: values.len(),
                    expected,
                    shape,
                });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(KernelError::NonFinite { field, index });
            }
        }
        for (field, values) in [("input_std", &self.input_std), ("output_std", &self.output_std)] {
            if let Some(index) = values.iter().position(|v| *v <= 0.0) {
                return Err(KernelError::BadStd {
                    field,
                    index,
                    value: values[index],
                });
            }
        }
        Ok(())
    }
}
