//! exp(x) for f32 by range reduction and a degree-5 polynomial (Cephes' expf coefficients,
//! ~2 ulp), and the LSTM's activations from it, written so the robot kernel's scalar and AVX2
//! paths (`dyad-kernel`) compute the very same operations: the two paths then differ only by
//! fused versus separate multiply-adds. Branch-free, so a loop of them vectorizes; the CPU
//! trainer (`dyad-bptt`) computes its gates with them too. A top-level leaf: the pipeline and
//! the robot side both depend on it, neither on the other.

/// Inputs are clamped to where 2^n stays a normal f32, so the result is finite and never 0;
/// the activations need no more (σ(±88) is 1 or 0 to well below a float's resolution).
pub const MAX: f32 = 88.0;
pub const MIN: f32 = -87.0;
pub const LOG2E: f32 = std::f32::consts::LOG2_E;
/// ln 2 split in two so that `x − n·ln2` loses no bits.
pub const LN2_HI: f32 = 0.693_359_4;
pub const LN2_LO: f32 = -2.121_944_4e-4;
pub const P: [f32; 6] = [
    1.987_569_1e-4,
    1.398_2e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    0.166_666_65,
    0.5,
];

#[inline]
pub fn exp(x: f32) -> f32 {
    exp_by(x, exponent_bits)
}

/// [`exp`] with 2^n's bits from `bits`, for the test against the plain conversion.
#[inline(always)]
fn exp_by(x: f32, bits: impl Fn(f32) -> u32) -> f32 {
    let x = x.clamp(MIN, MAX);
    let n = (x * LOG2E).round_ties_even();
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut y = P[0];
    for p in &P[1..] {
        y = y * r + p;
    }
    let y = y * r * r + r + 1.0;
    y * f32::from_bits(bits(n))
}

/// 1.5 · 2²³: a float of this size has no fraction bits, so adding a whole number |n| < 2²²
/// to it puts n, in two's complement, in its low mantissa bits, exactly.
const SHIFTER: f32 = 12_582_912.0;

/// The bits of 2^n for a whole number −126 ≤ n ≤ 127 (as after the clamp): `(n as i32 + 127)
/// << 23`, read through [`SHIFTER`] rather than by the saturating `as` conversion, whose
/// per-element NaN and range checks kept a loop of [`exp`] from vectorizing (the CPU trainer
/// spent a quarter of its time there, BENCHMARKS.md "Session 22"). NaN in, NaN out still: the
/// polynomial is NaN then.
#[inline]
fn exponent_bits(n: f32) -> u32 {
    (n + SHIFTER)
        .to_bits()
        .wrapping_sub(SHIFTER.to_bits())
        .wrapping_add(127)
        << 23
}

#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// tanh(x) = 2σ(2x) − 1: one exp, and an absolute error ~1e-7, which is what the outputs need.
#[inline]
pub fn tanh(x: f32) -> f32 {
    2.0 / (1.0 + exp(-2.0 * x)) - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exponent through the shifter is the saturating conversion's, bit for bit, for every
    /// n the clamp lets through, and so is `exp` for every input tried.
    #[test]
    fn the_shifter_is_the_conversion_bit_for_bit() {
        for n in -126..=127 {
            let want = ((n + 127) as u32) << 23;
            assert_eq!(exponent_bits(n as f32), want, "n = {n}");
        }
        let by_cast = |x: f32| exp_by(x, |n| ((n as i32 + 127) as u32) << 23);
        let mut x = -100.0f32;
        while x < 100.0 {
            assert_eq!(exp(x).to_bits(), by_cast(x).to_bits(), "x = {x}");
            x += 0.000_37;
        }
        for x in [
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::MAX,
            f32::MIN,
            0.0,
            -0.0,
            1e-30,
        ] {
            assert_eq!(exp(x).to_bits(), by_cast(x).to_bits(), "x = {x}");
        }
        assert!(exp(f32::NAN).is_nan());
    }

    #[test]
    fn exp_is_within_a_few_ulp_of_the_library() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 87.9 {
            let (got, want) = (exp(x) as f64, (x as f64).exp());
            worst = worst.max(((got - want) / want).abs());
            x += 0.013;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
    }

    #[test]
    fn activations_match_the_library_and_saturate_cleanly() {
        for i in -2000..=2000 {
            let x = i as f32 / 100.0;
            assert!(
                (sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs() < 2e-7,
                "sigmoid {x}"
            );
            assert!((tanh(x) - x.tanh()).abs() < 3e-7, "tanh {x}");
        }
        assert_eq!(sigmoid(1e6), 1.0);
        assert!((0.0..1e-37).contains(&sigmoid(-1e6)));
        assert_eq!(tanh(1e6), 1.0);
        assert_eq!(tanh(-1e6), -1.0);
        // A NaN must come out as NaN, so the node's guard sees it, never as a plausible value.
        assert!(sigmoid(f32::NAN).is_nan());
        assert!(tanh(f32::NAN).is_nan());
    }
}
