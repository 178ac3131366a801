//! The portable block step, and the reference the AVX2 path is tested against.

use crate::exp::{sigmoid, tanh};
use crate::pack::{Lanes, LANES, STEP_INPUTS};

/// One block of eight hidden units of one model: pre-activations `bias + W·z`, then the cell
/// update `c = f·c + i·g` in place and `h = o·tanh(c)` into `h`.
pub fn block_step(w: &[Lanes], bias: &[Lanes], z: &[Lanes], c: &mut Lanes, h: &mut Lanes) {
    let mut a = [bias[0].0, bias[1].0, bias[2].0, bias[3].0];
    for k in 0..STEP_INPUTS {
        let zk = z[k / LANES].0[k % LANES];
        for (gate, acc) in a.iter_mut().enumerate() {
            for (x, wk) in acc.iter_mut().zip(&w[k * 4 + gate].0) {
                *x += zk * wk;
            }
        }
    }
    for (l, (c, h)) in c.0.iter_mut().zip(&mut h.0).enumerate() {
        let (i, f, g, o) = (
            sigmoid(a[0][l]),
            sigmoid(a[1][l]),
            tanh(a[2][l]),
            sigmoid(a[3][l]),
        );
        *c = f * *c + i * g;
        *h = o * tanh(*c);
    }
}
