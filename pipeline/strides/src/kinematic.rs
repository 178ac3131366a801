//! Heel strikes from kinematics alone, for recordings without foot sensors.
//!
//! The foot-forward method (after Zeni et al., 2008): with thigh and shank of equal length, the
//! ankle's forward position relative to the hip is `sin(hip) + sin(hip + knee)` (hip flexion +,
//! knee = −flexion, so `hip + knee` is the shank's angle). It peaks once per stride, at the end
//! of swing, just before the heel touches down. A strike is put `FOOT_FORWARD_LEAD_S` after each
//! peak: on the real treadmill fixtures (../shared/data/real-gait/) the force-plate strike
//! follows the peak by 44 ± 17 ms. Less precise than a foot sensor, and it depends on how the
//! patient swings; `segment` uses it only when a recording has no foot sensor.

/// Delay from the foot's most forward point to the heel strike.
pub const FOOT_FORWARD_LEAD_S: f64 = 0.040;

/// Heel strike indices from hip and knee angles (rad) sampled at `rate_hz`.
pub fn heel_strikes_from_kinematics(
    hip: &[f64],
    knee: &[f64],
    rate_hz: f64,
    min_stride_s: f64,
) -> Vec<usize> {
    let n = hip.len().min(knee.len());
    if n < 3 {
        return vec![];
    }
    let forward: Vec<f64> = hip
        .iter()
        .zip(knee)
        .map(|(h, k)| h.sin() + (h + k).sin())
        .collect();
    let x = smooth(&forward, (rate_hz * 0.02).round() as usize);
    let half = ((min_stride_s * rate_hz) / 2.0).round().max(1.0) as usize;
    let mut sorted = x.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[n / 2];
    let lead = (FOOT_FORWARD_LEAD_S * rate_hz).round() as usize;
    let mut strikes: Vec<usize> = Vec::new();
    for i in 1..n - 1 {
        let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
        let peak = x[i] > median && x[a..b].iter().all(|&w| w <= x[i]);
        // Plateaus give equal neighbours: keep the first sample of one.
        if peak && strikes.last().is_none_or(|&s| i + lead - s >= half) && i + lead < n {
            strikes.push(i + lead);
        }
    }
    strikes
}

/// Centred moving average over 2·`half` + 1 samples (shorter at the ends).
fn smooth(x: &[f64], half: usize) -> Vec<f64> {
    let mut prefix = Vec::with_capacity(x.len() + 1);
    prefix.push(0.0);
    for &v in x {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v);
    }
    (0..x.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(x.len()));
            (prefix[b] - prefix[a]) / (b - a) as f64
        })
        .collect()
}
