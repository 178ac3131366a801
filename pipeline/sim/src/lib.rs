//! The built-in therapist–patient dyad simulator behind `dyad simulate`.
//!
//! It writes recordings in exactly the layout of the real ones (CORC CSV per exoskeleton, or a
//! ROS 2 MCAP per session) plus `truth.json`, the ground truth of everything it injected. It
//! is the default dataset of every experiment, so every stage can be tested against truth.
//!
//! # The model
//!
//! **Gait.** Each patient leg follows a phase Φ(τ) that passes through an integer at every
//! heel strike (monotone cubic Hermite through the events, so velocities stay continuous).
//! Heel strikes come from a sequence of steps: stride durations vary stride to stride (AR(1),
//! per-dyad coefficient of variation 2–4.5 %), and the left→right / right→left steps are
//! unequal by the dyad's step asymmetry. Within a stride the leg's template phase is
//! ψ = φ − b·sin(2πφ)/2π (+ a per-stride swing-timing jitter that vanishes with its slope at
//! heel strike), which sets the stance fraction: the foot is on the plate for ψ < 0.62.
//! Hip and knee angles are Fourier curves of ψ fitted to real treadmill walking
//! ([`normative`]); the patient's actual angle is the curve with a smooth stride-to-stride
//! amplitude modulation and a slow posture drift.
//!
//! **Impairment** ([`profile::Impairment`]). Each patient has a paretic side and a severity
//! s ∈ [0.2, 1]: the paretic knee's flexion is scaled down (peak 60° → 30–45° when severe),
//! the paretic hip range shrinks and loses extension, the paretic stance is shorter and the
//! other one longer, steps are asymmetric, variability grows with s, and strides are slower.
//! A few percent of strides are abnormal: stumbles (little knee flexion, a backward hip jerk,
//! +30 % duration) and aborted steps (small excursions, −30 % duration).
//!
//! **Therapist policy** ([`profile::Policy`], formula in `truth.json`). The therapist faces the
//! patient with mirrored legs (therapist left ↔ patient right). For each therapist joint j, at
//! time t, with a reaction delay d_j ∈ [40, 100] ms (within the 150 ms input window):
//! `P_j = S + e·(N_j(ψ(t−d)) − S) + a_j·(q_p(t−d) − usual_p(t−d)) + c_j`, i.e. the therapist
//! walks a target curve N_j that overcompensates the patient's deficit
//! (N = normative + γ·(normative − patient's usual curve)), follows the patient's deviation
//! from their usual stride with gain a_j, and holds an offset c_j. The recording adds smooth
//! motor noise of known standard deviation per joint (critically damped second-order
//! low-pass, ω ≈ 5 rad/s) and white velocity-sensor noise. `truth.json` reports the
//! resulting noise floor: the rMSE of the recorded therapist against the noiseless policy.
//!
//! **Coupling.** Virtual springs/dampers as in the paper, K_p and K_t constant within blocks
//! of 45–120 s and changed between blocks (K_t a reduced copy of K_p). The patient's joint,
//! with its own impedance K_h, settles at `(1−α)·intent + α·therapist`, α = K_p/(K_h + K_p),
//! and the therapist likewise with β = K_t/(K_h,t + K_t): stiffer blocks visibly pull the
//! patient toward the therapist. The logged interaction torques are the spring–damper
//! equations applied to the partner state as last received.
//!
//! **Sensors and logs.** Foot plates (`AnklePositionActual_1..2`: 0 swing, 1 heel, 2 flat,
//! 3 toe) switch at the true heel strikes, with contact bounce after a third of the strikes
//! and rare spurious contacts in swing; `StanceInterpolationFactor` shifts weight between the
//! legs; the backpack IMU sees trunk lean and a twice-per-stride sway. Sessions hold
//! greenButton episodes (sometimes with a bounced press) with standing before and after each
//! walking bout. Each exoskeleton logs on its own clock: a constant offset and a drift of up
//! to ±150 ppm between A and B, intervals jittered around a per-file rate of 320–333 Hz,
//! occasional dropped bursts and duplicated rows; `TimeInteractionSubscription` is the
//! partner's clock stamp of the last state received over a network with ~1–3 ms latency.
//!
//! The simulation runs on a 1 kHz true-time grid ([`physics`]) because the policy reads the
//! coupled patient motion of d ms ago; each log samples it at its own ticks ([`record`]).
//! Everything is seeded per (dyad, session, purpose), so output is byte-identical for the same
//! arguments, whatever the number of threads.
//!
//! **Closed loop** ([`closed_loop`], issue 22). The same session with the therapist replaced by
//! a robot controller that sees the patient exoskeleton's samples (with the recording's
//! jitter and latency) and sets the anchor the patient's spring pulls toward; [`trial`] scores
//! what that did to the patient's gait against the human therapist's trial.

pub mod closed_loop;
pub mod dual;
pub mod normative;
pub mod physics;
pub mod profile;
pub mod record;
pub mod session;
pub mod trial;
pub mod truth;

mod csv_out;
mod error;
mod mcap_out;
mod params;
mod rng;
mod run;
mod stage;

pub use error::SimError;
pub use params::{OutputFormat, SimParams, TherapistMode, ValidSimParams, PAPER_DYAD_IDS};
pub use profile::Therapist;
pub use run::{draw_profiles, simulate, Progress, Summary};
pub use stage::simulate_stage;
pub use truth::TRUTH_FILE;
