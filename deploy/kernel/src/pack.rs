//! The weights rearranged once for the step loop: hidden units in blocks of eight, and for
//! each block and each input of the step (`[x_t; h_{t−1}]`, 8 + 50 values) the block's four
//! gates side by side, so one block's 32 pre-activations fill four 8-lane registers and stay
//! there through the activations and the cell update.

use crate::weights::{LstmWeights, GROUPS, HIDDEN, INPUTS};

/// Hidden units per block (one 8-lane register per gate).
pub const LANES: usize = 8;
/// Blocks per model: 50 units padded to 56. A padded unit has zero weights and bias, so its
/// cell state stays 0 and its h stays 0·tanh(0) = 0, and no input reads it.
pub const BLOCKS: usize = HIDDEN.div_ceil(LANES);
/// Inputs of one step: the sample, then the previous hidden state.
pub const STEP_INPUTS: usize = INPUTS + HIDDEN;
/// Values per block of packed weights: for every step input, 4 gates × 8 lanes.
pub const BLOCK_WEIGHTS: usize = STEP_INPUTS * 4 * LANES;
/// A model's step-input vector `[x_t (8); h (50 + 6 padded)]` in registers' worth: lanes 0 hold the
/// sample, lanes 1.. the hidden blocks (the padded units' h land in the tail, which no weight
/// reads).
pub const Z_LANES: usize = 1 + BLOCKS;

/// Eight f32 lanes, aligned for whole-register loads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f32; LANES]);

pub struct Packed {
    /// (G, BLOCKS, STEP_INPUTS, 4 gates) × LANES
    pub w: Vec<Lanes>,
    /// (G, BLOCKS, 4 gates) × LANES: b_ih + b_hh.
    pub bias: Vec<Lanes>,
    /// (G, H)
    pub head_w: Vec<f32>,
    pub head_b: Vec<f32>,
    pub input_mean: Vec<f32>,
    pub input_std: Vec<f32>,
    pub output_mean: Vec<f32>,
    pub output_std: Vec<f32>,
}

impl Packed {
    pub fn new(src: &LstmWeights) -> Packed {
        let mut w = vec![Lanes::default(); GROUPS * BLOCKS * BLOCK_WEIGHTS / LANES];
        let mut bias = vec![Lanes::default(); GROUPS * BLOCKS * 4];
        for g in 0..GROUPS {
            for unit in 0..HIDDEN {
                let (block, lane) = (unit / LANES, unit % LANES);
                for gate in 0..4 {
                    // PyTorch's row of this unit's gate in (4H, ·).
                    let row = g * 4 * HIDDEN + gate * HIDDEN + unit;
                    let at = |k: usize| ((g * BLOCKS + block) * STEP_INPUTS + k) * 4 + gate;
                    for k in 0..INPUTS {
                        w[at(k)].0[lane] = src.w_ih[row * INPUTS + k];
                    }
                    for k in 0..HIDDEN {
                        w[at(INPUTS + k)].0[lane] = src.w_hh[row * HIDDEN + k];
                    }
                    bias[(g * BLOCKS + block) * 4 + gate].0[lane] = src.b_ih[row] + src.b_hh[row];
                }
            }
        }
        Packed {
            w,
            bias,
            head_w: src.head_w.clone(),
            head_b: src.head_b.clone(),
            input_mean: src.input_mean.clone(),
            input_std: src.input_std.clone(),
            output_mean: src.output_mean.clone(),
            output_std: src.output_std.clone(),
        }
    }

    /// Model `g`'s block `b`: its weights (STEP_INPUTS × 4 gates) and its bias (4 gates).
    pub fn block(&self, g: usize, b: usize) -> (&[Lanes], &[Lanes]) {
        let i = g * BLOCKS + b;
        let per = BLOCK_WEIGHTS / LANES;
        (&self.w[i * per..(i + 1) * per], &self.bias[i * 4..(i + 1) * 4])
    }
}
