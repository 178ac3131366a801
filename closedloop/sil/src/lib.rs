//! Software in the loop (issue 22.5): the closed-loop trial of `dyad_sim::closed_loop` with the
//! real `dyad-node` on the other side of the patient's springs, over DDS.
//!
//! The simulator walks one patient in real time (each 1 ms grid step waits for its wall-clock
//! time, [`Remote::advance`]); every sample of the patient's exoskeleton is published as a
//! `sensor_msgs/JointState` on the node's input topic the moment the grid holds it, and the
//! node's latest prediction (read off its output topic at each grid step) is the anchor the
//! exoskeleton renders, as on the robot. What went out and what came back is recorded to MCAP.
//!
//! The node's computation is deterministic given its inputs, so the trial is replayed in
//! process ([`replay_arrivals`]): the node's own engine, built from the same flags, fed each
//! sample at the grid time its answer reached the simulator. Where the replay agrees with the
//! DDS trial, the measured transport latency explains every difference between the DDS trial
//! and the in-process trial of the stage's latency model ([`SilReport`]).

mod error;
mod link;
mod remote;
mod report;
mod run;
mod trial;

pub use error::SilError;
pub use link::Link;
pub use remote::{Remote, Timing};
pub use report::{patient_rms_deg, SilReport, Spread};
pub use run::{compare, walk};
pub use trial::{node_engine, replay_arrivals, NodeArgs, SilTrial};
