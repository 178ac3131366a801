//! The eight LSTMs' weights as PyTorch holds them, one model after another, and the checks
//! anything that loads them runs. A leaf crate: the trainer (`dyad-lstm`) writes these weights
//! and the robot's kernel (`dyad-kernel`) reads them, and neither depends on the other.

/// Weights that do not have the layout or the values a kernel can run.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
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
}

/// `(8, 200, 50)`
fn shape_text(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    format!("({})", dims.join(", "))
}

/// Inputs per sample: the patient's four joint positions then four velocities.
pub const INPUTS: usize = 8;
/// Models, one per therapist feature.
pub const GROUPS: usize = 8;
/// Hidden units per model.
pub const HIDDEN: usize = 50;
/// Samples per window, and so recurrent steps of a whole-window forward.
pub const STEPS: usize = 50;

/// Each field of [`LstmWeights`] by name, with its shape, in the order of
/// [`LstmWeights::fields`]; the weights file holds one tensor of each.
pub const FIELDS: [(&str, &[usize]); 10] = [
    ("w_ih", &[GROUPS, 4 * HIDDEN, INPUTS]),
    ("w_hh", &[GROUPS, 4 * HIDDEN, HIDDEN]),
    ("b_ih", &[GROUPS, 4 * HIDDEN]),
    ("b_hh", &[GROUPS, 4 * HIDDEN]),
    ("head_w", &[GROUPS, HIDDEN]),
    ("head_b", &[GROUPS]),
    ("input_mean", &[INPUTS]),
    ("input_std", &[INPUTS]),
    ("output_mean", &[GROUPS]),
    ("output_std", &[GROUPS]),
];

/// Eight LSTMs' weights in PyTorch's layout (gates in the order input, forget, cell, output),
/// stacked on a leading model axis, with the normalisation the module applies around them.
#[derive(Clone, Debug, Default, PartialEq)]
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

    /// The fields in the order of [`FIELDS`].
    pub fn fields(&self) -> [&Vec<f32>; 10] {
        [
            &self.w_ih,
            &self.w_hh,
            &self.b_ih,
            &self.b_hh,
            &self.head_w,
            &self.head_b,
            &self.input_mean,
            &self.input_std,
            &self.output_mean,
            &self.output_std,
        ]
    }

    pub fn fields_mut(&mut self) -> [&mut Vec<f32>; 10] {
        [
            &mut self.w_ih,
            &mut self.w_hh,
            &mut self.b_ih,
            &mut self.b_hh,
            &mut self.head_w,
            &mut self.head_b,
            &mut self.input_mean,
            &mut self.input_std,
            &mut self.output_mean,
            &mut self.output_std,
        ]
    }

    /// Every field has its shape's length and finite values, and the stds are positive; the
    /// kernel refuses weights that fail this, and so should anything else that loads them.
    pub fn check(&self) -> Result<(), WeightsError> {
        for ((field, shape), values) in FIELDS.into_iter().zip(self.fields()) {
            let expected = shape.iter().product();
            if values.len() != expected {
                return Err(WeightsError::Shape {
                    field,
                    got: values.len(),
                    expected,
                    shape,
                });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(WeightsError::NonFinite { field, index });
            }
        }
        for (field, values) in [("input_std", &self.input_std), ("output_std", &self.output_std)] {
            if let Some(index) = values.iter().position(|v| *v <= 0.0) {
                return Err(WeightsError::BadStd {
                    field,
                    index,
                    value: values[index],
                });
            }
        }
        Ok(())
    }
}
