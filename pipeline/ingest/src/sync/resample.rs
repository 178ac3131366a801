//! Resampling a stream onto grid times. Continuous signals: linear interpolation between the
//! two neighbouring samples. Codes (greenButton, foot state): the last sample at or before
//! the grid time (what the controller held). A grid time whose neighbours are more than
//! `max_gap_s` apart falls in a gap and gets no value.

/// Where one query time sits between two samples: the index i with t[i] <= q < t[i+1] and the
/// weight of t[i+1], or None if q is outside the samples or in a gap.
pub type Bracket = Option<(usize, f64)>;

/// The [`Bracket`] of each query time (ascending).
pub fn brackets(t: &[f64], queries: impl Iterator<Item = f64>, max_gap_s: f64) -> Vec<Bracket> {
    let mut i = 0usize;
    queries
        .map(|q| {
            if q < t[0] || q > t[t.len() - 1] {
                return None;
            }
            while i + 2 < t.len() && t[i + 1] <= q {
                i += 1;
            }
            let (a, b) = (t[i], t[i + 1]);
            if b - a > max_gap_s {
                return None;
            }
            Some((i, ((q - a) / (b - a)).clamp(0.0, 1.0)))
        })
        .collect()
}

pub fn linear(values: &[f64], at: &[Bracket]) -> Vec<f64> {
    at.iter()
        .map(|b| match b {
            Some((i, w)) => values[*i] * (1.0 - w) + values[*i + 1] * w,
            None => f64::NAN,
        })
        .collect()
}

pub fn hold(values: &[f64], at: &[Bracket]) -> Vec<f64> {
    at.iter()
        .map(|b| match b {
            Some((i, w)) if *w >= 1.0 => values[*i + 1],
            Some((i, _)) => values[*i],
            None => f64::NAN,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_and_respects_gaps() {
        let t = [0.0, 1.0, 2.0, 10.0, 11.0];
        let v = [0.0, 10.0, 20.0, 100.0, 110.0];
        let q = [0.5, 1.5, 5.0, 10.5, 12.0];
        let b = brackets(&t, q.iter().copied(), 2.0);
        let l = linear(&v, &b);
        assert_eq!(&l[..2], &[5.0, 15.0]);
        assert!(l[2].is_nan() && l[4].is_nan());
        assert_eq!(l[3], 105.0);
        assert_eq!(hold(&v, &b)[1], 10.0);
    }
}
