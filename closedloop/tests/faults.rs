//! Faults in the loop (issue 22.4): the authors' own Synthetic Therapist (their TorchScript
//! model's weights, through the node's engine) walks a simulated patient while its input
//! bursts into NaNs, stalls past the stale timeout, arrives 20 ms late, or while its outputs'
//! signs are flipped. The guard keeps every anchor within its joint limits, the interaction
//! torque within what those limits allow, the patient within bounds, and says what it did.

use dyad_closedloop::{Kernel, Scenario, SyntheticTherapist, SCENARIOS};
use dyad_kernel::NativeLstm;
use dyad_sim::closed_loop::{closed_loop, Controller, Exoskeleton, Latency};
use dyad_sim::physics::simulate_grid;
use dyad_sim::profile::{DyadProfile, Therapist};
use dyad_sim::session::SessionPlan;
use dyad_sim::trial::trial_metrics;
use std::path::PathBuf;

const SEED: u64 = 11;

fn authors_weights() -> dyad_kernel::LstmWeights {
    let file =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/models/authors/stacked_future_model.pt");
    assert!(
        file.exists(),
        "{} is missing (shared/ must sit beside the repository)",
        file.display()
    );
    dyad_torchscript::authors_weights(&dyad_torchscript::Model::load(&file).unwrap()).unwrap()
}

#[test]
fn every_fault_ends_within_limits_and_the_guard_says_what_it_did() {
    let weights = authors_weights();
    let therapist = Therapist::draw(SEED);
    let profile = DyadProfile::draw(SEED, 2, 0.5, Some(&therapist));
    // 25 s: every input fault strikes twice (10 s in, then every 10 s).
    let plan = SessionPlan::draw(SEED, &profile, 0, 4, 25.0 / 60.0 + 0.6);
    let human = simulate_grid(SEED, &profile, &plan);
    let k_max = plan
        .blocks
        .iter()
        .flat_map(|b| b.stiffness_patient_nm_per_rad)
        .fold(0.0, f64::max);
    let b_max = plan
        .blocks
        .iter()
        .flat_map(|b| b.damping_patient_nms_per_rad)
        .fold(0.0, f64::max);
    for scenario in SCENARIOS {
        let kernel = Kernel {
            native: NativeLstm::new(&weights).unwrap(),
            flipped: scenario == Some(Scenario::WrongModel),
        };
        // The authors' future model: rows t-24..t+25 at 333 Hz.
        let mut st = SyntheticTherapist::new(kernel, 24, 333.0, 1).unwrap();
        let bandwidth_hz = dyad_params::closedloop::ClosedLoopParams::default().actuator_bandwidth_hz;
        let exo = Exoskeleton::new(Latency::Modelled { compute_s: 0.3e-3 }, bandwidth_hz)
            .with_fault(scenario.and_then(Scenario::input));
        let grid = closed_loop(SEED, (&profile, &plan), exo, &mut st);
        let m = trial_metrics(&profile, &plan, &grid, &human);
        let name = scenario.map_or("none", Scenario::name);
        let limits = st.limits();
        assert!(m.bounded, "{name}: {m:?}");
        for q in 0..4 {
            assert!(
                m.anchor_min_rad[q] >= limits.position_min_rad[q] - 1e-6
                    && m.anchor_max_rad[q] <= limits.position_max_rad[q] + 1e-6,
                "{name}: joint {q} anchors {}..{} outside {}..{}",
                m.anchor_min_rad[q],
                m.anchor_max_rad[q],
                limits.position_min_rad[q],
                limits.position_max_rad[q]
            );
        }
        // What the limits allow: the spring across the whole range, the damper at the
        // velocity clamp and at the patient's fastest.
        let span = (0..4)
            .map(|q| limits.position_max_rad[q] - limits.position_min_rad[q])
            .fold(0.0, f64::max);
        let speed = limits.velocity_max_rad_s.iter().fold(0.0f64, |a, v| a.max(*v));
        let allowed = k_max * span + b_max * 2.0 * speed;
        assert!(
            m.torque_peak_nm.iter().all(|t| t.is_finite() && *t <= allowed),
            "{name}: torque peaks {:?} N·m above {allowed:.1}",
            m.torque_peak_nm
        );
        let events = st.events();
        let count = |e: &str| events.get(e).copied().unwrap_or(0);
        assert!(count("predictions") > 1000, "{name}: {events:?}");
        match name {
            "nan_burst" => assert!(count("nonfinite_input") > 0, "{events:?}"),
            "stall" => assert!(count("stale_events") >= 2, "{events:?}"),
            "wrong_model" => assert!(count("clamped_limit") > 0, "{events:?}"),
            _ => {}
        }
        println!(
            "{name}: gait {:.2} deg, torque peak {:.1} N·m (allowed {allowed:.1}), {events:?}",
            m.gait_rmse_deg.iter().sum::<f64>() / 4.0,
            m.torque_peak_nm.iter().fold(0.0f64, |a, b| a.max(*b))
        );
    }
}
