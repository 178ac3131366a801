//! The closed-loop harness against the open-loop simulator (issue 22): the simulator's own
//! therapist policy, computed from the robot's samples, walks the patient as the human
//! therapist did (within the noise floor), and no assistance does not (the test has power).

use dyad_sim::closed_loop::{closed_loop, Controller, Exoskeleton, Latency, Oracle, Transparent};
use dyad_sim::physics::{simulate_coupled, simulate_grid, Grid, Human};
use dyad_sim::profile::{DyadProfile, Therapist};
use dyad_sim::session::SessionPlan;
use dyad_sim::trial::trial_metrics;

const SEED: u64 = 7;

fn patient() -> (DyadProfile, SessionPlan) {
    let therapist = Therapist::draw(SEED);
    let profile = DyadProfile::draw(SEED, 3, 0.6, Some(&therapist));
    let plan = SessionPlan::draw(SEED, &profile, 0, 1, 1.5);
    (profile, plan)
}

/// The therapist's motor noise (the recording's noise floor), mean over joints, deg.
fn floor_deg(profile: &DyadProfile) -> f64 {
    let j = &profile.policy.joints;
    j.iter().map(|j| j.noise_sd_rad.to_degrees()).sum::<f64>() / j.len() as f64
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn the_oracle_walks_the_patient_as_the_human_did_and_no_assistance_does_not() {
    let (profile, plan) = patient();
    let human = simulate_grid(SEED, &profile, &plan);
    // The harness with the human body on the other side is the open-loop simulator itself.
    let again = simulate_coupled(SEED, &profile, &plan, &mut Human);
    assert!(human
        .points
        .iter()
        .zip(&again.points)
        .all(|(a, b)| a.patient == b.patient));

    // The ideal actuator (the harness alone), then the closedloop stage's default bandwidth.
    let default_hz = dyad_params::closedloop::ClosedLoopParams::default().actuator_bandwidth_hz;
    for bandwidth_hz in [0.0, default_hz] {
        let exo = Exoskeleton::new(Latency::Modelled { compute_s: 0.3e-3 }, bandwidth_hz);
        walks_as_the_human_did(&profile, &plan, &human, exo);
    }
}

fn walks_as_the_human_did(profile: &DyadProfile, plan: &SessionPlan, human: &Grid, exo: Exoskeleton) {
    let run = |c: &mut dyn Controller| {
        let grid = closed_loop(SEED, (profile, plan), exo, c);
        trial_metrics(profile, plan, &grid, human)
    };
    let reference = trial_metrics(profile, plan, human, human);
    assert_eq!(reference.gait_rmse_deg, [0.0; 4]);
    let oracle = run(&mut Oracle);
    let transparent = run(&mut Transparent);
    let floor = floor_deg(profile);
    let (o, t) = (mean(&oracle.gait_rmse_deg), mean(&transparent.gait_rmse_deg));
    assert!(
        o < floor,
        "{exo:?}: oracle {o:.3} deg against a floor of {floor:.3} deg"
    );
    // How far no assistance is from the human's gait follows the session's springs: this
    // session's blocks (42, 31.5, 14 N·m/rad) give 2.8× the floor; blocks of 7 N·m/rad barely
    // pull (BENCHMARKS.md, "Closed-loop trials").
    assert!(
        t >= 2.0 * floor,
        "{exo:?}: transparent {t:.3} deg, floor {floor:.3} deg"
    );
    // With the ideal actuator the harness alone is measured: the oracle is two orders of
    // magnitude closer. Through the actuator's low-pass it lags the human a little.
    if exo.bandwidth_hz.is_none() {
        assert!(t >= 100.0 * o, "transparent {t:.3} deg, oracle {o:.3} deg");
    }
    for m in [&oracle, &transparent, &reference] {
        assert!(m.bounded, "{m:?}");
        assert!(
            m.peak_knee_flexion_deg.iter().all(|k| (10.0..90.0).contains(k)),
            "{m:?}"
        );
        assert!(m.hip_rom_deg.iter().all(|r| (5.0..80.0).contains(r)), "{m:?}");
        assert!((0.5..=1.0).contains(&m.step_symmetry), "{m:?}");
        assert_eq!(m.gait_rmse_by_phase_deg.len(), dyad_sim::trial::PHASE_BINS);
    }
    // No spring, no torque; the oracle pulls about as the human did.
    assert_eq!(transparent.torque_rms_nm, [0.0; 4]);
    for p in 0..4 {
        let (h, o) = (reference.torque_rms_nm[p], oracle.torque_rms_nm[p]);
        assert!(
            h > 0.1 && (o - h).abs() < 0.2 * h,
            "{exo:?}: joint {p}: human {h} N·m, oracle {o} N·m"
        );
    }
    println!("{exo:?}: floor {floor:.3} deg; oracle {o:.3} deg; transparent {t:.3} deg; human {reference:?}");
}
