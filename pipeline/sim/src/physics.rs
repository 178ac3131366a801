//! The coupled dyad on a uniform 1 kHz true-time grid. Everything that is not a closed-form
//! function of time lives here: the therapist's policy reads the patient's *actual* (coupled)
//! motion d ms ago, and the patient is pulled by the spring toward the therapist's current
//! motion. Values carry exact time derivatives ([`Dual`]) so sampling can use cubic Hermite
//! interpolation and velocities are true derivatives.

use crate::dual::Dual;
use crate::normative::Curve;
use crate::profile::{mirrored, DyadProfile, HIP, KNEE, LEFT, RIGHT};
use crate::rng::{stream, Rng};
use crate::session::{AbnormalKind, SessionPlan};
use std::f64::consts::TAU;

pub const GRID_HZ: f64 = 1000.0;
/// Time constant with which the body settles after a stiffness change, s.
const COUPLING_SETTLE_S: f64 = 0.3;

/// One grid step. Patient arrays are in patient joint order, therapist arrays in therapist
/// joint order (both CORC order: left hip, left knee, right hip, right knee).
#[derive(Clone, Copy, Debug, Default)]
pub struct GridPoint {
    pub patient: [Dual; 4],
    /// The therapist's noiseless motion (the policy output after coupling).
    pub therapist: [Dual; 4],
    /// The therapist's smooth motor noise (added to `therapist` in the recording).
    pub noise: [Dual; 4],
    /// Trunk pitch of (patient, therapist).
    pub trunk: [Dual; 2],
}

pub struct Grid {
    pub points: Vec<GridPoint>,
}

impl Grid {
    pub fn h() -> f64 {
        1.0 / GRID_HZ
    }

    /// Cubic Hermite interpolation of one signal at true time τ.
    pub fn sample(&self, tau: f64, pick: impl Fn(&GridPoint) -> Dual) -> Dual {
        sample_points(&self.points, tau, pick)
    }
}

/// [`Grid::sample`] over the first points of a grid (at least two), as a closed loop sees the
/// grid it is building.
pub fn sample_points(points: &[GridPoint], tau: f64, pick: impl Fn(&GridPoint) -> Dual) -> Dual {
    let h = Grid::h();
    let x = (tau * GRID_HZ).max(0.0);
    let j = (x as usize).min(points.len() - 2);
    let u = (x - j as f64).min(1.0);
    hermite(pick(&points[j]), pick(&points[j + 1]), h, u)
}

/// Cubic Hermite interpolation between `a` and `b`, `h` seconds apart, at the fraction `u` of
/// the way: the value and its exact derivative.
pub fn hermite(a: Dual, b: Dual, h: f64, u: f64) -> Dual {
    let (u2, u3) = (u * u, u * u * u);
    let v = a.v * (2.0 * u3 - 3.0 * u2 + 1.0)
        + h * a.d * (u3 - 2.0 * u2 + u)
        + b.v * (-2.0 * u3 + 3.0 * u2)
        + h * b.d * (u3 - u2);
    let d = (a.v * (6.0 * u2 - 6.0 * u)
        + h * a.d * (3.0 * u2 - 4.0 * u + 1.0)
        + b.v * (-6.0 * u2 + 6.0 * u)
        + h * b.d * (3.0 * u2 - 2.0 * u))
        / h;
    Dual::new(v, d)
}

/// Critically damped second-order low-pass of white noise: smooth, with a stationary standard
/// deviation `sd` and derivative standard deviation `sd·ω`.
#[derive(Clone, Copy, Debug)]
pub struct SmoothNoise {
    x: f64,
    v: f64,
    omega: f64,
    drive: f64,
}

impl SmoothNoise {
    pub fn new(r: &mut Rng, sd: f64, omega: f64) -> Self {
        SmoothNoise {
            x: sd * r.normal(),
            v: sd * omega * r.normal(),
            omega,
            drive: 2.0 * sd * omega.powf(1.5),
        }
    }

    pub fn value(&self) -> Dual {
        Dual::new(self.x, self.v)
    }

    pub fn step(&mut self, r: &mut Rng, h: f64) {
        let a = -2.0 * self.omega * self.v - self.omega * self.omega * self.x;
        self.v += a * h + self.drive * h.sqrt() * r.normal();
        self.x += self.v * h;
    }
}

/// Where one patient leg is in its gait at time τ.
#[derive(Clone, Copy, Debug)]
pub struct LegState {
    /// Walking envelope (0 standing .. 1 walking).
    pub envelope: Dual,
    /// Template phase ψ ∈ [0, 1) with the leg's usual warp (heel strike at 0).
    pub psi: Dual,
    /// ψ including this stride's timing jitter.
    pub psi_jittered: Dual,
    /// sin²(πφ²): 0 with zero slope at both heel strikes, peak in swing; shapes abnormal strides.
    pub window: Dual,
    pub abnormal: Option<AbnormalKind>,
    /// Whole gait-cycle phase Φ (for trunk oscillation).
    pub cycle: Dual,
    pub walking: bool,
}

pub fn leg_state(plan: &SessionPlan, profile: &DyadProfile, leg: usize, tau: f64) -> LegState {
    let Some(bout) = plan.bout_at(tau) else {
        let zero = Dual::constant(0.0);
        return LegState {
            envelope: zero,
            psi: zero,
            psi_jittered: zero,
            window: zero,
            abnormal: None,
            cycle: zero,
            walking: false,
        };
    };
    let (cycle, k) = bout.legs[leg].phase(tau);
    let m = bout.legs[leg].stride_mod(k);
    let phi = cycle - k as f64;
    let b = profile.impairment.legs[leg].stance_warp;
    let s2 = (phi * TAU).sin();
    let psi = phi - (b / TAU) * s2;
    // J(φ) = sin²(πφ)·sin(2πφ)/2π: zero value and slope at both ends of the stride.
    let sin_pi = (phi * std::f64::consts::PI).sin();
    let jitter = sin_pi * sin_pi * s2 * (m.warp_jitter / TAU);
    // sin²(πφ²) peaks at φ ≈ 0.71, in swing, where a stumble or an aborted step shows most.
    let swing_peak = (phi * phi * std::f64::consts::PI).sin();
    let window = swing_peak * swing_peak;
    LegState {
        envelope: bout.envelope(tau),
        psi,
        psi_jittered: psi + jitter,
        window,
        abnormal: m.abnormal,
        cycle,
        walking: true,
    }
}

fn wrap(psi: Dual) -> Dual {
    Dual::new(psi.v.rem_euclid(1.0), psi.d)
}

/// The patient's usual motion of one joint (no noise, no abnormality), enveloped.
fn usual(curve: &Curve, standing: f64, s: &LegState) -> Dual {
    let t = curve.at(wrap(s.psi));
    standing + s.envelope * (t - standing)
}

/// One patient joint at one grid step: what the two sides of its spring are made of.
pub struct JointStep {
    /// Patient joint (CORC order) and the therapist joint coupled to it (mirrored).
    pub p: usize,
    pub q: usize,
    pub tau: f64,
    /// The patient's intent: where the joint goes with no spring.
    pub intent: Dual,
    /// The human therapist's policy for joint q, from the patient's actual motion d ago.
    pub policy: Dual,
    /// α = K_p/(K_h + K_p) (the patient side) and β (the therapist side), settling after a
    /// stiffness change.
    pub a: Dual,
    pub b: Dual,
    /// The therapist's reaction delay for joint q, s.
    pub delay_s: f64,
    parts: PolicyParts,
}

/// The policy P_q apart from the patient's motion at t − d: target, gains, offset and the
/// patient's usual positions at t − d of the coupled joint and the other joint of its leg.
#[derive(Clone, Copy)]
struct PolicyParts {
    target: Dual,
    follow: f64,
    cross: f64,
    offset: f64,
    usual_p: Dual,
    usual_other: Dual,
}

impl JointStep {
    /// The policy P_q as the therapist would set it from the patient's positions `then_p` (the
    /// coupled joint) and `then_other` (the other joint of the leg) at t − d.
    pub fn policy_from(&self, then_p: Dual, then_other: Dual) -> Dual {
        let k = &self.parts;
        k.target + k.follow * (then_p - k.usual_p) + k.cross * (then_other - k.usual_other) + k.offset
    }

    /// The other patient joint of the same leg.
    pub fn other(&self) -> usize {
        2 * (self.p / 2) + (1 - self.p % 2)
    }
}

/// What is on the other side of the patient's springs.
pub trait OtherSide {
    /// Once per grid step, before its joints, with every point before it.
    fn begin_step(&mut self, _tau: f64, _points: &[GridPoint]) {}

    /// The patient joint's position, and the motion of the other side's joint q that its
    /// spring pulls toward (the therapist's, or the robot's anchor).
    fn couple(&mut self, step: &JointStep) -> (Dual, Dual);
}

/// The simulated human therapist: a body with its own impedance, pulled by the spring too, so
/// the two settle together (the open-loop simulator).
pub struct Human;

impl OtherSide for Human {
    fn couple(&mut self, s: &JointStep) -> (Dual, Dual) {
        let (a, b) = (s.a, s.b);
        let patient = ((1.0 - a) * s.intent + a * (1.0 - b) * s.policy) / (1.0 - a * b);
        (patient, (1.0 - b) * s.policy + b * patient)
    }
}

pub fn simulate_grid(seed: u64, profile: &DyadProfile, plan: &SessionPlan) -> Grid {
    simulate_coupled(seed, profile, plan, &mut Human)
}

/// The session on the grid with `side` on the other side of the patient's springs; with
/// [`Human`] the open-loop simulator.
pub fn simulate_coupled(
    seed: u64,
    profile: &DyadProfile,
    plan: &SessionPlan,
    side: &mut dyn OtherSide,
) -> Grid {
    let mut r = Rng::new(seed, &[stream::PHYSICS, plan.dyad as u64, plan.session as u64]);
    let imp = &profile.impairment;
    let pol = &profile.policy;
    let h = Grid::h();
    let end = plan.clocks.end_a().max(plan.clocks.end_b()) + 1.0;
    let n = (end * GRID_HZ).ceil() as usize + 2;

    let mut amplitude: Vec<SmoothNoise> = (0..4)
        .map(|i| SmoothNoise::new(&mut r, imp.legs[i / 2].amplitude_sd * [1.5, 1.1][i % 2], 1.5))
        .collect();
    // Posture drift: mostly common to both legs (trunk lean moves both hips), a little per leg.
    // Index 0..4 per joint, 4 common hip, 5 common knee.
    let mut posture: Vec<SmoothNoise> = (0..6)
        .map(|i| match i {
            4 => SmoothNoise::new(&mut r, 0.055, 0.4),
            5 => SmoothNoise::new(&mut r, 0.04, 0.4),
            i => SmoothNoise::new(&mut r, [0.02, 0.02][i % 2], 0.4),
        })
        .collect();
    let mut motor: Vec<SmoothNoise> = pol
        .joints
        .iter()
        .map(|j| SmoothNoise::new(&mut r, j.noise_sd_rad, j.noise_omega_rad_s))
        .collect();
    let mut trunk_noise = [
        SmoothNoise::new(&mut r, 0.01, 0.8),
        SmoothNoise::new(&mut r, 0.006, 0.8),
    ];
    let delay_steps: Vec<usize> = pol
        .joints
        .iter()
        .map(|j| (j.delay_s * GRID_HZ).round() as usize)
        .collect();
    let knee_ext = Curve::normative_knee().range().1;

    let alpha_target = |tau: f64| -> [f64; 4] {
        let k = plan.block_at(tau).stiffness_patient_nm_per_rad;
        std::array::from_fn(|i| k[i] / (imp.legs[i / 2].impedance_nm_per_rad[i % 2] + k[i]))
    };
    let beta_target = |tau: f64| -> [f64; 4] {
        let k = plan.block_at(tau).stiffness_therapist_nm_per_rad;
        std::array::from_fn(|i| k[i] / (pol.joints[i].impedance_nm_per_rad + k[i]))
    };
    let mut alpha = alpha_target(0.0);
    let mut beta = beta_target(0.0);
    let mut points: Vec<GridPoint> = Vec::with_capacity(n);

    for j in 0..n {
        let tau = j as f64 * h;
        side.begin_step(tau, &points);
        let legs = [
            leg_state(plan, profile, LEFT, tau),
            leg_state(plan, profile, RIGHT, tau),
        ];
        let (at, bt) = (alpha_target(tau), beta_target(tau));
        let mut point = GridPoint::default();
        for p in 0..4 {
            let (leg, joint) = (p / 2, p % 2);
            let s = &legs[leg];
            let curve = &imp.legs[leg].curves[joint];
            let standing = imp.standing_rad[joint];
            // The patient's intent: their usual curve with stride-to-stride amplitude and
            // timing variation, posture drift, and abnormal strides.
            let t = curve.at(wrap(s.psi_jittered));
            let mean = curve.mean();
            let mut walk = mean + (1.0 + amplitude[p].value()) * (t - mean);
            match (s.abnormal, joint) {
                (Some(AbnormalKind::Stumble), KNEE) => walk = walk + s.window * (t - knee_ext) * -0.75,
                (Some(AbnormalKind::Stumble), HIP) => walk = walk + s.window * -0.12,
                (Some(AbnormalKind::AbortedStep), _) => walk = walk + s.window * (t - mean) * -0.55,
                _ => {}
            }
            // Posture drifts less while standing still than while walking.
            let drift = (posture[p].value() + posture[4 + joint].value()) * (0.3 + 0.7 * s.envelope);
            let intent = standing + drift + s.envelope * (walk - standing);

            // The therapist joint coupled to this patient joint, and its policy.
            let q = mirrored(p);
            let jp = &pol.joints[q];
            let delayed_tau = tau - jp.delay_s;
            let sd = leg_state(plan, profile, leg, delayed_tau);
            let target =
                pol.standing_rad[joint] + sd.envelope * (jp.curve.at(wrap(sd.psi)) - pol.standing_rad[joint]);
            // The patient's deviation from their usual stride at t − d, for the coupled joint
            // and for the other joint of the same leg.
            let usual_of = |pj: usize| usual(&imp.legs[leg].curves[pj % 2], imp.standing_rad[pj % 2], &sd);
            let then = |pj: usize| {
                if j >= delay_steps[q] {
                    points[j - delay_steps[q]].patient[pj]
                } else {
                    usual_of(pj)
                }
            };
            let other = 2 * leg + (1 - joint);
            let parts = PolicyParts {
                target,
                follow: jp.follow_gain,
                cross: jp.cross_gain,
                offset: jp.offset_rad,
                usual_p: usual_of(p),
                usual_other: usual_of(other),
            };
            let mut step = JointStep {
                p,
                q,
                tau,
                intent,
                policy: Dual::default(),
                a: Dual::new(alpha[p], (at[p] - alpha[p]) / COUPLING_SETTLE_S),
                b: Dual::new(beta[q], (bt[q] - beta[q]) / COUPLING_SETTLE_S),
                delay_s: jp.delay_s,
                parts,
            };
            step.policy = step.policy_from(then(p), then(other));

            // Springs: each side is pulled toward the other's mirrored joint.
            let (patient, anchor) = side.couple(&step);
            point.patient[p] = patient;
            point.therapist[q] = anchor;
            point.noise[q] = motor[q].value();
        }
        let cyc = legs[LEFT].cycle;
        let sway = |amp: f64, env: Dual, c: Dual| env * (c * (2.0 * TAU)).sin() * amp;
        point.trunk[0] = imp.trunk_lean_rad + sway(0.025, legs[LEFT].envelope, cyc) + trunk_noise[0].value();
        let lt = leg_state(plan, profile, RIGHT, tau - pol.foot_delay_s);
        point.trunk[1] = 0.05 + sway(0.015, lt.envelope, lt.cycle) + trunk_noise[1].value();
        points.push(point);

        for i in 0..4 {
            alpha[i] += (at[i] - alpha[i]) * h / COUPLING_SETTLE_S;
            beta[i] += (bt[i] - beta[i]) * h / COUPLING_SETTLE_S;
            amplitude[i].step(&mut r, h);
            motor[i].step(&mut r, h);
        }
        for n in &mut posture {
            n.step(&mut r, h);
        }
        for t in &mut trunk_noise {
            t.step(&mut r, h);
        }
    }
    Grid { points }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_noise_has_the_stated_spread() {
        let mut r = Rng::new(3, &[]);
        let mut n = SmoothNoise::new(&mut r, 0.03, 5.0);
        let (mut sx, mut sv, mut count) = (0.0, 0.0, 0usize);
        for _ in 0..2_000_000 {
            n.step(&mut r, 1e-3);
            sx += n.value().v.powi(2);
            sv += n.value().d.powi(2);
            count += 1;
        }
        let (sdx, sdv) = ((sx / count as f64).sqrt(), (sv / count as f64).sqrt());
        assert!((sdx / 0.03 - 1.0).abs() < 0.1, "sd {sdx}");
        assert!((sdv / 0.15 - 1.0).abs() < 0.1, "sd' {sdv}");
    }

    #[test]
    fn hermite_sampling_is_exact_for_cubics() {
        let f = |t: f64| Dual::new(t * t * t - t, 3.0 * t * t - 1.0);
        let points = (0..10)
            .map(|j| GridPoint {
                trunk: [f(j as f64 / GRID_HZ), Dual::default()],
                ..Default::default()
            })
            .collect();
        let g = Grid { points };
        let x = 0.0043;
        let s = g.sample(x, |p| p.trunk[0]);
        assert!((s.v - f(x).v).abs() < 1e-12 && (s.d - f(x).d).abs() < 1e-9);
    }
}
