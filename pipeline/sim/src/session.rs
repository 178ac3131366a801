//! The plan of one recording session, in true (physical) time τ from the session origin:
//! the two exoskeleton clocks, the greenButton episodes, the stiffness blocks, and for every
//! walking bout the heel-strike events of both patient legs.

use crate::dual::Dual;
use crate::profile::{DyadProfile, LEFT, RIGHT};
use crate::rng::{stream, Rng};
use dyad_formats::corc::days_from_civil;
use serde::Serialize;

/// Exoskeleton A (patient) clock: `t_A = τ − τ_A0`. B (therapist): `t_B = (τ − τ_B0)(1 + drift)`.
/// Hence `t_B = offset_s + (1 + drift)·t_A` with `offset_s = (τ_A0 − τ_B0)(1 + drift)`.
#[derive(Clone, Debug)]
pub struct Clocks {
    pub tau_a0: f64,
    pub tau_b0: f64,
    pub drift: f64,
    /// Length of each log on its own clock, s.
    pub log_len_s: f64,
}

impl Clocks {
    pub fn a_of(&self, tau: f64) -> f64 {
        tau - self.tau_a0
    }
    pub fn b_of(&self, tau: f64) -> f64 {
        (tau - self.tau_b0) * (1.0 + self.drift)
    }
    pub fn tau_of_a(&self, t: f64) -> f64 {
        t + self.tau_a0
    }
    pub fn tau_of_b(&self, t: f64) -> f64 {
        self.tau_b0 + t / (1.0 + self.drift)
    }
    pub fn offset_s(&self) -> f64 {
        (self.tau_a0 - self.tau_b0) * (1.0 + self.drift)
    }
    /// True time at which each log ends.
    pub fn end_a(&self) -> f64 {
        self.tau_of_a(self.log_len_s)
    }
    pub fn end_b(&self) -> f64 {
        self.tau_of_b(self.log_len_s)
    }
}

#[derive(Clone, Debug)]
pub struct Episode {
    /// Intervals during which the operator holds greenButton (a bounced press gives two).
    pub button_on: Vec<(f64, f64)>,
    pub walk_start: f64,
    pub walk_stop: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Block {
    #[serde(skip)]
    pub start: f64,
    /// Patient exoskeleton spring and damper per patient joint.
    pub stiffness_patient_nm_per_rad: [f64; 4],
    pub damping_patient_nms_per_rad: [f64; 4],
    /// Therapist exoskeleton spring and damper per therapist joint.
    pub stiffness_therapist_nm_per_rad: [f64; 4],
    pub damping_therapist_nms_per_rad: [f64; 4],
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AbnormalKind {
    /// Tripping in swing: little knee flexion, a backward hip jerk, a long stride.
    Stumble,
    /// A step cut short: small hip and knee excursions, a short stride.
    AbortedStep,
}

#[derive(Clone, Copy, Debug, Default)]
pub struct StrideMod {
    pub warp_jitter: f64,
    pub abnormal: Option<AbnormalKind>,
}

/// Heel strikes of one leg in one bout, and the phase Φ(τ) through them: a monotone cubic
/// Hermite spline with Φ(event k) = k, so velocity stays continuous across strides.
#[derive(Clone, Debug)]
pub struct LegGait {
    pub events: Vec<f64>,
    slopes: Vec<f64>,
    /// Per stride k (events k → k+1).
    pub mods: Vec<StrideMod>,
}

impl LegGait {
    fn new(events: Vec<f64>, mods: Vec<StrideMod>) -> LegGait {
        let n = events.len();
        let rates: Vec<f64> = events.windows(2).map(|w| 1.0 / (w[1] - w[0])).collect();
        let slopes = (0..n)
            .map(
                |k| match (k.checked_sub(1).and_then(|i| rates.get(i)), rates.get(k)) {
                    (Some(a), Some(b)) => 0.5 * (a + b),
                    (Some(a), None) => *a,
                    (None, Some(b)) => *b,
                    (None, None) => 1.0,
                },
            )
            .collect();
        LegGait { events, slopes, mods }
    }

    /// Φ(τ) with its time derivative, and the stride index ⌊Φ⌋ (−1 before the first event).
    pub fn phase(&self, tau: f64) -> (Dual, i64) {
        let ev = &self.events;
        let last = ev.len() - 1;
        if tau < ev[0] {
            let m = self.slopes[0];
            let v = (tau - ev[0]) * m;
            return (Dual::new(v, m), v.floor() as i64);
        }
        if tau >= ev[last] {
            let m = self.slopes[last];
            let v = last as f64 + (tau - ev[last]) * m;
            return (Dual::new(v, m), v.floor() as i64);
        }
        let k = ev.partition_point(|&e| e <= tau) - 1;
        let h = ev[k + 1] - ev[k];
        let u = (tau - ev[k]) / h;
        let (u2, u3) = (u * u, u * u * u);
        let (m0, m1) = (self.slopes[k] * h, self.slopes[k + 1] * h);
        let v = k as f64 * (2.0 * u3 - 3.0 * u2 + 1.0)
            + m0 * (u3 - 2.0 * u2 + u)
            + (k + 1) as f64 * (-2.0 * u3 + 3.0 * u2)
            + m1 * (u3 - u2);
        let dv = (k as f64 * (6.0 * u2 - 6.0 * u)
            + m0 * (3.0 * u2 - 4.0 * u + 1.0)
            + (k + 1) as f64 * (-6.0 * u2 + 6.0 * u)
            + m1 * (3.0 * u2 - 2.0 * u))
            / h;
        (Dual::new(v.clamp(k as f64, (k + 1) as f64 - 1e-12), dv), k as i64)
    }

    pub fn stride_mod(&self, k: i64) -> StrideMod {
        usize::try_from(k)
            .ok()
            .and_then(|k| self.mods.get(k))
            .copied()
            .unwrap_or_default()
    }
}

#[derive(Clone, Debug)]
pub struct Bout {
    pub start: f64,
    pub stop: f64,
    pub ramp_s: f64,
    pub legs: [LegGait; 2],
}

fn smoothstep(x: f64) -> (f64, f64) {
    let x = x.clamp(0.0, 1.0);
    (x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x))
}

impl Bout {
    pub fn contains(&self, tau: f64) -> bool {
        (self.start..=self.stop).contains(&tau)
    }

    /// Walking envelope: 0 standing, ramps to 1 over `ramp_s` after the start and back to 0
    /// before the stop.
    pub fn envelope(&self, tau: f64) -> Dual {
        if !self.contains(tau) {
            return Dual::constant(0.0);
        }
        let (a, da) = smoothstep((tau - self.start) / self.ramp_s);
        let (b, db) = smoothstep((self.stop - tau) / self.ramp_s);
        Dual::new(a * b, (da * b - a * db) / self.ramp_s)
    }
}

#[derive(Clone, Copy, Debug)]
pub struct FootArtifact {
    pub start: f64,
    pub end: f64,
    /// Reads as contact (a spurious blip in swing) rather than a dropout (bounce).
    pub contact: bool,
}

#[derive(Clone, Debug)]
pub struct SessionPlan {
    pub dyad: u32,
    pub session: u32,
    pub clocks: Clocks,
    /// Wall-clock start of the session origin (τ = 0), seconds since 1970 (UTC, simulated).
    pub wall_origin_s: i64,
    pub episodes: Vec<Episode>,
    pub blocks: Vec<Block>,
    pub bouts: Vec<Bout>,
    /// Foot-sensor artifacts per role (0 patient, 1 therapist) and leg, in true time, sorted.
    pub foot_artifacts: [[Vec<FootArtifact>; 2]; 2],
    /// Mean stride duration in this session, s.
    pub stride_period_s: f64,
    /// Network latency of TimeInteractionSubscription messages: fixed part and mean of the
    /// exponential part, s.
    pub latency_s: (f64, f64),
}

const K_LEVELS: [f64; 5] = [10.0, 20.0, 30.0, 45.0, 60.0];
const K_T_RATIOS: [f64; 4] = [0.25, 0.5, 0.75, 1.0];
const KNEE_K_FACTOR: f64 = 0.7;
const DAMPING_PER_STIFFNESS_S: f64 = 0.05;

impl SessionPlan {
    pub fn draw(seed: u64, profile: &DyadProfile, dyad_rank: u32, session: u32, minutes: f64) -> SessionPlan {
        let dyad = profile.dyad;
        let mut r = Rng::new(seed, &[stream::SESSION_PLAN, dyad as u64, session as u64]);
        let log_len_s = minutes * 60.0;
        let drift = if r.chance(0.25) {
            0.0
        } else {
            r.uniform(-150e-6, 150e-6)
        };
        let clocks = Clocks {
            tau_a0: r.uniform(0.5, 2.5),
            tau_b0: r.uniform(0.5, 2.5),
            drift,
            log_len_s,
        };
        let day = days_from_civil(2024, 3, 4) + 7 * dyad_rank as i64 + 2 * (session as i64 - 1);
        let wall_origin_s = day * 86_400 + (9 * 3600 + (dyad_rank as i64 % 3) * 3600 + r.int(0, 1800) as i64);

        let overlap = (
            clocks.tau_a0.max(clocks.tau_b0),
            clocks.end_a().min(clocks.end_b()),
        );
        let stride_period_s = profile.impairment.stride_period_s * r.uniform(0.95, 1.05);
        let episodes = plan_episodes(&mut r, overlap, log_len_s);
        let bouts = episodes
            .iter()
            .map(|e| plan_bout(&mut r, profile, stride_period_s, e.walk_start, e.walk_stop))
            .collect::<Vec<_>>();
        let blocks = plan_blocks(&mut r, clocks.end_a().max(clocks.end_b()) + 1.0);
        let foot_delay = profile.policy.foot_delay_s;
        let mut foot_artifacts: [[Vec<FootArtifact>; 2]; 2] = Default::default();
        for (role, delay) in [(0usize, 0.0), (1usize, foot_delay)] {
            for leg in [LEFT, RIGHT] {
                // The therapist's leg `leg` follows the patient's mirrored leg.
                let source_leg = if role == 0 { leg } else { 1 - leg };
                let list = &mut foot_artifacts[role][leg];
                for bout in &bouts {
                    let ev = &bout.legs[source_leg].events;
                    for (k, &hs) in ev.iter().enumerate() {
                        let hs = hs + delay;
                        if r.chance(0.35) {
                            let start = hs + r.uniform(0.006, 0.02);
                            list.push(FootArtifact {
                                start,
                                end: start + r.uniform(0.003, 0.009),
                                contact: false,
                            });
                        }
                        if let Some(&next) = ev.get(k + 1) {
                            if r.chance(0.05) {
                                let start = hs + 0.82 * (next - ev[k]);
                                list.push(FootArtifact {
                                    start,
                                    end: start + r.uniform(0.003, 0.007),
                                    contact: true,
                                });
                            }
                        }
                    }
                }
                list.sort_by(|a, b| a.start.total_cmp(&b.start));
            }
        }
        SessionPlan {
            dyad,
            session,
            clocks,
            wall_origin_s,
            episodes,
            blocks,
            bouts,
            foot_artifacts,
            stride_period_s,
            latency_s: (r.uniform(0.0008, 0.0015), r.uniform(0.0005, 0.0015)),
        }
    }

    pub fn bout_at(&self, tau: f64) -> Option<&Bout> {
        self.bouts.iter().find(|b| b.contains(tau))
    }

    pub fn block_at(&self, tau: f64) -> &Block {
        let i = self.blocks.partition_point(|b| b.start <= tau);
        &self.blocks[i.saturating_sub(1)]
    }

    pub fn green_button(&self, tau: f64) -> bool {
        self.episodes
            .iter()
            .any(|e| e.button_on.iter().any(|&(a, b)| (a..b).contains(&tau)))
    }
}

fn plan_episodes(r: &mut Rng, overlap: (f64, f64), log_len_s: f64) -> Vec<Episode> {
    let n = ((log_len_s / 210.0).round() as usize).max(1);
    let pre = r.uniform(6.0, 10.0);
    let post = r.uniform(6.0, 9.0);
    let lead: Vec<f64> = (0..n).map(|_| r.uniform(1.5, 3.0)).collect();
    let tail: Vec<f64> = (0..n).map(|_| r.uniform(1.0, 2.5)).collect();
    let gaps: Vec<f64> = (0..n.saturating_sub(1)).map(|_| r.uniform(10.0, 20.0)).collect();
    let fixed = pre + post + lead.iter().sum::<f64>() + tail.iter().sum::<f64>() + gaps.iter().sum::<f64>();
    let walking = (overlap.1 - overlap.0 - fixed).max(10.0 * n as f64);
    let weights: Vec<f64> = (0..n).map(|_| r.uniform(0.9, 1.1)).collect();
    let wsum: f64 = weights.iter().sum();
    let mut t = overlap.0 + pre;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let press = t;
        let mut button_on = Vec::new();
        let mut on_from = press;
        if r.chance(0.5) {
            // The operator's press bounces: a short hold, a release, then the real press.
            let first_end = press + r.uniform(0.04, 0.15);
            button_on.push((press, first_end));
            on_from = first_end + r.uniform(0.1, 0.4);
        }
        let walk_start = press + lead[i];
        let walk_stop = walk_start + walking * weights[i] / wsum;
        let release = walk_stop + tail[i];
        button_on.push((on_from, release));
        out.push(Episode {
            button_on,
            walk_start,
            walk_stop,
        });
        t = release + gaps.get(i).copied().unwrap_or(0.0);
    }
    out
}

fn plan_blocks(r: &mut Rng, end: f64) -> Vec<Block> {
    let mut blocks: Vec<Block> = Vec::new();
    let mut start = 0.0;
    let mut last = (usize::MAX, usize::MAX);
    while start < end {
        let mut pick = last;
        while pick == last {
            pick = (
                r.int(0, K_LEVELS.len() as u64 - 1) as usize,
                r.int(0, K_T_RATIOS.len() as u64 - 1) as usize,
            );
        }
        last = pick;
        let level = K_LEVELS[pick.0];
        let kp = [level, level * KNEE_K_FACTOR, level, level * KNEE_K_FACTOR];
        let kt = kp.map(|k| k * K_T_RATIOS[pick.1]);
        let damp = |k: [f64; 4]| k.map(|k| (k * DAMPING_PER_STIFFNESS_S * 1000.0).round() / 1000.0);
        blocks.push(Block {
            start,
            stiffness_patient_nm_per_rad: kp,
            damping_patient_nms_per_rad: damp(kp),
            stiffness_therapist_nm_per_rad: kt,
            damping_therapist_nms_per_rad: damp(kt),
        });
        start += r.uniform(45.0, 120.0);
    }
    blocks
}

fn plan_bout(r: &mut Rng, profile: &DyadProfile, period: f64, start: f64, stop_target: f64) -> Bout {
    let imp = &profile.impairment;
    // Steps alternate L→R, R→L; event i is a left heel strike for even i.
    let first = start + 0.4 * period;
    let mut steps = Vec::new();
    let mut t = first;
    let mut x = 0.0;
    while t < stop_target - 0.5 * period {
        x = 0.6 * x + 0.8 * r.normal();
        let stride = period * (1.0 + imp.stride_cv * x);
        for frac in [0.5 + imp.step_asymmetry, 0.5 - imp.step_asymmetry] {
            steps.push(stride * frac);
            t += stride * frac;
        }
    }
    // Abnormal strides: the stride of a leg starting at event i covers steps i and i+1.
    let mut abnormal: Vec<Option<AbnormalKind>> = vec![None; steps.len() + 1];
    let mut i = 4;
    while i + 5 < steps.len() {
        let leg = i % 2;
        if r.chance(imp.abnormal_stride_probability * if imp.legs[leg].paretic { 1.5 } else { 0.5 }) {
            let kind = if r.chance(0.5) {
                AbnormalKind::Stumble
            } else {
                AbnormalKind::AbortedStep
            };
            let factor = if kind == AbnormalKind::Stumble { 1.3 } else { 0.7 };
            steps[i] *= factor;
            steps[i + 1] *= factor;
            abnormal[i] = Some(kind);
            i += 4;
        } else {
            i += 1;
        }
    }
    let mut events = vec![first];
    for s in &steps {
        events.push(events.last().unwrap() + s);
    }
    // Stop on a left heel strike (even index): the right foot is then in mid stance.
    let mut n = events.len();
    if n % 2 == 0 {
        n -= 1;
    }
    events.truncate(n);
    let stop = events[n - 1];
    let mut legs = [Vec::new(), Vec::new()];
    let mut mods = [Vec::new(), Vec::new()];
    for (i, &e) in events.iter().enumerate() {
        legs[i % 2].push(e);
        let sd = imp.legs[i % 2].timing_warp_sd;
        mods[i % 2].push(StrideMod {
            warp_jitter: r.gauss(0.0, sd).clamp(-0.35, 0.35),
            abnormal: abnormal[i],
        });
    }
    let [ml, mr] = mods;
    let [el, er] = legs;
    Bout {
        start,
        stop,
        ramp_s: 1.5 * period,
        legs: [LegGait::new(el, ml), LegGait::new(er, mr)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_hits_each_event_and_is_monotone() {
        let profile = DyadProfile::draw(7, 1, 0.5, None);
        let plan = SessionPlan::draw(7, &profile, 0, 1, 2.0);
        let leg = &plan.bouts[0].legs[0];
        for (k, &e) in leg.events.iter().enumerate() {
            assert!((leg.phase(e).0.v - k as f64).abs() < 1e-9);
        }
        let mut prev = f64::MIN;
        let (a, b) = (leg.events[0] - 1.0, *leg.events.last().unwrap());
        for i in 0..20_000 {
            let (p, _) = leg.phase(a + (b - a) * i as f64 / 20_000.0);
            assert!(p.v >= prev && p.d > 0.0);
            prev = p.v;
        }
    }

    #[test]
    fn clocks_map_both_ways() {
        let c = Clocks {
            tau_a0: 1.0,
            tau_b0: 2.5,
            drift: 100e-6,
            log_len_s: 60.0,
        };
        let tau = 30.0;
        let (ta, tb) = (c.a_of(tau), c.b_of(tau));
        assert!((tb - (c.offset_s() + (1.0 + c.drift) * ta)).abs() < 1e-12);
        assert!((c.tau_of_b(tb) - tau).abs() < 1e-12);
    }
}
