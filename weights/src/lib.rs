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

    #[error("raw heads: {got} heads of lengths {lengths:?}, expected {GROUPS} of {} (a weight per hidden unit, then the intercept), all finite; refit them on this model", HIDDEN + 1)]
    RawHeads { got: usize, lengths: Vec<usize> },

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

impl LstmWeights {
    /// Each model's head in raw units, what a per-patient refit works in: the weights on its
    /// hidden state, `std · w`, then the intercept, `std · b + mean`.
    pub fn raw_heads(&self) -> Vec<Vec<f64>> {
        (0..GROUPS)
            .map(|g| {
                let (mean, std) = (f64::from(self.output_mean[g]), f64::from(self.output_std[g]));
                let mut raw: Vec<f64> = self.head_w[g * HIDDEN..(g + 1) * HIDDEN]
                    .iter()
                    .map(|w| f64::from(*w) * std)
                    .collect();
                raw.push(f64::from(self.head_b[g]) * std + mean);
                raw
            })
            .collect()
    }

    /// Heads in raw units (as [`LstmWeights::raw_heads`] gives them) in place of these, in the
    /// normalised units the module and the kernel compute in: `w / std`, `(b − mean) / std`.
    pub fn set_raw_heads(&mut self, raw: &[Vec<f64>]) -> Result<(), WeightsError> {
        let fits = raw.len() == GROUPS
            && raw
                .iter()
                .all(|w| w.len() == HIDDEN + 1 && w.iter().all(|v| v.is_finite()));
        if !fits {
            return Err(WeightsError::RawHeads {
                got: raw.len(),
                lengths: raw.iter().map(Vec::len).collect(),
            });
        }
        for (g, w) in raw.iter().enumerate() {
            let (mean, std) = (f64::from(self.output_mean[g]), f64::from(self.output_std[g]));
            for (k, w) in w[..HIDDEN].iter().enumerate() {
                self.head_w[g * HIDDEN + k] = (w / std) as f32;
            }
            self.head_b[g] = ((w[HIDDEN] - mean) / std) as f32;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_heads_read_back_into_the_weights_and_bad_ones_are_refused() {
        let mut w = LstmWeights {
            head_w: (0..GROUPS * HIDDEN)
                .map(|i| (i % 17) as f32 * 0.01 - 0.08)
                .collect(),
            head_b: (0..GROUPS).map(|g| g as f32 * 0.1).collect(),
            output_mean: (0..GROUPS).map(|g| g as f32 * 0.5 - 1.0).collect(),
            output_std: (0..GROUPS).map(|g| 0.25 + g as f32).collect(),
            ..Default::default()
        };
        let mut raw = w.raw_heads();
        // Raw units: y = std · (w·h + b) + mean.
        assert!((raw[3][0] - f64::from(w.output_std[3] * w.head_w[3 * HIDDEN])).abs() < 1e-6);
        let original = w.clone();
        w.set_raw_heads(&raw).unwrap();
        for (a, b) in w
            .head_w
            .iter()
            .chain(&w.head_b)
            .zip(original.head_w.iter().chain(&original.head_b))
        {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
        raw[5][HIDDEN] += 2.0;
        w.set_raw_heads(&raw).unwrap();
        let moved = f64::from(w.head_b[5] - original.head_b[5]) * f64::from(w.output_std[5]);
        assert!((moved - 2.0).abs() < 1e-5, "{moved}");
        let before = w.clone();
        raw[2].pop();
        let e = w.set_raw_heads(&raw).unwrap_err().to_string();
        assert!(e.contains("raw heads") && e.contains("51"), "{e}");
        raw[2].push(f64::INFINITY);
        assert!(w.set_raw_heads(&raw).is_err());
        assert_eq!(w, before, "nothing written on a refusal");
    }
}
