//! The robot side of the Synthetic Therapist: a ROS 2 node that feeds each new patient
//! sample, with the 49 before it, through a bundle (its native LSTM kernel, or its TorchScript
//! modules) and publishes the therapist's predicted joint state, behind a safety guard (joint
//! limits, step limit, NaN hold, stale watchdog, input stamps and rate). The same [`Engine`]
//! runs in the DDS node and in [`replay`], so recorded sessions test exactly what runs on the
//! robot.
//!
//! Lean by design: tch, ros2-client and mcap, never polars, sqlx or axum (the robot PC gets
//! only this binary). The DDS part is the `dds` feature; the main `dyad` binary uses the rest.

mod bundle;
pub mod calibrate;
pub mod calibrate_cli;
pub mod cli;
pub mod clock;
mod decode;
pub mod driver;
mod engine;
mod error;
mod guard;
pub mod input;
mod latency;
pub mod mailbox;
pub mod msg;
#[cfg(feature = "dds")]
pub mod node;
mod package;
mod params;
#[cfg(feature = "dds")]
pub mod play;
pub mod realtime;
mod recorder;
mod recording;
pub mod replay;
pub mod replay_cli;
mod ring;
pub mod ros_args;
pub mod status;
mod torque;
pub mod trajectory;

pub use bundle::{Bundle, Layout, Native, Patient, Source, MAX_FUTURE_DISTANCE};
pub use decode::Features64;
pub use engine::{Engine, Modules, Predictor, Step};
pub use error::NodeError;
pub use guard::{Counters, Fault, Limits, Mode, Output, State8, FAULT_CLEAR_SAMPLES, HOLD_CLEAR_SAMPLES};
pub use latency::{histogram, summarize, Latencies, Summary};
pub use package::{package, PackageReport};
pub use params::{Kernel, Params, Valid, TEMPLATE as PARAMS_TEMPLATE};
pub use realtime::Realtime;
pub use recorder::Recorder;
pub use status::Identity;
pub use torque::SpringDamper;
