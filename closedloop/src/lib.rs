//! Closed-loop trials on the simulated patients (issue 22): the simulator's session with the
//! human therapist replaced by a controller on the other side of the patient's springs
//! (`dyad_sim::closed_loop`), the Synthetic Therapist among them through the robot node's own
//! engine ([`SyntheticTherapist`]), and the closedloop stage that runs every controller on
//! every patient and scores it against the human therapist's trial (`dyad_sim::trial`), with
//! one figure per patient of hip and knee over the gait cycle per controller.
//!
//! A top-level crate because it joins both sides: the simulator and the trained folds
//! (pipeline) with the node's engine and kernel (deploy), which never depend on each other.

mod error;
mod job;
mod plot;
mod st;
mod stage;

pub use error::ClosedLoopError;
pub use job::ClosedLoopJob;
pub use st::{anchor_of, patient_msg, Kernel, SyntheticTherapist};
pub use stage::{
    closedloop_stage, trial_patients, Scenario, Trial, Trials, GAIT_KEY, SCENARIOS, TORQUE_KEY, TRIALS_FILE,
};
