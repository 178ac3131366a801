//! What the trial walks (one simulated patient's new session, as the closedloop stage walks it)
//! and the node's engine in process, built from the node's own flags.

use crate::{SilError, Timing};
use clap::Parser;
use dyad_node::cli::{ModelArgs, ParamArgs};
use dyad_node::{Bundle, Engine, Modules, Valid};
use dyad_params::simulate::SimulateDataset;
use dyad_sim::physics::{simulate_grid, Grid};
use dyad_sim::profile::DyadProfile;
use dyad_sim::session::SessionPlan;
use std::collections::BTreeMap;
use std::path::Path;

/// One patient's session, and the human therapist's trial of it (the reference).
pub struct SilTrial {
    pub patient: String,
    pub seed: u64,
    pub session: u32,
    pub seconds: f64,
    /// The exoskeleton actuators' bandwidth, Hz (0: ideal); the closedloop stage's default.
    pub actuator_bandwidth_hz: f64,
    pub profile: DyadProfile,
    pub plan: SessionPlan,
    pub human: Grid,
}

impl SilTrial {
    /// Patient `patient` (PTk: the k-th dyad of the experiment's `[dataset.simulate]`), its
    /// session `sessions + 1` (no model trained on it), `seconds` long.
    pub fn from_experiment(experiment: &Path, patient: &str, seconds: f64) -> Result<SilTrial, SilError> {
        if !(seconds.is_finite() && seconds > 1.0) {
            return Err(SilError::Seconds(seconds));
        }
        let bad = |message: String| SilError::Experiment {
            path: experiment.into(),
            message,
        };
        let text = std::fs::read_to_string(experiment).map_err(|e| SilError::io(experiment, e))?;
        let value: toml::Table = text.parse().map_err(|e| bad(format!("{e}")))?;
        let simulate = value
            .get("dataset")
            .and_then(|d| d.get("simulate"))
            .cloned()
            .ok_or_else(|| {
                bad(
                    "no [dataset.simulate]: the trial walks a simulated patient; use an experiment on the \
                     simulated dataset (experiments/quick.toml)"
                        .into(),
                )
            })?;
        let d: SimulateDataset = simulate
            .try_into()
            .map_err(|e| bad(format!("[dataset.simulate]: {e}")))?;
        d.check()?;
        let (sim, profiles) = dyad_closedloop::trial_patients(&d)?;
        let k = patient
            .strip_prefix("PT")
            .and_then(|k| k.parse::<usize>().ok())
            .filter(|k| (1..=profiles.len()).contains(k))
            .ok_or_else(|| SilError::Patient {
                id: patient.into(),
                fix: format!("use PT1..PT{} (the experiment's dyads)", profiles.len()),
            })?;
        let profile = profiles[k - 1].clone();
        let session = sim.sessions + 1;
        let plan = SessionPlan::draw(sim.seed, &profile, (k - 1) as u32, session, seconds / 60.0);
        let human = simulate_grid(sim.seed, &profile, &plan);
        Ok(SilTrial {
            patient: patient.into(),
            seed: sim.seed,
            session,
            seconds,
            actuator_bandwidth_hz: dyad_params::closedloop::ClosedLoopParams::default().actuator_bandwidth_hz,
            profile,
            plan,
            human,
        })
    }
}

/// The flags `dyad-node` takes to run: where the model comes from, and its parameters.
#[derive(Clone, Debug, Parser)]
#[command(name = "dyad-node", no_binary_name = true)]
pub struct NodeArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub params: ParamArgs,
}

impl NodeArgs {
    pub fn parse_args(args: &[String]) -> Result<NodeArgs, SilError> {
        NodeArgs::try_parse_from(args).map_err(|e| SilError::NodeArgs(e.render().to_string()))
    }
}

/// The engine the node runs under `args`: the same bundle, the same checks, the same patient
/// and parameters (`dyad-node`'s own sequence).
pub fn node_engine(args: &NodeArgs) -> Result<(Engine<Modules>, Valid), SilError> {
    let mut bundle = Bundle::open(&args.model.source()?)?;
    let valid = args.params.params()?.validate(&bundle.layout)?;
    bundle.check_calibrations()?;
    bundle.select_patient(&valid.params.patient)?;
    let engine = bundle.into_engine(&valid)?;
    Ok((engine, valid))
}

/// When each sample should reach the in-process engine so that it answers as the node did:
/// an answered sample at the grid time its answer was read; one the node never answered on
/// its own (a newer sample was already waiting, and the node answers the newest) with the next
/// answered one; one before the window first filled as soon as taken (as the DDS trial
/// delivered it); one after the last answer never.
pub fn replay_arrivals(timing: &Timing) -> BTreeMap<i64, f64> {
    let first = timing.first_answered();
    let mut out = BTreeMap::new();
    let mut next = f64::INFINITY;
    for (i, &(us, taken_s, _)) in timing.sent.iter().enumerate().rev() {
        let at = match timing.answered.get(&us) {
            Some(&(tau, _)) => {
                next = tau;
                tau
            }
            None if first.is_none_or(|f| i < f) => taken_s,
            None => next,
        };
        out.entry(us).or_insert(at);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unanswered_samples_arrive_with_the_next_answer() {
        let timing = Timing {
            sent: vec![
                (1, 0.001, 0.0),
                (2, 0.004, 0.0),
                (3, 0.007, 0.0),
                (4, 0.010, 0.0),
                (5, 0.013, 0.0),
            ],
            answered: [(2, (0.006, 0.0)), (4, (0.012, 0.0))].into(),
            ..Timing::default()
        };
        let at = replay_arrivals(&timing);
        assert_eq!(
            at,
            [(1, 0.001), (2, 0.006), (3, 0.012), (4, 0.012), (5, f64::INFINITY)].into()
        );
    }
}
