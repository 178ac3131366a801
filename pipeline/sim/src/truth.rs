//! `truth.json`: everything the simulator injected, so every later stage can be tested
//! against ground truth read from files. Times of patient events are on the patient log's
//! clock (exoskeleton A `time` column), therapist events on the therapist log's clock.

use crate::params::ValidSimParams;
use crate::profile::DyadProfile;
use crate::session::{AbnormalKind, Block};
use serde::Serialize;

pub const TRUTH_FILE: &str = "truth.json";
pub const GENERATOR: &str = "dyad-sim";

#[derive(Serialize)]
pub struct Truth {
    pub generator: &'static str,
    pub format_version: u32,
    pub params: ValidSimParams,
    pub conventions: Conventions,
    /// Who the therapists are (`params.therapist`), in words, and the shared one's traits.
    pub therapist: TherapistTruth,
    /// Pooled over all dyads.
    pub noise_floor: NoiseFloor,
    pub dyads: Vec<DyadTruth>,
}

#[derive(Serialize)]
pub struct TherapistTruth {
    pub mode: &'static str,
    pub meaning: &'static str,
    /// In `shared` mode: the one therapist's traits, which every dyad's policy holds.
    pub shared: Option<crate::profile::Therapist>,
}

impl TherapistTruth {
    pub fn new(
        mode: crate::params::TherapistMode,
        shared: Option<crate::profile::Therapist>,
    ) -> TherapistTruth {
        use crate::params::TherapistMode;
        TherapistTruth {
            mode: mode.name(),
            meaning: match mode {
                TherapistMode::Shared => {
                    "one therapist walks with every patient, as in the paper: per therapist joint the same reaction \
                     delay, motor noise and joint impedance, and the same foot delay, in every dyad; the therapist's \
                     offsets, gains and overcompensation depend on the patient and are drawn per dyad"
                }
                TherapistMode::PerDyad => "each dyad has its own therapist: every trait of the policy is drawn per dyad",
            },
            shared,
        }
    }
}

#[derive(Serialize)]
pub struct Conventions {
    pub joints: [&'static str; 4],
    pub units: &'static str,
    pub mirroring: &'static str,
    pub clock_model: &'static str,
    pub noise_floor: &'static str,
    pub foot_states: &'static str,
}

pub const CONVENTIONS: Conventions = Conventions {
    joints: ["1 left hip", "2 left knee", "3 right hip", "4 right knee"],
    units: "rad, rad/s, s, Nm/rad, Nm*s/rad; hip flexion +, knee flexion -",
    mirroring: "therapist joint 1<->patient 3, 2<->4, 3<->1, 4<->2 (therapist left leg with patient right leg)",
    clock_model: "therapist time t_B = offset_s + (1 + drift_ppm*1e-6) * patient time t_A",
    noise_floor: "rMSE of the recorded therapist signals (as written, after rounding) against the noiseless policy output, \
                  over rows inside greenButton episodes, per therapist joint (therapist numbering); no predictor of the \
                  therapist from patient kinematics can do better on average",
    foot_states: "AnklePositionActual: 0 swing, 1 heel contact, 2 foot flat, 3 toe only",
};

#[derive(Serialize, Clone, Debug, Default)]
pub struct NoiseFloor {
    pub rows: u64,
    pub position_rad: [f64; 4],
    pub velocity_rad_s: [f64; 4],
}

#[derive(Serialize)]
pub struct DyadTruth {
    #[serde(flatten)]
    pub profile: DyadProfile,
    pub noise_floor: NoiseFloor,
    pub sessions: Vec<SessionTruth>,
}

#[derive(Serialize)]
pub struct SessionTruth {
    pub session: u32,
    pub files: SessionFiles,
    pub clock: ClockTruth,
    pub rows: RowsTruth,
    pub stride_period_s: f64,
    pub episodes: Vec<EpisodeTruth>,
    pub blocks: Vec<BlockTruth>,
    pub heel_strikes: HeelStrikes,
    pub abnormal_strides: Vec<AbnormalTruth>,
    pub foot_sensor_artifacts: ArtifactCounts,
    pub noise_floor: NoiseFloor,
}

#[derive(Serialize)]
pub struct SessionFiles {
    pub patient_csv: Option<String>,
    pub therapist_csv: Option<String>,
    pub mcap: Option<String>,
}

#[derive(Serialize)]
pub struct ClockTruth {
    /// Therapist clock reading when the patient clock reads 0.
    pub offset_s: f64,
    pub drift_ppm: f64,
    /// Therapist clock minus patient clock at the middle of the patient log.
    pub offset_at_mid_s: f64,
    pub patient_rate_hz: f64,
    pub therapist_rate_hz: f64,
    /// TimeInteractionSubscription latency: fixed part + mean of an exponential part.
    pub latency_fixed_s: f64,
    pub latency_exp_mean_s: f64,
}

#[derive(Serialize)]
pub struct RowsTruth {
    pub patient_written: u64,
    pub patient_duplicated: u64,
    pub patient_dropped: u64,
    pub therapist_written: u64,
    pub therapist_duplicated: u64,
    pub therapist_dropped: u64,
}

#[derive(Serialize)]
pub struct EpisodeTruth {
    pub episode: u32,
    /// greenButton held, on the patient clock (a bounced press gives two intervals).
    pub green_button_patient_s: Vec<[f64; 2]>,
    pub green_button_therapist_s: Vec<[f64; 2]>,
    pub walk_start_patient_s: f64,
    pub walk_stop_patient_s: f64,
}

#[derive(Serialize)]
pub struct BlockTruth {
    pub start_patient_s: f64,
    pub end_patient_s: f64,
    #[serde(flatten)]
    pub block: Block,
}

#[derive(Serialize, Default)]
pub struct HeelStrikes {
    /// Patient heel strikes on the patient clock.
    pub patient_left_s: Vec<f64>,
    pub patient_right_s: Vec<f64>,
    /// Therapist heel strikes on the therapist clock.
    pub therapist_left_s: Vec<f64>,
    pub therapist_right_s: Vec<f64>,
}

#[derive(Serialize)]
pub struct AbnormalTruth {
    pub leg: &'static str,
    pub kind: AbnormalKind,
    /// The stride from this heel strike to the next of the same leg, patient clock.
    pub start_s: f64,
    pub end_s: f64,
}

#[derive(Serialize, Default)]
pub struct ArtifactCounts {
    /// Short contact dropouts right after a heel strike, per role.
    pub patient_bounces: u64,
    pub patient_spurious_contacts: u64,
    pub therapist_bounces: u64,
    pub therapist_spurious_contacts: u64,
}

/// Rounds to whole microseconds (the logs' time resolution), keeping the JSON short.
pub fn micros(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}
