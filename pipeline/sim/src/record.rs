//! Sampling the simulated dyad the way each exoskeleton's controller logs it: on its own
//! jittery clock, with dropped and duplicated rows, sensor noise, foot-plate states, the
//! partner's network time stamp, and the interaction torques of the virtual springs.

use crate::physics::{leg_state, Grid};
use crate::profile::{mirrored, DyadProfile, TEMPLATE_TOE_OFF};
use crate::rng::{stream, Rng};
use crate::session::SessionPlan;
use dyad_formats::corc::FootState;
use dyad_formats::COLUMNS;

pub const NCOL: usize = 38;
pub const C_TIME: usize = 0;
pub const C_POS: usize = 1;
pub const C_VEL: usize = 5;
pub const C_TORQUE: usize = 9;
pub const C_SIF: usize = 13;
pub const C_BACKPACK: usize = 14;
pub const C_BACKPACK_VEL: usize = 15;
pub const C_GREEN: usize = 16;
pub const C_TIS: usize = 17;
pub const C_STIFF: usize = 18;
pub const C_DAMP: usize = 22;
pub const C_FORCE: usize = 26;
pub const C_DESIRED: usize = 31;
pub const C_ANKLE: usize = 36;

pub type Row = [f64; NCOL];

const MIN_INTERVAL_US: f64 = 1e6 / 333.0;
const MAX_INTERVAL_US: f64 = 1e6 / 318.0;

pub const PATIENT: usize = 0;
pub const THERAPIST: usize = 1;

/// Controller ticks of one exoskeleton over its whole log.
pub struct Ticks {
    /// Own-clock time stamps, whole microseconds.
    pub clock_us: Vec<i64>,
    /// True time of each tick.
    pub tau: Vec<f64>,
    /// How many times each tick appears in the log: 0 dropped, 1, or 2 duplicated.
    pub copies: Vec<u8>,
    pub rate_hz: f64,
}

pub fn make_ticks(seed: u64, plan: &SessionPlan, role: usize) -> Ticks {
    let label = if role == PATIENT {
        stream::SAMPLING_A
    } else {
        stream::SAMPLING_B
    };
    let mut r = Rng::new(seed, &[label, plan.dyad as u64, plan.session as u64]);
    // Per-file mean rate; single intervals stay within 1/333 .. 1/318 s (CORC_CSV.md).
    let rate_hz = r.uniform(321.0, 331.0);
    let mean_us = 1e6 / rate_hz;
    let len_us = (plan.clocks.log_len_s * 1e6) as i64;
    let (mut clock_us, mut tau, mut copies) = (Vec::new(), Vec::new(), Vec::new());
    let mut t = r.int(0, 2000) as i64;
    let mut dropping = 0u64;
    while t <= len_us {
        let ts = t as f64 * 1e-6;
        clock_us.push(t);
        tau.push(if role == PATIENT {
            plan.clocks.tau_of_a(ts)
        } else {
            plan.clocks.tau_of_b(ts)
        });
        let c = if dropping > 0 {
            dropping -= 1;
            0
        } else if r.chance(0.0005) {
            dropping = r.int(0, 5);
            0
        } else if r.chance(0.001) {
            2
        } else {
            1
        };
        copies.push(c);
        t += (mean_us + r.uniform(-70.0, 70.0))
            .clamp(MIN_INTERVAL_US, MAX_INTERVAL_US)
            .round() as i64;
    }
    Ticks {
        clock_us,
        tau,
        copies,
        rate_hz,
    }
}

/// Squared recording error of the therapist against the noiseless policy, summed over rows
/// inside greenButton episodes.
#[derive(Clone, Debug, Default)]
pub struct FloorSums {
    pub rows: u64,
    pub position_sq: [f64; 4],
    pub velocity_sq: [f64; 4],
}

impl FloorSums {
    pub fn add(&mut self, o: &FloorSums) {
        self.rows += o.rows;
        for i in 0..4 {
            self.position_sq[i] += o.position_sq[i];
            self.velocity_sq[i] += o.velocity_sq[i];
        }
    }
}

pub struct Recording {
    /// (true time, row) for every logged row, duplicates included, in log order.
    pub rows: Vec<(f64, Row)>,
    pub duplicated: u64,
    pub dropped: u64,
}

fn foot_state(
    plan: &SessionPlan,
    profile: &DyadProfile,
    role: usize,
    leg: usize,
    tau: f64,
) -> (FootState, f64) {
    let (source_leg, t) = if role == PATIENT {
        (leg, tau)
    } else {
        (1 - leg, tau - profile.policy.foot_delay_s)
    };
    let s = leg_state(plan, profile, source_leg, t);
    if !s.walking {
        return (FootState::Flat, 1.0);
    }
    let psi = s.psi.v.rem_euclid(1.0);
    let (mut state, weight) = if psi < 0.08 {
        (FootState::Heel, psi / 0.1)
    } else if psi < 0.48 {
        (FootState::Flat, (psi / 0.1).min(1.0))
    } else if psi < TEMPLATE_TOE_OFF {
        (FootState::Toe, ((TEMPLATE_TOE_OFF - psi) / 0.1).min(1.0))
    } else {
        (FootState::Swing, 0.0)
    };
    let artifacts = &plan.foot_artifacts[role][leg];
    let i = artifacts.partition_point(|a| a.start <= tau);
    if let Some(a) = i.checked_sub(1).map(|i| artifacts[i]) {
        if tau < a.end {
            state = if a.contact {
                FootState::Heel
            } else {
                FootState::Swing
            };
        }
    }
    (state, weight)
}

/// What every log of one session is sampled from.
pub struct Simulated<'a> {
    pub seed: u64,
    pub profile: &'a DyadProfile,
    pub plan: &'a SessionPlan,
    pub grid: &'a Grid,
}

/// Samples one exoskeleton's log. `partner` gives the times the partner's state messages were
/// sent; `floor` collects the therapist's noise-floor sums.
pub fn record(
    sim: &Simulated,
    role: usize,
    own: &Ticks,
    partner: &Ticks,
    floor: &mut FloorSums,
) -> Recording {
    let Simulated {
        seed,
        profile,
        plan,
        grid,
    } = *sim;
    let mut r = Rng::new(
        seed,
        &[stream::FOOT, plan.dyad as u64, plan.session as u64, role as u64],
    );
    let vel_noise = profile.policy.velocity_sensor_noise_rad_s;
    // Arrival time of each partner message (monotone: the receiver processes them in order).
    let mut arrivals = Vec::with_capacity(partner.tau.len());
    let mut last = f64::MIN;
    for &t in &partner.tau {
        last = last.max(t + plan.latency_s.0 + r.exponential(plan.latency_s.1));
        arrivals.push(last);
    }
    let mut next_arrival = 0usize;
    let mut rows = Vec::with_capacity(own.tau.len() + 1000);
    let (mut duplicated, mut dropped) = (0, 0);
    let other = 1 - role;
    let joints_of = |p: &crate::physics::GridPoint, who: usize, k: usize| {
        if who == PATIENT {
            p.patient[k]
        } else {
            p.therapist[k] + p.noise[k]
        }
    };

    for (i, &tau) in own.tau.iter().enumerate() {
        while next_arrival < arrivals.len() && arrivals[next_arrival] <= tau {
            next_arrival += 1;
        }
        if own.copies[i] == 0 {
            dropped += 1;
            continue;
        }
        let mut row = [0.0; NCOL];
        row[C_TIME] = own.clock_us[i] as f64 * 1e-6;
        let block = plan.block_at(tau);
        let (k, b) = if role == PATIENT {
            (
                block.stiffness_patient_nm_per_rad,
                block.damping_patient_nms_per_rad,
            )
        } else {
            (
                block.stiffness_therapist_nm_per_rad,
                block.damping_therapist_nms_per_rad,
            )
        };
        let green = plan.green_button(tau);
        let mut q = [0.0; 4];
        let mut qd = [0.0; 4];
        for j in 0..4 {
            let s = grid.sample(tau, |p| joints_of(p, role, j));
            q[j] = s.v + 1e-4 * r.normal();
            qd[j] = s.d + vel_noise * r.normal();
            if role == THERAPIST && green {
                let clean = grid.sample(tau, |p| p.therapist[j]);
                let pos = dyad_formats::fixed::quantize(q[j], COLUMNS[C_POS + j].decimals);
                let vel = dyad_formats::fixed::quantize(qd[j], COLUMNS[C_VEL + j].decimals);
                floor.position_sq[j] += (pos - clean.v).powi(2);
                floor.velocity_sq[j] += (vel - clean.d).powi(2);
            }
        }
        if role == THERAPIST && green {
            floor.rows += 1;
        }
        // The spring acts on the partner's state as last received (~2 ms old).
        let seen = tau - plan.latency_s.0 - plan.latency_s.1;
        for j in 0..4 {
            let partner_joint = grid.sample(seen, |p| joints_of(p, other, mirrored(j)));
            let desired = k[j] * (partner_joint.v - q[j]) + b[j] * (partner_joint.d - qd[j]);
            let actual = desired + 0.15 * r.normal();
            let gravity = if j % 2 == 0 {
                4.0 * q[j].sin()
            } else {
                1.5 * q[j].sin()
            };
            row[C_POS + j] = q[j];
            row[C_VEL + j] = qd[j];
            row[C_DESIRED + 1 + j] = desired;
            row[C_FORCE + 1 + j] = actual;
            row[C_TORQUE + j] = actual + gravity + 0.3 * r.normal();
            row[C_STIFF + j] = k[j];
            row[C_DAMP + j] = b[j];
        }
        row[C_FORCE] = 0.05 * r.normal();
        let trunk = grid.sample(tau, |p| p.trunk[role]);
        row[C_BACKPACK] = trunk.v + 0.001 * r.normal();
        row[C_BACKPACK_VEL] = trunk.d + 0.01 * r.normal();
        row[C_GREEN] = if green { 1.0 } else { 0.0 };
        row[C_TIS] = match next_arrival.checked_sub(1) {
            Some(p) => partner.clock_us[p] as f64 * 1e-6,
            None => 0.0,
        };
        let (fl, wl) = foot_state(plan, profile, role, 0, tau);
        let (fr, wr) = foot_state(plan, profile, role, 1, tau);
        row[C_ANKLE] = fl as u8 as f64;
        row[C_ANKLE + 1] = fr as u8 as f64;
        row[C_SIF] = if wl + wr > 0.0 { wr / (wl + wr) } else { 0.5 };
        rows.push((tau, row));
        if own.copies[i] == 2 {
            rows.push((tau, row));
            duplicated += 1;
        }
    }
    Recording {
        rows,
        duplicated,
        dropped,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_constants_match_the_layout() {
        assert_eq!(COLUMNS.len(), NCOL);
        for (idx, name) in [
            (C_TIME, "time"),
            (C_POS, "JointPositions_1"),
            (C_VEL, "JointVelocities_1"),
            (C_TORQUE, "JointTorques_1"),
            (C_SIF, "StanceInterpolationFactor"),
            (C_BACKPACK, "BackPackAngle"),
            (C_BACKPACK_VEL, "BackPackAngularVelocity"),
            (C_GREEN, "greenButton"),
            (C_TIS, "TimeInteractionSubscription"),
            (C_STIFF, "DyadicJointStiffness_1"),
            (C_DAMP, "DyadicJointDamping_1"),
            (C_FORCE, "InteractionForces_1"),
            (C_DESIRED, "DesiredInteractionForces_1"),
            (C_ANKLE, "AnklePositionActual_1"),
        ] {
            assert_eq!(COLUMNS[idx].name, name);
        }
    }
}
