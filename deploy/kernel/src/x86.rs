//! The block step with AVX2 and FMA: a block's four gates are four registers from the first
//! multiply-add to the cell update. Two accumulator sets (even and odd step inputs) keep eight
//! independent FMA chains in flight.

use crate::exp;
use crate::pack::{Lanes, STEP_INPUTS};
use std::arch::x86_64::*;

pub fn available() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

/// Same contract as `scalar::block_step`.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`available`]).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn block_step(w: &[Lanes], bias: &[Lanes], z: &[Lanes], c: &mut Lanes, h: &mut Lanes) {
    assert!(w.len() >= STEP_INPUTS * 4 && bias.len() >= 4 && z.len() * 8 >= STEP_INPUTS);
    // Lanes is 8 aligned f32s with no padding: a slice of them is a run of aligned f32s.
    let (wp, zp) = (w.as_ptr() as *const f32, z.as_ptr() as *const f32);
    let bp = bias.as_ptr() as *const f32;
    let mut a = [
        _mm256_load_ps(bp),
        _mm256_load_ps(bp.add(8)),
        _mm256_load_ps(bp.add(16)),
        _mm256_load_ps(bp.add(24)),
    ];
    let mut e = [_mm256_setzero_ps(); 4];
    // STEP_INPUTS is even (58): pairs of step inputs, one per accumulator set.
    for k in (0..STEP_INPUTS).step_by(2) {
        let z0 = _mm256_broadcast_ss(&*zp.add(k));
        let z1 = _mm256_broadcast_ss(&*zp.add(k + 1));
        let (w0, w1) = (wp.add(k * 32), wp.add(k * 32 + 32));
        for gate in 0..4 {
            a[gate] = _mm256_fmadd_ps(z0, _mm256_load_ps(w0.add(gate * 8)), a[gate]);
            e[gate] = _mm256_fmadd_ps(z1, _mm256_load_ps(w1.add(gate * 8)), e[gate]);
        }
    }
    let i = sigmoid(_mm256_add_ps(a[0], e[0]));
    let f = sigmoid(_mm256_add_ps(a[1], e[1]));
    let g = tanh(_mm256_add_ps(a[2], e[2]));
    let o = sigmoid(_mm256_add_ps(a[3], e[3]));
    let cn = _mm256_fmadd_ps(f, _mm256_load_ps(c.0.as_ptr()), _mm256_mul_ps(i, g));
    _mm256_store_ps(c.0.as_mut_ptr(), cn);
    _mm256_store_ps(h.0.as_mut_ptr(), _mm256_mul_ps(o, tanh(cn)));
}

#[target_feature(enable = "avx2,fma")]
fn exp256(x: __m256) -> __m256 {
    let splat = _mm256_set1_ps;
    // max/min return their second operand when either is NaN: x goes second so NaN survives.
    let x = _mm256_min_ps(splat(exp::MAX), _mm256_max_ps(splat(exp::MIN), x));
    let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm256_mul_ps(
        x,
        splat(exp::LOG2E),
    ));
    let r = _mm256_fnmadd_ps(n, splat(exp::LN2_HI), x);
    let r = _mm256_fnmadd_ps(n, splat(exp::LN2_LO), r);
    let mut y = splat(exp::P[0]);
    for p in &exp::P[1..] {
        y = _mm256_fmadd_ps(y, r, splat(*p));
    }
    let y = _mm256_add_ps(_mm256_fmadd_ps(y, _mm256_mul_ps(r, r), r), splat(1.0));
    let bits = _mm256_slli_epi32::<23>(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)));
    _mm256_mul_ps(y, _mm256_castsi256_ps(bits))
}

#[target_feature(enable = "avx2,fma")]
fn sigmoid(x: __m256) -> __m256 {
    let one = _mm256_set1_ps(1.0);
    let neg = _mm256_sub_ps(_mm256_setzero_ps(), x);
    _mm256_div_ps(one, _mm256_add_ps(one, exp256(neg)))
}

#[target_feature(enable = "avx2,fma")]
fn tanh(x: __m256) -> __m256 {
    let one = _mm256_set1_ps(1.0);
    let e = exp256(_mm256_mul_ps(_mm256_set1_ps(-2.0), x));
    _mm256_sub_ps(_mm256_div_ps(_mm256_set1_ps(2.0), _mm256_add_ps(one, e)), one)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_match_the_scalar_path() {
        if !available() {
            eprintln!("skip: no AVX2+FMA on this CPU");
            return;
        }
        let specials = [f32::NAN, 1e6, -1e6, 88.5, -87.5, 0.0, -0.0, f32::MIN_POSITIVE];
        let xs: Vec<f32> = specials
            .into_iter()
            .chain((-4000..4000).map(|i| i as f32 / 97.0))
            .collect();
        for chunk in xs.chunks_exact(8) {
            let v = unsafe { _mm256_loadu_ps(chunk.as_ptr()) };
            let (mut s, mut t) = ([0f32; 8], [0f32; 8]);
            unsafe {
                _mm256_storeu_ps(s.as_mut_ptr(), sigmoid(v));
                _mm256_storeu_ps(t.as_mut_ptr(), tanh(v));
            }
            for l in 0..8 {
                let x = chunk[l];
                if x.is_nan() {
                    assert!(s[l].is_nan() && t[l].is_nan(), "NaN must stay NaN");
                    continue;
                }
                assert!(
                    (s[l] - exp::sigmoid(x)).abs() < 1e-7,
                    "sigmoid {x}: {} vs {}",
                    s[l],
                    exp::sigmoid(x)
                );
                assert!(
                    (t[l] - exp::tanh(x)).abs() < 2e-7,
                    "tanh {x}: {} vs {}",
                    t[l],
                    exp::tanh(x)
                );
            }
        }
    }
}
