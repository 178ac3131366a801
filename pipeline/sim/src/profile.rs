//! Who is in a dyad: the patient's impairment and the therapist's policy towards that patient.
//! Drawn once per dyad from the dyad's own random stream and written to `truth.json`.

use crate::normative::Curve;
use crate::rng::{stream, Rng};
use serde::Serialize;

pub const LEFT: usize = 0;
pub const RIGHT: usize = 1;
pub const HIP: usize = 0;
pub const KNEE: usize = 1;

/// Template stance phase (ψ) at which the foot leaves the plate; the fixtures load each belt
/// 65–73 % of the time, GAIT_FACTS says ≈ 60 % for normal speeds.
pub const TEMPLATE_TOE_OFF: f64 = 0.62;

pub fn leg_name(leg: usize) -> &'static str {
    ["left", "right"][leg]
}

/// Index of (leg, joint) in CORC numbering minus one: 0 left hip, 1 left knee, 2 right hip, 3 right knee.
pub fn joint_index(leg: usize, joint: usize) -> usize {
    2 * leg + joint
}

/// The therapist's joint coupled to a patient joint: legs are mirrored (1↔3, 2↔4).
pub fn mirrored(index: usize) -> usize {
    (index + 2) % 4
}

#[derive(Clone, Debug, Serialize)]
pub struct LegImpairment {
    pub leg: &'static str,
    pub paretic: bool,
    /// Knee flexion scaled about full extension by this gain (1 = normal).
    pub knee_flexion_gain: f64,
    /// Hip range scaled about its mean by this gain.
    pub hip_range_gain: f64,
    /// Hip mean shifted by this much (positive = less extension), rad.
    pub hip_shift_rad: f64,
    /// Phase-warp coefficient b in ψ = φ − b·sin(2πφ)/2π (positive shortens stance).
    pub stance_warp: f64,
    /// Fraction of the stride with the foot on the plate (from the warp).
    pub stance_fraction: f64,
    /// Standard deviation of the smooth stride-to-stride amplitude modulation (fraction).
    pub amplitude_sd: f64,
    /// Standard deviation of the per-stride swing-timing warp.
    pub timing_warp_sd: f64,
    /// Joint impedance of the patient's leg (hip, knee) against the virtual spring, Nm/rad.
    pub impedance_nm_per_rad: [f64; 2],
    /// The leg's usual (hip, knee) curves over the template phase ψ.
    #[serde(skip)]
    pub curves: [Curve; 2],
}

#[derive(Clone, Debug, Serialize)]
pub struct Impairment {
    pub paretic_side: &'static str,
    /// 0 (mild) .. 1 (severe).
    pub severity: f64,
    /// Mean stride duration at the start of the first session, s.
    pub stride_period_s: f64,
    /// Stride-to-stride coefficient of variation of the stride duration.
    pub stride_cv: f64,
    /// Step timing asymmetry: left→right step lasts (0.5 + a)·stride.
    pub step_asymmetry: f64,
    /// Probability that a stride of a leg is abnormal (stumble or aborted step).
    pub abnormal_stride_probability: f64,
    /// Standing posture (hip, knee), rad.
    pub standing_rad: [f64; 2],
    /// Backpack (trunk) forward lean, rad.
    pub trunk_lean_rad: f64,
    pub legs: [LegImpairment; 2],
}

/// The therapist's known policy for one therapist joint.
#[derive(Clone, Debug, Serialize)]
pub struct JointPolicy {
    /// Therapist joint, CORC numbering 1..4 in the therapist's own exoskeleton.
    pub therapist_joint: usize,
    /// Patient joint it is coupled to (mirrored), 1..4.
    pub patient_joint: usize,
    pub name: String,
    /// Reaction delay d: the policy reads the patient at t − d.
    pub delay_s: f64,
    /// Gain a on the coupled patient joint's deviation from its usual stride at t − d.
    pub follow_gain: f64,
    /// Gain x on the deviation of the other joint of the same patient leg at t − d.
    pub cross_gain: f64,
    /// Overcompensation γ: the therapist's target curve is normative + γ·(normative − patient).
    pub overcompensation: f64,
    pub offset_rad: f64,
    /// Therapist joint impedance against the virtual spring, Nm/rad.
    pub impedance_nm_per_rad: f64,
    /// Smooth noise: standard deviation of position (rad) and its derivative (rad/s).
    pub noise_sd_rad: f64,
    pub noise_sd_rad_s: f64,
    /// Corner frequency ω of the critically damped noise filter, rad/s.
    pub noise_omega_rad_s: f64,
    #[serde(skip)]
    pub curve: Curve,
}

#[derive(Clone, Debug, Serialize)]
pub struct Policy {
    /// The formula, in words, for readers of truth.json.
    pub formula: &'static str,
    pub standing_rad: [f64; 2],
    /// Therapist foot-contact delay behind the patient's mirrored leg, s.
    pub foot_delay_s: f64,
    /// Velocity sensor noise (white) on both exoskeletons, rad/s.
    pub velocity_sensor_noise_rad_s: f64,
    pub joints: Vec<JointPolicy>,
}

#[derive(Clone, Debug, Serialize)]
pub struct DyadProfile {
    pub dyad: u32,
    pub impairment: Impairment,
    pub policy: Policy,
}

pub const POLICY_FORMULA: &str = "P_j(t) = S_t + e(t-d_j)*(N_j(psi(t-d_j)) - S_t) + a_j*dev_m(t-d_j) + x_j*dev_o(t-d_j) + c_j, \
     dev(t) = q_p(t) - [S_p + e(t)*(T_p(psi(t)) - S_p)] for the coupled patient joint m and the other joint o of that leg; \
     recorded therapist = (1-beta)*P_j + beta*q_p + noise_j, beta = K_t/(impedance_t + K_t); \
     patient q_p = (1-alpha)*I_p + alpha*therapist_noiseless, alpha = K_p/(impedance_p + K_p); \
     N_j = normative + gamma_j*(normative - T_p); T_p the patient's usual curve for the mirrored joint, \
     psi the patient's gait phase of that leg, e the walking envelope, S standing posture";

/// One severity stratum per dyad: stratum i of n is (π(i) + 0.5)/n for a seeded permutation π.
pub fn severity_strata(seed: u64, n: usize) -> Vec<f64> {
    let mut r = Rng::new(seed, &[stream::DYAD, u64::MAX]);
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, r.int(0, i as u64) as usize);
    }
    order.into_iter().map(|k| (k as f64 + 0.5) / n as f64).collect()
}

/// ψ-phase at which a stance with warp `b` ends: solves φ − b·sin(2πφ)/2π = TEMPLATE_TOE_OFF.
pub fn stance_fraction(b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid: f64 = 0.5 * (lo + hi);
        let psi = mid - b * (std::f64::consts::TAU * mid).sin() / std::f64::consts::TAU;
        if psi < TEMPLATE_TOE_OFF {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// What makes a therapist the same person whoever the patient: per therapist joint the
/// reaction delay and the motor noise (its size and corner frequency), and the foot-contact
/// delay (joint impedance is the same for every therapist already). The paper's eight dyads
/// share one therapist.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Therapist {
    pub delay_s: [f64; 4],
    pub noise_sd_rad: [f64; 4],
    pub noise_omega_rad_s: [f64; 4],
    pub foot_delay_s: f64,
}

impl Therapist {
    /// The one therapist of a cohort, from its own random stream, in the ranges a dyad's
    /// therapist is drawn from.
    pub fn draw(seed: u64) -> Therapist {
        let mut r = Rng::new(seed, &[stream::THERAPIST]);
        let mut joint = |_| {
            let delay = (r.uniform(0.05, 0.11) * 1000.0).round() / 1000.0;
            (delay, r.uniform(0.017, 0.022), r.uniform(3.5, 4.5))
        };
        let joints: [(f64, f64, f64); 4] = std::array::from_fn(&mut joint);
        Therapist {
            delay_s: joints.map(|j| j.0),
            noise_sd_rad: joints.map(|j| j.1),
            noise_omega_rad_s: joints.map(|j| j.2),
            foot_delay_s: (r.uniform(0.04, 0.08) * 1000.0).round() / 1000.0,
        }
    }

    /// This therapist's traits in place of the ones `policy` drew for itself.
    fn replace(&self, policy: &mut Policy) {
        for (j, p) in policy.joints.iter_mut().enumerate() {
            p.delay_s = self.delay_s[j];
            p.noise_sd_rad = self.noise_sd_rad[j];
            p.noise_omega_rad_s = self.noise_omega_rad_s[j];
            p.noise_sd_rad_s = self.noise_sd_rad[j] * self.noise_omega_rad_s[j];
        }
        policy.foot_delay_s = self.foot_delay_s;
    }
}

impl DyadProfile {
    /// Draws dyad `dyad`. `stratum` ∈ [0, 1) places the patient's severity within the cohort
    /// (see [`severity_strata`]), so that a cohort always spans mild to severe patients. With
    /// `therapist`, the dyad's therapist is that one: every draw of the dyad's own stream is
    /// made as without it (so the patient and the per-patient policy are the same), then the
    /// therapist's own traits replace the dyad's.
    pub fn draw(seed: u64, dyad: u32, stratum: f64, therapist: Option<&Therapist>) -> DyadProfile {
        let mut r = Rng::new(seed, &[stream::DYAD, dyad as u64]);
        let severity = (0.1 + 0.9 * (stratum + r.uniform(-0.05, 0.05))).clamp(0.1, 1.0);
        let paretic = if r.chance(0.5) { LEFT } else { RIGHT };
        let hip_n = Curve::normative_hip();
        let knee_n = Curve::normative_knee();
        let knee_ext = knee_n.range().1;

        let legs: Vec<LegImpairment> = (0..2)
            .map(|leg| {
                let is_paretic = leg == paretic;
                let (knee_gain, hip_gain, hip_shift, warp) = if is_paretic {
                    (
                        1.0 - r.uniform(0.4, 0.6) * severity,
                        1.0 - r.uniform(0.2, 0.35) * severity,
                        r.uniform(0.03, 0.08) * severity,
                        r.uniform(0.35, 0.6) * severity,
                    )
                } else {
                    (
                        1.0 + r.uniform(0.0, 0.05) * severity,
                        1.0 + r.uniform(0.0, 0.08) * severity,
                        r.uniform(-0.02, 0.02),
                        -r.uniform(0.2, 0.5) * severity,
                    )
                };
                let base = [
                    hip_n.scaled_about(hip_n.mean(), hip_gain, hip_shift),
                    knee_n.scaled_about(knee_ext, knee_gain, 0.0),
                ];
                let paretic_scale = if is_paretic { 1.25 } else { 1.0 };
                LegImpairment {
                    leg: leg_name(leg),
                    paretic: is_paretic,
                    knee_flexion_gain: knee_gain,
                    hip_range_gain: hip_gain,
                    hip_shift_rad: hip_shift,
                    stance_warp: warp,
                    stance_fraction: stance_fraction(warp),
                    amplitude_sd: (0.10 + 0.10 * severity) * paretic_scale,
                    timing_warp_sd: 0.15 + 0.1 * severity,
                    impedance_nm_per_rad: if is_paretic { [70.0, 45.0] } else { [110.0, 75.0] },
                    curves: base,
                }
            })
            .collect();
        let legs: [LegImpairment; 2] = legs.try_into().expect("two legs");
        let asym_sign = if paretic == LEFT { -1.0 } else { 1.0 };
        let impairment = Impairment {
            paretic_side: leg_name(paretic),
            severity,
            stride_period_s: r.uniform(1.05, 1.4) * (1.0 + 0.1 * severity),
            stride_cv: 0.02 + 0.025 * severity,
            step_asymmetry: asym_sign * r.uniform(0.01, 0.04) * severity,
            abnormal_stride_probability: 0.015 + 0.02 * severity,
            standing_rad: [r.uniform(0.03, 0.1), r.uniform(-0.12, -0.03)],
            trunk_lean_rad: r.uniform(0.04, 0.12) + 0.05 * severity,
            legs,
        };

        let mut joints = Vec::new();
        for t_index in 0..4 {
            let p_index = mirrored(t_index);
            let (p_leg, joint) = (p_index / 2, p_index % 2);
            let patient_leg = &impairment.legs[p_leg];
            let gamma = if patient_leg.paretic {
                r.uniform(0.3, 0.6) * severity
            } else {
                r.uniform(0.05, 0.2)
            };
            let normative = [hip_n, knee_n][joint];
            let curve = normative.away_from(&patient_leg.curves[joint], gamma);
            let noise_sd = r.uniform(0.017, 0.022);
            let omega = r.uniform(3.5, 4.5);
            joints.push(JointPolicy {
                therapist_joint: t_index + 1,
                patient_joint: p_index + 1,
                name: format!("therapist {} {}", leg_name(t_index / 2), ["hip", "knee"][joint]),
                delay_s: (r.uniform(0.05, 0.11) * 1000.0).round() / 1000.0,
                follow_gain: r.uniform(0.7, 1.1),
                cross_gain: r.uniform(-0.35, 0.35),
                overcompensation: gamma,
                offset_rad: r.gauss(0.0, 0.05),
                impedance_nm_per_rad: [500.0, 400.0][joint],
                noise_sd_rad: noise_sd,
                noise_sd_rad_s: noise_sd * omega,
                noise_omega_rad_s: omega,
                curve,
            });
        }
        let mut policy = Policy {
            formula: POLICY_FORMULA,
            standing_rad: [0.05, -0.05],
            foot_delay_s: (r.uniform(0.04, 0.08) * 1000.0).round() / 1000.0,
            velocity_sensor_noise_rad_s: 0.015,
            joints,
        };
        if let Some(t) = therapist {
            t.replace(&mut policy);
        }
        DyadProfile {
            dyad,
            impairment,
            policy,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paretic_knee_flexes_less() {
        for dyad in 1..20 {
            let p = DyadProfile::draw(7, dyad, (dyad % 5) as f64 / 5.0, None);
            let paretic = if p.impairment.paretic_side == "left" {
                LEFT
            } else {
                RIGHT
            };
            let peak = |leg: usize| p.impairment.legs[leg].curves[KNEE].range().0;
            assert!(peak(paretic) > peak(1 - paretic), "dyad {dyad}");
            let f = p.impairment.legs[paretic].stance_fraction;
            assert!((0.5..0.63).contains(&f), "stance {f}");
        }
    }

    #[test]
    fn stance_fraction_inverts_the_warp() {
        assert!((stance_fraction(0.0) - TEMPLATE_TOE_OFF).abs() < 1e-9);
        assert!(stance_fraction(0.5) < TEMPLATE_TOE_OFF);
        assert!(stance_fraction(-0.5) > TEMPLATE_TOE_OFF);
    }

    #[test]
    fn a_shared_therapist_keeps_every_patient_and_per_patient_draw() {
        let t = Therapist::draw(7);
        assert_eq!(t, Therapist::draw(7), "seeded");
        assert_ne!(t, Therapist::draw(8));
        for dyad in [1, 5, 9] {
            let own = DyadProfile::draw(7, dyad, 0.3, None);
            let shared = DyadProfile::draw(7, dyad, 0.3, Some(&t));
            assert_eq!(
                serde_json::to_string(&own.impairment).unwrap(),
                serde_json::to_string(&shared.impairment).unwrap()
            );
            assert_eq!(shared.policy.foot_delay_s, t.foot_delay_s);
            for (j, (a, b)) in own.policy.joints.iter().zip(&shared.policy.joints).enumerate() {
                // Per patient: the same.
                assert_eq!(
                    (a.follow_gain, a.cross_gain, a.overcompensation, a.offset_rad),
                    (b.follow_gain, b.cross_gain, b.overcompensation, b.offset_rad)
                );
                assert_eq!(a.impedance_nm_per_rad, b.impedance_nm_per_rad);
                // The therapist's own: the shared one's.
                assert_eq!(
                    (b.delay_s, b.noise_sd_rad, b.noise_omega_rad_s),
                    (t.delay_s[j], t.noise_sd_rad[j], t.noise_omega_rad_s[j])
                );
                assert_eq!(b.noise_sd_rad_s, t.noise_sd_rad[j] * t.noise_omega_rad_s[j]);
            }
        }
    }
}
