//! BENCHMARKS.md, "Closed-loop trials", speed: each patient's `st` trial of the paper-scale set
//! (`bench/paper-closedloop.toml`: 8 dyads, seed 7, session 4) with one fold's model, timed
//! alone on one core: one prediction per input sample through the node's engine, as the stage
//! runs it.
//!
//! `cargo run -p dyad-closedloop --example trial_speed -- FOLD_DIR [MINUTES]` where FOLD_DIR is
//! an lstm job's output folder (`dyad status RUN` lists them), e.g. the run's `lstm_all`.

use dyad_closedloop::{trial_patients, Kernel, SyntheticTherapist};
use dyad_kernel::NativeLstm;
use dyad_params::closedloop::ClosedLoopParams;
use dyad_params::simulate::{SimulateDataset, TherapistMode};
use dyad_sim::closed_loop::{closed_loop, Controller, Exoskeleton, Latency};
use dyad_sim::session::SessionPlan;
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(fold) = args.get(1).map(PathBuf::from) else {
        eprintln!("usage: trial_speed FOLD_DIR [MINUTES]");
        std::process::exit(2);
    };
    let minutes: f64 = args
        .get(2)
        .map_or(10.0, |m| m.parse().expect("MINUTES: a number"));
    let weights = dyad_lstm::TrainedLstm::load(&fold)
        .and_then(|t| t.native_weights())
        .unwrap_or_else(|e| panic!("{}: {e}", fold.display()));
    let dataset = SimulateDataset {
        dyads: 8,
        sessions: 3,
        minutes: 10.0,
        seed: 7,
        therapist: TherapistMode::Shared,
    };
    let (sim, profiles) = trial_patients(&dataset).expect("the paper-scale set");
    let defaults = ClosedLoopParams::default();
    let exo = Exoskeleton::new(
        Latency::Modelled {
            compute_s: defaults.compute_latency_ms * 1e-3,
        },
        defaults.actuator_bandwidth_hz,
    );
    let mut total = 0.0;
    for (k, profile) in profiles.iter().enumerate() {
        let plan = SessionPlan::draw(sim.seed, profile, k as u32, sim.sessions + 1, minutes);
        let kernel = Kernel {
            native: NativeLstm::new(&weights).expect("the fold's weights"),
            flipped: false,
        };
        // The paper-scale windows: target_offset -24 (the newest input's row), 333 Hz.
        let mut st = SyntheticTherapist::new(kernel, 24, 333.0, defaults.horizon).expect("the engine");
        let started = Instant::now();
        closed_loop(sim.seed, (profile, &plan), exo, &mut st);
        let s = started.elapsed().as_secs_f64();
        total += s;
        let predictions = st.events().get("predictions").copied().unwrap_or(0);
        println!(
            "PT{}: {minutes} min in {s:.1} s ({:.1}x real time), {predictions} predictions",
            k + 1,
            minutes * 60.0 / s
        );
    }
    println!("mean {:.1} s per trial", total / profiles.len() as f64);
}
