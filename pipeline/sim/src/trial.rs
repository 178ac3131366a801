//! What a closed-loop trial did to the patient (issue 22): the patient's gait against the
//! reference trial's (the human therapist's, same session and intent), by gait phase; the
//! knee's peak flexion in swing and the hip's range per stride; step-time symmetry from the
//! kinematics; the interaction torque; and whether the trial stayed bounded and how fast it
//! settled after each stiffness change.

use crate::physics::{leg_state, Grid, GRID_HZ};
use crate::profile::{mirrored, DyadProfile, HIP, KNEE, TEMPLATE_TOE_OFF};
use crate::session::SessionPlan;
use serde::{Deserialize, Serialize};

/// Gait-phase bins of the by-phase rMSE.
pub const PHASE_BINS: usize = 10;
/// Gait-cycle bins of the joint-angle curves (2 % of the cycle each).
pub const CYCLE_BINS: usize = 50;
/// A joint beyond this many degrees from standing means the trial diverged.
pub const BOUND_DEG: f64 = 120.0;
/// The window of the gait deviation's RMS that the settling time reads, s: two strides or so,
/// so the gait's own rise and fall within a stride averages out.
const SETTLE_WINDOW_S: f64 = 2.5;
/// How close to its steady level the moving RMS must stay to count as settled.
const SETTLE_BAND: f64 = 0.25;
/// A gait deviation this small (deg RMS) is settled at any level: two human trials agree to it.
const SETTLED_DEG: f64 = 0.1;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialMetrics {
    /// Patient joints (CORC order: left hip, left knee, right hip, right knee) against the
    /// reference trial, over walking time, deg.
    pub gait_rmse_deg: [f64; 4],
    /// The same per gait-phase bin of each joint's leg (heel strike at 0), deg.
    pub gait_rmse_by_phase_deg: Vec<[f64; 4]>,
    /// Each joint's angle over its leg's gait cycle ([`CYCLE_BINS`] bins from heel strike):
    /// mean and standard deviation over the walking strides, deg.
    pub cycle_mean_deg: Vec<[f64; 4]>,
    pub cycle_sd_deg: Vec<[f64; 4]>,
    /// Per leg (left, right), mean over strides: the knee's peak flexion in swing (positive
    /// degrees of flexion) and the hip's range of motion, deg.
    pub peak_knee_flexion_deg: [f64; 2],
    pub hip_rom_deg: [f64; 2],
    /// Shorter over longer of the mean left→right and right→left step times, from each hip's
    /// flexion peaks (1 is symmetric).
    pub step_symmetry: f64,
    /// Interaction torque K·(anchor − q) + B·(anchor' − q') per patient joint, over the
    /// trial: RMS and largest magnitude, N·m.
    pub torque_rms_nm: [f64; 4],
    pub torque_peak_nm: [f64; 4],
    /// The anchor's range per therapist joint over the trial, rad (what the other side
    /// commanded; the patient's own position where no spring is rendered).
    pub anchor_min_rad: [f64; 4],
    pub anchor_max_rad: [f64; 4],
    /// Every joint stayed finite and within [`BOUND_DEG`] of standing.
    pub bounded: bool,
    pub max_abs_deg: f64,
    /// Stability after a stiffness change: mean over the changes of the time until the gait
    /// deviation's RMS over the next 2.5 s is within 25 % above the block's steady level (its
    /// median over the block's second half), or under 0.1 deg, s.
    pub settling_s: f64,
}

/// The metrics of trial `grid` against `reference`, both of `plan`.
pub fn trial_metrics(
    profile: &DyadProfile,
    plan: &SessionPlan,
    grid: &Grid,
    reference: &Grid,
) -> TrialMetrics {
    let n = grid.points.len().min(reference.points.len());
    let deg = f64::to_degrees;
    let mut sq = [0.0; 4];
    let mut count = 0usize;
    let mut by_phase = vec![([0.0; 4], 0usize); PHASE_BINS];
    // Per cycle bin and joint: count, sum, sum of squares of the angle (deg).
    let mut cycle = vec![[(0.0f64, 0.0f64, 0.0f64); 4]; CYCLE_BINS];
    let mut strides: [Vec<Stride>; 2] = [Vec::new(), Vec::new()];
    let mut current: [Option<Stride>; 2] = [None, None];
    let (mut torque_sq, mut torque_peak) = ([0.0; 4], [0.0f64; 4]);
    let mut max_abs = 0.0f64;
    let mut finite = true;
    // Per grid step the squared gait deviation from the reference, mean over joints, deg².
    let mut deviation_sq = Vec::with_capacity(n);
    let (mut anchor_min, mut anchor_max) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
    for j in 0..n {
        let tau = j as f64 / GRID_HZ;
        let (g, r) = (&grid.points[j], &reference.points[j]);
        let block = plan.block_at(tau);
        let mut dev = 0.0;
        for p in 0..4 {
            let q = mirrored(p);
            let t = block.stiffness_patient_nm_per_rad[p] * (g.therapist[q].v - g.patient[p].v)
                + block.damping_patient_nms_per_rad[p] * (g.therapist[q].d - g.patient[p].d);
            anchor_min[q] = anchor_min[q].min(g.therapist[q].v);
            anchor_max[q] = anchor_max[q].max(g.therapist[q].v);
            torque_sq[p] += t * t;
            torque_peak[p] = torque_peak[p].max(t.abs());
            dev += deg(g.patient[p].v - r.patient[p].v).powi(2);
            let standing = profile.impairment.standing_rad[p % 2];
            finite &= g.patient[p].v.is_finite() && t.is_finite();
            max_abs = max_abs.max(deg((g.patient[p].v - standing).abs()));
        }
        deviation_sq.push(dev / 4.0);
        for leg in 0..2 {
            let s = leg_state(plan, profile, leg, tau);
            if !s.walking || s.envelope.v < 0.99 {
                current[leg] = None;
                continue;
            }
            let psi = s.psi.v.rem_euclid(1.0);
            let bin = ((psi * PHASE_BINS as f64) as usize).min(PHASE_BINS - 1);
            let cbin = ((psi * CYCLE_BINS as f64) as usize).min(CYCLE_BINS - 1);
            for p in [2 * leg, 2 * leg + 1] {
                let angle = deg(g.patient[p].v);
                let c = &mut cycle[cbin][p];
                *c = (c.0 + 1.0, c.1 + angle, c.2 + angle * angle);
                let e = deg(g.patient[p].v - r.patient[p].v);
                sq[p] += e * e;
                by_phase[bin].0[p] += e * e;
            }
            by_phase[bin].1 += 1;
            if leg == 0 {
                count += 1;
            }
            let (hip, knee) = (deg(g.patient[2 * leg + HIP].v), deg(g.patient[2 * leg + KNEE].v));
            let k = s.cycle.v.floor() as i64;
            let c = match &mut current[leg] {
                Some(c) if c.index == k => c,
                c => {
                    strides[leg].extend(c.take());
                    c.insert(Stride::new(k, hip, tau))
                }
            };
            c.add(hip, knee, tau, psi >= TEMPLATE_TOE_OFF);
        }
    }
    let rmse = |s: f64, n: usize| if n == 0 { 0.0 } else { (s / n as f64).sqrt() };
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let knee: Vec<Vec<f64>> = strides
        .iter()
        .map(|s| {
            s.iter()
                .map(|x| x.knee_flexion)
                .filter(|k| *k > f64::MIN)
                .collect()
        })
        .collect();
    let hip: Vec<Vec<f64>> = strides
        .iter()
        .map(|s| s.iter().map(|x| x.hip_max - x.hip_min).collect())
        .collect();
    let hip_peaks = [0, 1].map(|leg| strides[leg].iter().map(|x| x.hip_peak_at).collect::<Vec<f64>>());
    TrialMetrics {
        gait_rmse_deg: sq.map(|s| rmse(s, count)),
        gait_rmse_by_phase_deg: by_phase.iter().map(|(s, n)| s.map(|s| rmse(s, *n))).collect(),
        cycle_mean_deg: cycle
            .iter()
            .map(|b| b.map(|(n, s, _)| if n > 0.0 { s / n } else { f64::NAN }))
            .collect(),
        cycle_sd_deg: cycle
            .iter()
            .map(|b| {
                b.map(|(n, s, q)| {
                    if n > 1.0 {
                        ((q - s * s / n) / (n - 1.0)).max(0.0).sqrt()
                    } else {
                        f64::NAN
                    }
                })
            })
            .collect(),
        peak_knee_flexion_deg: [mean(&knee[0]), mean(&knee[1])],
        hip_rom_deg: [mean(&hip[0]), mean(&hip[1])],
        step_symmetry: step_symmetry(&hip_peaks),
        torque_rms_nm: torque_sq.map(|s| rmse(s, n)),
        torque_peak_nm: torque_peak,
        anchor_min_rad: anchor_min,
        anchor_max_rad: anchor_max,
        bounded: finite && max_abs <= BOUND_DEG,
        max_abs_deg: max_abs,
        settling_s: settling_s(
            &plan.blocks.iter().map(|b| b.start).collect::<Vec<_>>(),
            &deviation_sq,
        ),
    }
}

/// One stride of one leg, as walked: its index (the leg's heel strikes count them), the knee's
/// peak flexion in swing, the hip's extremes and when it flexed most.
struct Stride {
    index: i64,
    knee_flexion: f64,
    hip_max: f64,
    hip_min: f64,
    hip_peak_at: f64,
}

impl Stride {
    fn new(index: i64, hip: f64, tau: f64) -> Stride {
        Stride {
            index,
            knee_flexion: f64::MIN,
            hip_max: hip,
            hip_min: hip,
            hip_peak_at: tau,
        }
    }

    fn add(&mut self, hip: f64, knee: f64, tau: f64, swing: bool) {
        if swing {
            // Knee flexion is negative in the X2 convention.
            self.knee_flexion = self.knee_flexion.max(-knee);
        }
        if hip > self.hip_max {
            self.hip_max = hip;
            self.hip_peak_at = tau;
        }
        self.hip_min = self.hip_min.min(hip);
    }
}

/// Shorter over longer mean step time, left→right against right→left hip-flexion peaks.
fn step_symmetry(peaks: &[Vec<f64>; 2]) -> f64 {
    let mut steps = [Vec::new(), Vec::new()];
    for (from, to) in [(0usize, 1usize), (1, 0)] {
        for &t in &peaks[from] {
            let next = peaks[to].partition_point(|&u| u <= t);
            if let Some(&u) = peaks[to].get(next) {
                // A step is under one stride; longer gaps span a pause in walking.
                if u - t < 2.0 {
                    steps[from].push(u - t);
                }
            }
        }
    }
    let m: Vec<f64> = steps
        .iter()
        .map(|s| {
            if s.is_empty() {
                f64::NAN
            } else {
                s.iter().sum::<f64>() / s.len() as f64
            }
        })
        .collect();
    let s = m[0].min(m[1]) / m[0].max(m[1]);
    if s.is_finite() {
        s
    } else {
        0.0
    }
}

/// Mean settling time after each stiffness change; 0 with none: how long from the change until
/// the gait deviation over the next [`SETTLE_WINDOW_S`] is down to the block's steady level
/// (its median over the block's second half) within [`SETTLE_BAND`], or under [`SETTLED_DEG`].
/// A transient measure: a deviation that is at its steady level right after the change
/// settles at 0 s however much it fluctuates with the strides later.
fn settling_s(block_starts_s: &[f64], deviation_sq: &[f64]) -> f64 {
    let w = (SETTLE_WINDOW_S * GRID_HZ) as usize;
    let mut prefix = Vec::with_capacity(deviation_sq.len() + 1);
    prefix.push(0.0);
    for v in deviation_sq {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v);
    }
    // RMS over the window starting at grid step i.
    let ahead = |i: usize| ((prefix[i + w] - prefix[i]).max(0.0) / w as f64).sqrt();
    let mut times = Vec::new();
    for (k, block_s) in block_starts_s.iter().enumerate().skip(1) {
        let start = (block_s * GRID_HZ) as usize;
        let end = block_starts_s
            .get(k + 1)
            .map_or(deviation_sq.len(), |b| (b * GRID_HZ) as usize)
            .min(deviation_sq.len());
        if end <= start + 2 * w {
            continue;
        }
        let mut late: Vec<f64> = ((start + end) / 2..end - w).map(ahead).collect();
        late.sort_by(f64::total_cmp);
        let level = late[late.len() / 2];
        let settled = (start..(start + end) / 2)
            .find(|&i| {
                let d = ahead(i);
                d <= SETTLED_DEG || d <= (1.0 + SETTLE_BAND) * level
            })
            .unwrap_or((start + end) / 2);
        times.push((settled - start) as f64 / GRID_HZ);
    }
    if times.is_empty() {
        0.0
    } else {
        times.iter().sum::<f64>() / times.len() as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deviation (deg) that fluctuates with 1.1 s strides around `level` after each change,
    /// plus `transient` deg decaying with time constant `tau_s` from the change.
    fn deviation(starts: &[f64], end_s: f64, level: f64, transient: f64, tau_s: f64) -> Vec<f64> {
        (0..(end_s * GRID_HZ) as usize)
            .map(|i| {
                let t = i as f64 / GRID_HZ;
                let since = t - starts.iter().rev().find(|s| **s <= t).copied().unwrap_or(0.0);
                let stride = 1.0 + 0.5 * (t * std::f64::consts::TAU / 1.1).sin();
                let d = level * stride + transient * (-since / tau_s).exp();
                d * d
            })
            .collect()
    }

    #[test]
    fn settling_reads_the_transient_not_the_strides() {
        let starts = [0.0, 40.0, 80.0];
        // No transient: settled at once, however the strides make it fluctuate.
        assert_eq!(
            settling_s(&starts, &deviation(&starts, 120.0, 1.0, 0.0, 1.0)),
            0.0
        );
        // A 3 deg excess decaying over 2 s: above 1.25x the level until the excess over the
        // next 2.5 s is small, a few seconds after each change.
        let t = settling_s(&starts, &deviation(&starts, 120.0, 1.0, 3.0, 2.0));
        assert!((2.0..8.0).contains(&t), "{t} s");
        // Longer transients settle later.
        let slower = settling_s(&starts, &deviation(&starts, 120.0, 1.0, 3.0, 4.0));
        assert!(slower > t + 2.0, "{slower} s against {t} s");
        // Tiny deviations are settled whatever their shape.
        assert_eq!(
            settling_s(&starts, &deviation(&starts, 120.0, 0.01, 0.05, 2.0)),
            0.0
        );
    }
}
