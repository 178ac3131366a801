//! The weights rearranged once for the step loop. A model's 200 gate rows (PyTorch's order:
//! input, forget, cell, output, 50 each) are 25 blocks of eight, with no padding, so a step
//! streams exactly the 8 × 200 × 50 recurrent weights (320 KB, from L2: the step is bound by
//! that stream). The input weights never enter the step: all steps' input projections are one
//! pass over the window first.

use dyad_lstm_weights::{LstmWeights, GROUPS, HIDDEN, INPUTS};

/// f32 lanes per register.
pub const LANES: usize = 8;
/// Gate rows per model.
pub const ROWS: usize = 4 * HIDDEN;
/// Register-sized blocks of gate rows per model.
pub const ROW_BLOCKS: usize = ROWS / LANES;
/// Row blocks accumulated together: five, times two accumulator sets (even and odd hidden
/// inputs), keeps ten independent FMA chains in flight and fits the 16 registers.
pub const GROUP: usize = 5;
pub const PASSES: usize = ROW_BLOCKS / GROUP;
/// Hidden units in register-sized blocks for the cell update (50 → 56; the padded lanes hold
/// finite values no weight reads).
pub const UNIT_BLOCKS: usize = HIDDEN.div_ceil(LANES);
pub const HIDDEN_PAD: usize = UNIT_BLOCKS * LANES;
/// Length of a model's gate buffer: the cell update of the last unit block reads 8 lanes from
/// each gate's row 48, i.e. up to row 150 + 48 + 8 = 206.
pub const GATE_LANES: usize = ROW_BLOCKS + 1;

const _: () = assert!(
    ROWS.is_multiple_of(LANES)
        && ROW_BLOCKS.is_multiple_of(GROUP)
        && HIDDEN.is_multiple_of(2)
        && INPUTS == LANES
);

/// Eight f32 lanes, aligned for whole-register loads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes(pub [f32; LANES]);

/// A run of `Lanes` as the f32s it is made of (repr(C), no padding: 8 f32 in 32 bytes).
pub fn flat(l: &[Lanes]) -> &[f32] {
    // SAFETY: Lanes is repr(C) over [f32; 8] with size 32 = 8 × 4, so a slice of n Lanes is
    // exactly 8n initialised, properly aligned f32s.
    unsafe { std::slice::from_raw_parts(l.as_ptr() as *const f32, l.len() * LANES) }
}

pub fn flat_mut(l: &mut [Lanes]) -> &mut [f32] {
    // SAFETY: as in `flat`, and the borrow is exclusive.
    unsafe { std::slice::from_raw_parts_mut(l.as_mut_ptr() as *mut f32, l.len() * LANES) }
}

pub struct Packed {
    /// (G, ROW_BLOCKS, INPUTS) × LANES: input weights of each row block.
    pub w_x: Vec<Lanes>,
    /// (G, ROW_BLOCKS) × LANES: b_ih + b_hh.
    pub bias: Vec<Lanes>,
    /// (G, PASSES, HIDDEN, GROUP) × LANES: recurrent weights in the order a step reads them.
    pub w_h: Vec<Lanes>,
    /// The weights as given (validated): the heads and the normalisation are read from it.
    pub src: LstmWeights,
}

impl Packed {
    pub fn new(src: &LstmWeights) -> Packed {
        let mut w_x = vec![Lanes::default(); GROUPS * ROW_BLOCKS * INPUTS];
        let mut bias = vec![Lanes::default(); GROUPS * ROW_BLOCKS];
        let mut w_h = vec![Lanes::default(); GROUPS * ROWS / LANES * HIDDEN];
        for g in 0..GROUPS {
            for r in 0..ROWS {
                let (block, lane) = (r / LANES, r % LANES);
                let (pass, j) = (block / GROUP, block % GROUP);
                let row = g * ROWS + r;
                for k in 0..INPUTS {
                    w_x[(g * ROW_BLOCKS + block) * INPUTS + k].0[lane] = src.w_ih[row * INPUTS + k];
                }
                bias[g * ROW_BLOCKS + block].0[lane] = src.b_ih[row] + src.b_hh[row];
                for k in 0..HIDDEN {
                    let at = ((g * PASSES + pass) * HIDDEN + k) * GROUP + j;
                    w_h[at].0[lane] = src.w_hh[row * HIDDEN + k];
                }
            }
        }
        Packed {
            w_x,
            bias,
            w_h,
            src: src.clone(),
        }
    }

    /// Model `g`'s recurrent weights, (PASSES, HIDDEN, GROUP) × LANES.
    pub fn w_h(&self, g: usize) -> &[Lanes] {
        let per = PASSES * HIDDEN * GROUP;
        &self.w_h[g * per..(g + 1) * per]
    }

    /// Model `g`'s row block `b`: its input weights (INPUTS × LANES) and its bias.
    pub fn w_x(&self, g: usize, b: usize) -> (&[Lanes], &Lanes) {
        let i = g * ROW_BLOCKS + b;
        (&self.w_x[i * INPUTS..(i + 1) * INPUTS], &self.bias[i])
    }
}
