//! Residual lag between the two logs after the time-stamp alignment, by cross-correlation.
//!
//! The signal is the spring of each mirrored joint pair as each exoskeleton computed it
//! (`DesiredInteractionForces / K`): the patient's side is K_p·(θ̃_t − θ_p)/K_p and the
//! therapist's side −K_t·(θ̃_p − θ_t)/K_t, the same mirrored-joint difference seen from both
//! ends, so it peaks at the true alignment whatever the therapist's reaction delay. (Raw
//! mirrored joint angles would peak at the therapist's behavioural lag instead, tens of ms.)

/// Pearson correlation of a and b shifted: pairs (a[i], b_at(i, lag)).
fn corr(a: &[f64], b: &[f64]) -> Option<f64> {
    let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        if x.is_finite() && y.is_finite() {
            n += 1.0;
            sa += x;
            sb += y;
            saa += x * x;
            sbb += y * y;
            sab += x * y;
        }
    }
    if n < 100.0 {
        return None;
    }
    let cov = sab / n - sa / n * sb / n;
    let va = saa / n - (sa / n).powi(2);
    let vb = sbb / n - (sb / n).powi(2);
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct LagEstimate {
    /// Add to the therapist time of each grid point to line the signals up, s.
    pub lag_s: f64,
    pub peak_correlation: f64,
}

/// `pairs`: (patient signal on the grid, closure giving the therapist signal on the grid
/// shifted by a lag). Searches ±`max_lag_s` in `step_s` steps, then refines the peak with a
/// parabola through its neighbours.
pub fn best_lag(
    patient: &[Vec<f64>],
    therapist_at: &dyn Fn(f64) -> Vec<Vec<f64>>,
    max_lag_s: f64,
    step_s: f64,
) -> Option<LagEstimate> {
    let steps = (max_lag_s / step_s).round() as i64;
    let score = |lag: f64| -> Option<f64> {
        let t = therapist_at(lag);
        let cs: Vec<f64> = patient.iter().zip(&t).filter_map(|(p, q)| corr(p, q)).collect();
        (!cs.is_empty()).then(|| cs.iter().sum::<f64>() / cs.len() as f64)
    };
    let scores: Vec<(f64, f64)> = (-steps..=steps)
        .filter_map(|k| score(k as f64 * step_s).map(|s| (k as f64 * step_s, s)))
        .collect();
    let (i, &(lag, peak)) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1 .1.total_cmp(&b.1 .1))?;
    let refined = if i > 0 && i + 1 < scores.len() {
        let (l, c, r) = (scores[i - 1].1, peak, scores[i + 1].1);
        let denom = l - 2.0 * c + r;
        if denom < 0.0 {
            lag + 0.5 * step_s * (l - r) / denom
        } else {
            lag
        }
    } else {
        lag
    };
    Some(LagEstimate {
        lag_s: refined,
        peak_correlation: peak,
    })
}
