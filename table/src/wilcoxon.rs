//! The Wilcoxon signed-rank test on paired differences (two-sided), as scipy.stats.wilcoxon
//! computes it by default: zero differences are dropped (Wilcoxon's method), ties get average
//! ranks, and the p-value is exact when it can be — the null distribution of W+ when there are
//! no ties or zeros and n <= 50, all 2^n sign flips when there are and n <= 13 — and the normal
//! approximation (tie-corrected, no continuity correction) otherwise. The statistic is
//! min(W+, W-).

use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The exact null distribution of W+ (no ties, no zeros).
    Exact,
    /// Every sign flip of the differences enumerated (ties or zeros, few pairs).
    Permutation,
    /// The normal approximation.
    Normal,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SignedRank {
    /// Pairs with a non-zero difference.
    pub n: usize,
    pub zeros_dropped: usize,
    pub statistic: f64,
    pub p_value: f64,
    pub method: Method,
}

/// Average ranks (1-based) of `v`, and whether any values tie.
fn average_ranks(v: &[f64]) -> (Vec<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut ranks = vec![0.0; v.len()];
    let mut tie_sizes = Vec::new();
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        tie_sizes.push(j - i + 1);
        i = j + 1;
    }
    (ranks, tie_sizes)
}

/// P(W+ <= k) and P(W+ >= k) for n untied ranks: counts of the subsets of 1..=n by rank sum.
fn exact_tails(n: usize, k: i64) -> (f64, f64) {
    let max = n * (n + 1) / 2;
    let mut counts = vec![0f64; max + 1];
    counts[0] = 1.0;
    for r in 1..=n {
        for s in (r..=max).rev() {
            counts[s] += counts[s - r];
        }
    }
    let total = 2f64.powi(n as i32);
    let below: f64 = counts.iter().take((k.max(-1) + 1) as usize).sum();
    let above: f64 = counts.iter().skip(k.max(0) as usize).sum();
    (below / total, above / total)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit, fractional error below
/// 1.2e-7 everywhere): plenty for a p-value, and no special-function crate for one call.
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The test of `diffs` (b - a per pair); `None` when no difference is non-zero or one is not
/// finite.
pub fn signed_rank(diffs: &[f64]) -> Option<SignedRank> {
    if diffs.iter().any(|d| !d.is_finite()) {
        return None;
    }
    let nonzero: Vec<f64> = diffs.iter().copied().filter(|d| *d != 0.0).collect();
    let n = nonzero.len();
    if n == 0 {
        return None;
    }
    let zeros = diffs.len() - n;
    let abs: Vec<f64> = nonzero.iter().map(|d| d.abs()).collect();
    let (ranks, ties) = average_ranks(&abs);
    let w_plus: f64 = nonzero
        .iter()
        .zip(&ranks)
        .filter(|(d, _)| **d > 0.0)
        .map(|(_, r)| r)
        .sum();
    let total = (n * (n + 1)) as f64 / 2.0;
    let statistic = w_plus.min(total - w_plus);
    let has_ties = ties.iter().any(|&t| t > 1);
    let (p_value, method) = if !has_ties && zeros == 0 && n <= 50 {
        // Conservative for a non-integral W+ (cannot happen without ties, kept for symmetry).
        let (_, above) = exact_tails(n, w_plus.floor() as i64);
        let (below, _) = exact_tails(n, w_plus.ceil() as i64);
        ((2.0 * below.min(above)).min(1.0), Method::Exact)
    } else if diffs.len() <= 13 {
        let flips = 1usize << n;
        let tolerance = (f64::EPSILON * 100.0 * w_plus).abs();
        let (mut below, mut above) = (0usize, 0usize);
        for mask in 0..flips {
            let w: f64 = (0..n).filter(|i| mask & (1 << i) != 0).map(|i| ranks[i]).sum();
            below += (w <= w_plus + tolerance) as usize;
            above += (w >= w_plus - tolerance) as usize;
        }
        let p = 2.0 * below.min(above) as f64 / flips as f64;
        (p.min(1.0), Method::Permutation)
    } else {
        let nf = n as f64;
        let tie_term: f64 = ties.iter().map(|&t| (t * t * t - t) as f64).sum();
        let se = ((nf * (nf + 1.0) * (2.0 * nf + 1.0) - tie_term / 2.0) / 24.0).sqrt();
        let z = (w_plus - nf * (nf + 1.0) / 4.0) / se;
        (erfc(z.abs() / std::f64::consts::SQRT_2).min(1.0), Method::Normal)
    };
    Some(SignedRank {
        n,
        zeros_dropped: zeros,
        statistic,
        p_value,
        method,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Expected values from scipy 1.17.1, `scipy.stats.wilcoxon(d)` with its defaults.
    #[test]
    fn matches_scipy() {
        let cases: Vec<(&str, Vec<f64>, f64, f64, Method)> = vec![
            (
                "exact",
                vec![0.31, -0.12, 0.45, 0.27, 0.08, 0.52, -0.05, 0.19],
                4.0,
                0.0546875,
                Method::Exact,
            ),
            (
                "all positive",
                vec![1.0, 2.0, 3.5, 0.5, 4.0],
                0.0,
                0.0625,
                Method::Exact,
            ),
            (
                "ties",
                vec![0.5, -0.5, 1.0, 1.0, 2.0, -0.25, 0.75],
                3.5,
                0.09375,
                Method::Permutation,
            ),
            (
                "zeros",
                vec![0.0, 0.3, -0.1, 0.2, 0.0, 0.4],
                1.0,
                0.25,
                Method::Permutation,
            ),
            (
                "ties, 20 pairs",
                (0..20).map(|i| ((i * 7) % 11 - 4) as f64 * 0.5).collect(),
                67.0,
                0.2580932481894861,
                Method::Normal,
            ),
            (
                "60 pairs",
                (0..60).map(|i| ((i * 13) % 29) as f64 * 0.1 - 1.23).collect(),
                739.0,
                0.19504586237126764,
                Method::Normal,
            ),
        ];
        for (name, d, statistic, p, method) in cases {
            let r = signed_rank(&d).unwrap();
            assert_eq!((r.statistic, r.method), (statistic, method), "{name}: {r:?}");
            assert!(
                (r.p_value - p).abs() < 1e-6,
                "{name}: p {} vs scipy {p}",
                r.p_value
            );
        }
    }

    #[test]
    fn no_test_without_a_non_zero_difference() {
        assert_eq!(signed_rank(&[0.0, 0.0]), None);
        assert_eq!(signed_rank(&[]), None);
        assert_eq!(signed_rank(&[1.0, f64::NAN]), None);
        let one = signed_rank(&[0.0, 2.0]).unwrap();
        assert_eq!((one.n, one.zeros_dropped, one.p_value), (1, 1, 1.0));
    }
}
