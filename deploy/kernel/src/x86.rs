//! The step with AVX2 and FMA: input projections, gate pre-activations (the recurrent
//! weights streamed once, ten FMA chains in flight) and the cell update, eight lanes at a time.

use crate::exp;
use crate::pack::{Lanes, GATE_LANES, GROUP, PASSES, ROW_BLOCKS, UNIT_BLOCKS};
use dyad_lstm_weights::{HIDDEN, INPUTS};
use std::arch::x86_64::*;

pub fn available() -> bool {
    is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
}

/// Same contract as `scalar::project`.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`available`]).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn project(
    w_x: &[Lanes],
    bias: &Lanes,
    x: &[f32],
    steps: usize,
    out: &mut [Lanes],
    stride: usize,
) {
    assert!(
        w_x.len() >= INPUTS && x.len() >= steps * INPUTS && (steps == 0 || out.len() > (steps - 1) * stride)
    );
    let wp = w_x.as_ptr() as *const f32;
    let w: [__m256; INPUTS] = std::array::from_fn(|k| _mm256_load_ps(wp.add(k * 8)));
    let b = _mm256_load_ps(bias.0.as_ptr());
    for t in 0..steps {
        let xt = x.as_ptr().add(t * INPUTS);
        // Two chains of four: the steps are independent, so the core overlaps them as well.
        let mut a = _mm256_fmadd_ps(_mm256_broadcast_ss(&*xt), w[0], b);
        let mut e = _mm256_mul_ps(_mm256_broadcast_ss(&*xt.add(1)), w[1]);
        for k in (2..INPUTS).step_by(2) {
            a = _mm256_fmadd_ps(_mm256_broadcast_ss(&*xt.add(k)), w[k], a);
            e = _mm256_fmadd_ps(_mm256_broadcast_ss(&*xt.add(k + 1)), w[k + 1], e);
        }
        _mm256_store_ps(
            out.get_unchecked_mut(t * stride).0.as_mut_ptr(),
            _mm256_add_ps(a, e),
        );
    }
}

/// Same contract as `scalar::preact`: five row blocks at a time, two accumulator sets.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`available`]).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn preact(w_h: &[Lanes], h: &[Lanes], xp: &[Lanes], gates: &mut [Lanes]) {
    assert!(
        w_h.len() >= PASSES * HIDDEN * GROUP
            && h.len() * 8 >= HIDDEN
            && xp.len() >= ROW_BLOCKS
            && gates.len() >= ROW_BLOCKS
    );
    let (wp, hp) = (w_h.as_ptr() as *const f32, h.as_ptr() as *const f32);
    for p in 0..PASSES {
        let mut a: [__m256; GROUP] = std::array::from_fn(|j| _mm256_load_ps(xp[p * GROUP + j].0.as_ptr()));
        let mut e = [_mm256_setzero_ps(); GROUP];
        let base = wp.add(p * HIDDEN * GROUP * 8);
        for k in (0..HIDDEN).step_by(2) {
            let z0 = _mm256_broadcast_ss(&*hp.add(k));
            let z1 = _mm256_broadcast_ss(&*hp.add(k + 1));
            let (w0, w1) = (base.add(k * GROUP * 8), base.add((k + 1) * GROUP * 8));
            for j in 0..GROUP {
                a[j] = _mm256_fmadd_ps(z0, _mm256_load_ps(w0.add(j * 8)), a[j]);
                e[j] = _mm256_fmadd_ps(z1, _mm256_load_ps(w1.add(j * 8)), e[j]);
            }
        }
        for j in 0..GROUP {
            _mm256_store_ps(gates[p * GROUP + j].0.as_mut_ptr(), _mm256_add_ps(a[j], e[j]));
        }
    }
}

/// Same contract as `scalar::cell`.
///
/// # Safety
/// The CPU must support AVX2 and FMA ([`available`]).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn cell(gates: &[Lanes], c: &mut [Lanes], h: &mut [Lanes]) {
    assert!(gates.len() >= GATE_LANES && c.len() >= UNIT_BLOCKS && h.len() >= UNIT_BLOCKS);
    // A gate's rows start at multiples of 50: unaligned loads.
    let g = gates.as_ptr() as *const f32;
    for u in 0..UNIT_BLOCKS {
        let at = |gate: usize| g.add(gate * HIDDEN + u * 8);
        let i = sigmoid(_mm256_loadu_ps(at(0)));
        let f = sigmoid(_mm256_loadu_ps(at(1)));
        let gg = tanh(_mm256_loadu_ps(at(2)));
        let o = sigmoid(_mm256_loadu_ps(at(3)));
        let cn = _mm256_fmadd_ps(f, _mm256_load_ps(c[u].0.as_ptr()), _mm256_mul_ps(i, gg));
        _mm256_store_ps(c[u].0.as_mut_ptr(), cn);
        _mm256_store_ps(h[u].0.as_mut_ptr(), _mm256_mul_ps(o, tanh(cn)));
    }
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

/// 1/d for d ≥ 1 (here d = 1 + exp(·)): the 12-bit estimate and two Newton steps, ~1 ulp, at a
/// fraction of a division's throughput cost (a step divides 280 registers). An infinite or NaN
/// d goes through the division instead, so saturation and NaN propagation stay exact.
#[target_feature(enable = "avx2,fma")]
fn recip(d: __m256) -> __m256 {
    let one = _mm256_set1_ps(1.0);
    let mut r = _mm256_rcp_ps(d);
    for _ in 0..2 {
        // r ← r + r(1 − d·r)
        r = _mm256_fmadd_ps(r, _mm256_fnmadd_ps(d, r, one), r);
    }
    let odd = _mm256_cmp_ps::<_CMP_NLT_UQ>(d, _mm256_set1_ps(f32::MAX));
    if _mm256_movemask_ps(odd) != 0 {
        return _mm256_blendv_ps(r, _mm256_div_ps(one, d), odd);
    }
    r
}

#[target_feature(enable = "avx2,fma")]
fn sigmoid(x: __m256) -> __m256 {
    let one = _mm256_set1_ps(1.0);
    let neg = _mm256_sub_ps(_mm256_setzero_ps(), x);
    recip(_mm256_add_ps(one, exp256(neg)))
}

#[target_feature(enable = "avx2,fma")]
fn tanh(x: __m256) -> __m256 {
    let one = _mm256_set1_ps(1.0);
    let e = exp256(_mm256_mul_ps(_mm256_set1_ps(-2.0), x));
    _mm256_fmsub_ps(_mm256_set1_ps(2.0), recip(_mm256_add_ps(one, e)), one)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn avx2_activations_match_the_scalar_path() {
        if !available() {
            eprintln!("skipped: no AVX2+FMA on this CPU");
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
