//! Heel strikes from a foot sensor: a contact signal (foot-plate state, or a force with
//! hysteresis), cleaned of contact bounce and spurious touches by minimum contact and swing
//! times, then every swing-to-contact edge is a heel strike.

/// `true` where the foot is on the ground, from CORC foot states (0 swing, 1 heel, 2 flat, 3 toe).
pub fn contact_from_states(states: &[u8]) -> Vec<bool> {
    states.iter().map(|&s| s != 0).collect()
}

/// `true` where the foot is on the ground, from a vertical force (any unit and offset):
/// contact starts above 5 % of the force range and ends below 2.5 %, so noise around one
/// threshold does not flicker. The range is the 2nd..98th percentile, robust to spikes. Low
/// thresholds because a heel strike is the first rise of the force (force-plate events are
/// marked at ≈ 20–30 N of a 600 N range); a higher one lags by a sample or two per 100 N.
pub fn contact_from_force(force: &[f64]) -> Vec<bool> {
    let mut sorted: Vec<f64> = force.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return vec![false; force.len()];
    }
    sorted.sort_by(f64::total_cmp);
    let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
    let (lo, hi) = (q(0.02), q(0.98));
    let (on, off) = (lo + 0.05 * (hi - lo), lo + 0.025 * (hi - lo));
    let mut state = false;
    force
        .iter()
        .map(|&f| {
            if state && f < off {
                state = false;
            } else if !state && f > on {
                state = true;
            }
            state
        })
        .collect()
}

/// Runs of equal values: (value, first index, length).
fn runs(x: &[bool]) -> Vec<(bool, usize, usize)> {
    let mut out: Vec<(bool, usize, usize)> = Vec::new();
    for (i, &v) in x.iter().enumerate() {
        match out.last_mut() {
            Some((w, _, n)) if *w == v => *n += 1,
            _ => out.push((v, i, 1)),
        }
    }
    out
}

fn merge(r: Vec<(bool, usize, usize)>) -> Vec<(bool, usize, usize)> {
    let mut out: Vec<(bool, usize, usize)> = Vec::with_capacity(r.len());
    for run in r {
        match out.last_mut() {
            Some(last) if last.0 == run.0 => last.2 += run.2,
            _ => out.push(run),
        }
    }
    out
}

/// Indices of heel strikes: the first sample of each contact that lasts at least
/// `min_contact` samples and follows a swing of at least `min_swing` samples. Shorter swings
/// inside a contact (bounce) join the contact, so the strike stays at the first touch; shorter
/// contacts inside a swing (a touch of the toe, a sensor spike) join the swing. The first
/// contact of the signal counts only if a full swing was seen before it.
pub fn heel_strikes(contact: &[bool], min_contact: usize, min_swing: usize) -> Vec<usize> {
    let mut r = runs(contact);
    // Interior short swings are bounce; a leading swing is kept whatever its length.
    for k in 1..r.len() {
        if !r[k].0 && r[k].2 < min_swing && k + 1 < r.len() {
            r[k].0 = true;
        }
    }
    r = merge(r);
    for k in 0..r.len() {
        if r[k].0 && r[k].2 < min_contact && k + 1 < r.len() {
            r[k].0 = false;
        }
    }
    r = merge(r);
    r.windows(2)
        .filter(|w| !w[0].0 && w[0].2 >= min_swing && w[1].0 && w[1].2 >= min_contact)
        .map(|w| w[1].1)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(parts: &[(bool, usize)]) -> Vec<bool> {
        parts
            .iter()
            .flat_map(|&(v, n)| std::iter::repeat_n(v, n))
            .collect()
    }

    #[test]
    fn bounce_after_the_strike_keeps_the_first_touch() {
        // swing, touch 3, bounce off 2, contact 200, swing 150, contact 100
        let x = signal(&[
            (false, 120),
            (true, 3),
            (false, 2),
            (true, 200),
            (false, 150),
            (true, 100),
        ]);
        assert_eq!(heel_strikes(&x, 30, 30), vec![120, 475]);
    }

    #[test]
    fn a_spurious_touch_in_swing_is_not_a_strike() {
        let x = signal(&[
            (false, 100),
            (true, 200),
            (false, 60),
            (true, 2),
            (false, 80),
            (true, 200),
        ]);
        assert_eq!(heel_strikes(&x, 30, 30), vec![100, 442]);
    }

    #[test]
    fn a_recording_starting_in_stance_has_no_strike_at_sample_zero() {
        let x = signal(&[(true, 100), (false, 150), (true, 200)]);
        assert_eq!(heel_strikes(&x, 30, 30), vec![250]);
    }

    #[test]
    fn force_hysteresis_ignores_noise_at_the_threshold() {
        let mut f = vec![-30.0; 50];
        f.extend((0..100).map(|i| 700.0 * (std::f64::consts::PI * i as f64 / 100.0).sin() - 30.0));
        f.extend(vec![-30.0; 50]);
        f[20] = 90.0; // a spike in swing, shorter than a contact
        let c = contact_from_force(&f);
        let hs = heel_strikes(&c, 10, 10);
        assert_eq!(hs.len(), 1);
        assert!((50..60).contains(&hs[0]), "{hs:?}");
    }
}
