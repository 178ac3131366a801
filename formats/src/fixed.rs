//! Fixed-point decimal formatting. The CSV writer prints every value with a fixed number of
//! decimals per column; [`quantize`] gives the `f64` that parsing that text returns, which is
//! what the MCAP writer stores, so both outputs of one simulation hold identical numbers.

const POW10: [f64; 10] = [1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9];

/// The value a reader gets back after `value` is printed with `decimals` decimals.
///
/// `round(v * 10^d) / 10^d` is the closest double to the printed decimal because the division
/// is correctly rounded and both operands are exact (|scaled| < 2^53).
pub fn quantize(value: f64, decimals: usize) -> f64 {
    (value * POW10[decimals]).round() / POW10[decimals]
}

/// Appends `value` printed with exactly `decimals` decimals (no exponent, `-` only when the
/// printed value is non-zero). Non-finite values are written as `nan`/`inf`/`-inf`.
pub fn push_fixed(out: &mut Vec<u8>, value: f64, decimals: usize) {
    if !value.is_finite() {
        out.extend_from_slice(if value.is_nan() {
            b"nan"
        } else if value > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
        return;
    }
    let scaled = (value * POW10[decimals]).round();
    if scaled.abs() >= 9.0e15 {
        // Too large for exact integer formatting; never happens for physical signals.
        out.extend_from_slice(format!("{value:.decimals$}").as_bytes());
        return;
    }
    let scaled = scaled as i64;
    if scaled < 0 {
        out.push(b'-');
    }
    let mut magnitude = scaled.unsigned_abs();
    let mut digits = [0u8; 24];
    let mut n = 0;
    while magnitude > 0 || n <= decimals {
        digits[n] = b'0' + (magnitude % 10) as u8;
        magnitude /= 10;
        n += 1;
    }
    for i in (0..n).rev() {
        out.push(digits[i]);
        if i == decimals && decimals > 0 {
            out.push(b'.');
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fmt(v: f64, d: usize) -> String {
        let mut out = Vec::new();
        push_fixed(&mut out, v, d);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn prints_like_format_macro() {
        for &(v, d) in &[
            (0.0, 6),
            (1.5, 2),
            (-0.25, 3),
            (123.456789, 4),
            (-7.0, 0),
            (0.0000004, 6),
        ] {
            assert_eq!(
                fmt(v, d),
                format!("{:.*}", d, quantize(v, d)).replace("-0.000000", "0.000000")
            );
        }
        assert_eq!(fmt(-0.0000004, 6), "0.000000");
        assert_eq!(fmt(-1.0000004, 6), "-1.000000");
        assert_eq!(fmt(12.0, 0), "12");
    }

    #[test]
    fn quantized_value_equals_parsed_text() {
        let mut x = 0.123_456_789_f64;
        for _ in 0..10_000 {
            x = (x * 3.7 + 0.91).fract() * 4.0 - 2.0;
            for d in [2, 4, 6] {
                let parsed: f64 = fmt(x, d).parse().unwrap();
                assert_eq!(parsed, quantize(x, d), "x={x} d={d}");
            }
        }
    }
}
