//! The Patient–Therapist Force Field's stride table: heel strikes from the foot plate (with
//! bounce rejection) or from kinematics, strides resampled to 100 points and paired with the
//! therapist's mirrored leg, and outlier removal.

mod columns;
mod contact;
mod error;
mod kinematic;
mod latents;
mod outliers;
mod report;
mod segment;
mod stage;
mod table;

pub use contact::{contact_from_force, contact_from_states, heel_strikes};
pub use error::StridesError;
pub use kinematic::heel_strikes_from_kinematics;
pub use latents::{read_latents, write_latents, LatentRow, LATENTS_FILE};
pub use outliers::{
    abnormal_recall, remove_outliers, KnownAbnormal, OutlierParams, OutlierReport, ValidOutlierParams,
    KEPT_FILE, OUTLIER_REPORT_FILE,
};
pub use segment::{
    patient_leg, segment, LegReport, SegmentParams, SegmentReport, StrikeSource, ValidSegmentParams,
    SEGMENT_REPORT_FILE, STRIDES_FILE,
};
pub use stage::{outliers_stage, segment_stage};
pub use table::{read_strides, write_strides, Leg, Owner, Stride, SAMPLES};
