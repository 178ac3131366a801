//! The closedloop stage: per patient, a new session (one no model trained on: session
//! `sessions + 1` of the simulated dataset) walked with each controller, scored against the
//! human therapist's trial of that session. The Synthetic Therapist runs twice per patient:
//! the all-dyads model, which trained on the patient (`st_known`), and the leave-one-out fold
//! that never saw them (`st_novel`), each with the patient's calibration where the calibrate
//! stage fitted one of the bundle's method.

use crate::st::{Kernel, SyntheticTherapist};
use crate::{ClosedLoopError, ClosedLoopJob};
use dyad_calibrate::Calibrations;
use dyad_kernel::{LstmWeights, NativeLstm};
use dyad_params::calibrate::CalibrationMethod;
use dyad_params::closedloop::ControllerKind;
use dyad_sim::closed_loop::{
    closed_loop, Controller, Exoskeleton, FaultWindows, InputFault, Latency, Oracle, Transparent,
};
use dyad_sim::physics::{simulate_grid, Grid};
use dyad_sim::profile::DyadProfile;
use dyad_sim::session::SessionPlan;
use dyad_sim::trial::{trial_metrics, TrialMetrics};
use dyad_stage::{Folders, Metric, Sink};
use dyad_windows::WindowSet;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Every trial's metrics, in the stage's output folder.
pub const TRIALS_FILE: &str = "closedloop.json";
/// Metric keys, each labelled `patient` and `controller` (and `joint` or `leg`).
pub const GAIT_KEY: &str = "closedloop_gait_rmse_deg";
pub const TORQUE_KEY: &str = "closedloop_torque_rms_nm";

/// One patient's trial with one controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// PTk, the k-th dyad of the experiment.
    pub patient: String,
    pub dyad: u32,
    /// human, oracle, st_known, st_novel or transparent.
    pub controller: String,
    /// For st: the fold whose model ran, and the calibration it carried.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fold: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
    pub metrics: TrialMetrics,
    /// The node's guard events (st only).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub events: BTreeMap<String, u64>,
    /// St only: every anchor stayed within the guard's position limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_limits: Option<bool>,
    /// Wall-clock seconds the trial took on one core (not a metric: tables stay reproducible).
    #[serde(default)]
    pub wall_s: f64,
}

/// A fault scenario of the Synthetic Therapist's trials.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scenario {
    Input(InputFault),
    /// Every output's sign flipped.
    WrongModel,
}

pub const SCENARIOS: [Option<Scenario>; 5] = [
    None,
    Some(Scenario::Input(InputFault::NanBurst)),
    Some(Scenario::Input(InputFault::Stall)),
    Some(Scenario::Input(InputFault::LatencySpike)),
    Some(Scenario::WrongModel),
];

impl Scenario {
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Input(f) => f.name(),
            Scenario::WrongModel => "wrong_model",
        }
    }

    /// The input fault's windows: 10 s into the trial and every 10 s after, 0.1 s of NaNs, a
    /// 0.3 s stall (past the node's stale timeout), 1 s of late samples.
    pub fn input(self) -> Option<FaultWindows> {
        let Scenario::Input(fault) = self else {
            return None;
        };
        let length_s = match fault {
            InputFault::NanBurst => 0.1,
            InputFault::Stall => 0.3,
            InputFault::LatencySpike => 1.0,
        };
        Some(FaultWindows {
            fault,
            from_s: 10.0,
            to_s: 10.0 + length_s,
            every_s: 10.0,
        })
    }
}

/// Every anchor position within the guard's limits (a hair of slack for the f32 outputs).
fn within(m: &TrialMetrics, limits: &dyad_node::Limits) -> bool {
    (0..4).all(|q| {
        m.anchor_min_rad[q] >= limits.position_min_rad[q] - 1e-6
            && m.anchor_max_rad[q] <= limits.position_max_rad[q] + 1e-6
    })
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trials {
    pub minutes: f64,
    pub session: u32,
    /// The simulated therapist's motor noise, mean over joints, deg: the floor against which
    /// `gait_rmse_deg` reads (what separates two human trials of the same session).
    pub noise_floor_deg: f64,
    pub trials: Vec<Trial>,
}

impl Trials {
    pub fn read(dir: &Path) -> Result<Trials, ClosedLoopError> {
        let path = dir.join(TRIALS_FILE);
        let bytes = std::fs::read(&path).map_err(|e| ClosedLoopError::io(&path, e))?;
        serde_json::from_slice(&bytes).map_err(|e| {
            ClosedLoopError::io(&path, format!("not the closedloop stage's file: {e}; re-run it"))
        })
    }
}

/// The experiment's simulated patients as the simulate stage drew them (PTk is the k-th),
/// and the dataset's parameters; a trial walks session `sessions + 1`, which no model saw.
pub fn trial_patients(
    d: &dyad_params::simulate::SimulateDataset,
) -> Result<(dyad_sim::ValidSimParams, Vec<DyadProfile>), ClosedLoopError> {
    let sim = dyad_sim::SimParams {
        dyads: d.dyads,
        sessions: d.sessions,
        minutes: d.minutes,
        seed: d.seed,
        format: dyad_sim::OutputFormat::Csv,
        therapist: d.therapist,
    }
    .validate()?;
    let (_, profiles) = dyad_sim::draw_profiles(&sim);
    Ok((sim, profiles))
}

/// Inputs: `windows`, `fold_all` and `fold_PTk` (the lstm jobs), `calibrate` when planned.
pub fn closedloop_stage(
    job: &ClosedLoopJob,
    io: &Folders,
    sink: &mut dyn Sink,
) -> Result<Trials, ClosedLoopError> {
    let set = dyad_windows::read_windows(io.input("windows")?)?;
    let (sim, profiles) = trial_patients(job.simulate.get())?;
    let calibrations = io.optional("calibrate").map(Calibrations::read).transpose()?;
    let session = sim.sessions + 1;
    let mut weights: BTreeMap<String, LstmWeights> = BTreeMap::new();
    let mut out = Trials {
        minutes: job.params.minutes,
        session,
        noise_floor_deg: noise_floor_deg(&profiles),
        trials: Vec::new(),
    };
    for (k, profile) in profiles.iter().enumerate() {
        sink.progress(k, profiles.len(), "patients");
        let plan = SessionPlan::draw(sim.seed, profile, k as u32, session, job.params.minutes);
        let human = simulate_grid(sim.seed, profile, &plan);
        let patient = format!("PT{}", k + 1);
        let trial = |controller: &str, grid: &Grid| Trial {
            patient: patient.clone(),
            dyad: profile.dyad,
            controller: controller.into(),
            fold: None,
            calibration: None,
            metrics: trial_metrics(profile, &plan, grid, &human),
            events: BTreeMap::new(),
            within_limits: None,
            wall_s: 0.0,
        };
        let exo = Exoskeleton::new(
            Latency::Modelled {
                compute_s: job.params.compute_latency_ms * 1e-3,
            },
            job.params.actuator_bandwidth_hz,
        );
        let run = |c: &mut dyn Controller| closed_loop(sim.seed, (profile, &plan), exo, c);
        for kind in &job.params.controllers {
            let started = Instant::now();
            match kind {
                ControllerKind::Human => out.trials.push(trial("human", &human)),
                ControllerKind::Oracle => out.trials.push(trial("oracle", &run(&mut Oracle))),
                ControllerKind::Transparent => out.trials.push(trial("transparent", &run(&mut Transparent))),
                ControllerKind::St => {
                    for (label, fold) in [("st_known", "all".to_string()), ("st_novel", patient.clone())] {
                        let Some(dir) = io.optional(&format!("fold_{fold}")) else {
                            continue;
                        };
                        // Each fold's weights read once: fold all serves every patient.
                        if !weights.contains_key(&fold) {
                            weights
                                .insert(fold.clone(), dyad_lstm::TrainedLstm::load(dir)?.native_weights()?);
                        }
                        let faults: &[Option<Scenario>] = if job.params.faults && label == "st_known" {
                            &SCENARIOS
                        } else {
                            &[None]
                        };
                        for scenario in faults {
                            let started = Instant::now();
                            let wrong = *scenario == Some(Scenario::WrongModel);
                            let (mut st, calibration) = synthetic_therapist(
                                job,
                                &set,
                                weights[&fold].clone(),
                                (&fold, &patient),
                                calibrations.as_ref(),
                                wrong,
                            )?;
                            let input = scenario.and_then(Scenario::input);
                            let grid =
                                closed_loop(sim.seed, (profile, &plan), exo.with_fault(input), &mut st);
                            let name = match scenario {
                                Some(s) => format!("{label}+{}", s.name()),
                                None => label.to_string(),
                            };
                            let mut t = trial(&name, &grid);
                            t.fold = Some(fold.clone());
                            t.calibration = calibration;
                            t.events = st.events();
                            t.within_limits = Some(within(&t.metrics, st.limits()));
                            t.wall_s = started.elapsed().as_secs_f64();
                            out.trials.push(t);
                        }
                    }
                }
            }
            if let Some(t) = out.trials.last_mut().filter(|t| t.wall_s == 0.0) {
                t.wall_s = started.elapsed().as_secs_f64();
            }
        }
    }
    sink.progress(profiles.len(), profiles.len(), "patients");
    if job.params.controllers.contains(&ControllerKind::St) && io.optional("fold_all").is_none() {
        return Err(ClosedLoopError::MissingFold {
            fold: "all".into(),
            why: "the Synthetic Therapist's known-patient trials run the all-dyads model",
        });
    }
    sink.metric(Metric::new("closedloop_noise_floor_deg", out.noise_floor_deg));
    for t in &out.trials {
        for m in metrics(t) {
            sink.metric(m);
        }
    }
    std::fs::create_dir_all(&io.output).map_err(|e| ClosedLoopError::io(&io.output, e))?;
    let path = io.output.join(TRIALS_FILE);
    let bytes = serde_json::to_vec_pretty(&out).map_err(|e| ClosedLoopError::io(&path, e))?;
    dyad_files::write(&path, &bytes).map_err(|e| ClosedLoopError::io(&path, e))?;
    crate::plot::plot_patients(&io.output, &out.trials)
        .map_err(|e| ClosedLoopError::io(&e.path, e.message))?;
    Ok(out)
}

/// The fold's model (its `weights`) in the node's engine, with the patient's calibration of the bundle's
/// method where the calibrate stage fitted one (heads in the kernel's weights, an output
/// correction in the engine).
fn synthetic_therapist(
    job: &ClosedLoopJob,
    set: &WindowSet,
    mut weights: LstmWeights,
    (fold, patient): (&str, &str),
    calibrations: Option<&Calibrations>,
    flipped: bool,
) -> Result<(SyntheticTherapist, Option<String>), ClosedLoopError> {
    let entry = calibrations.filter(|_| job.params.calibrated).and_then(|c| {
        c.entries.iter().find(|e| {
            e.fold == fold
                && e.patient == patient
                && e.correction.method == job.calibration_method
                && e.seconds.is_none_or(|s| s == job.calibration_seconds)
        })
    });
    if let Some(heads) = entry.and_then(|e| e.heads.as_ref()) {
        weights.set_raw_heads(&heads.weights)?;
    }
    let newest = usize::try_from(-set.params.target_offset)
        .map_err(|_| ClosedLoopError::Job("windows.target_offset above 0".into()))?;
    let kernel = Kernel {
        native: NativeLstm::new(&weights)?,
        flipped,
    };
    let mut st = SyntheticTherapist::new(kernel, newest, set.rate_hz, job.params.horizon)?;
    if let Some(e) = entry.filter(|e| e.correction.method != CalibrationMethod::Heads) {
        st.set_correction(e.correction.clone());
    }
    Ok((st, entry.map(|e| e.correction.method.name().to_string())))
}

/// The simulated therapist's motor noise, mean over joints and dyads, deg.
fn noise_floor_deg(profiles: &[DyadProfile]) -> f64 {
    let sd: Vec<f64> = profiles
        .iter()
        .flat_map(|p| p.policy.joints.iter().map(|j| j.noise_sd_rad.to_degrees()))
        .collect();
    sd.iter().sum::<f64>() / sd.len().max(1) as f64
}

/// A trial as metrics: labels patient, controller, and joint (1..4) or leg (left, right).
fn metrics(t: &Trial) -> Vec<Metric> {
    let m = &t.metrics;
    let at = |key: &str, v: f64| {
        Metric::new(key, v)
            .label("patient", &t.patient)
            .label("controller", &t.controller)
    };
    let mut out = Vec::new();
    for j in 0..4 {
        out.push(at(GAIT_KEY, m.gait_rmse_deg[j]).label("joint", j + 1));
        out.push(at(TORQUE_KEY, m.torque_rms_nm[j]).label("joint", j + 1));
        out.push(at("closedloop_torque_peak_nm", m.torque_peak_nm[j]).label("joint", j + 1));
    }
    for (leg, name) in ["left", "right"].iter().enumerate() {
        out.push(at("closedloop_peak_knee_flexion_deg", m.peak_knee_flexion_deg[leg]).label("leg", name));
        out.push(at("closedloop_hip_rom_deg", m.hip_rom_deg[leg]).label("leg", name));
    }
    out.push(at("closedloop_step_symmetry", m.step_symmetry));
    out.push(at("closedloop_bounded", if m.bounded { 1.0 } else { 0.0 }));
    out.push(at("closedloop_settling_s", m.settling_s));
    if let Some(w) = t.within_limits {
        out.push(at("closedloop_within_limits", if w { 1.0 } else { 0.0 }));
    }
    for (event, n) in &t.events {
        out.push(at("closedloop_events", *n as f64).label("event", event));
    }
    out
}
