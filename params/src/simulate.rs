//! `[dataset.simulate]`: the simulated dataset's size and seed.

use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

pub const MAX_DYADS: i64 = 64;
pub const MAX_SESSIONS: i64 = 20;
pub const MIN_MINUTES: f64 = 1.0;
pub const MAX_MINUTES: f64 = 120.0;

/// Who the simulated therapists are (issue 21.5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TherapistMode {
    /// One therapist for every dyad, as in the paper: the same reaction delays, motor noise,
    /// joint impedance and foot delay; what depends on the patient (offsets, gains,
    /// overcompensation) stays per dyad.
    #[default]
    Shared,
    /// Every dyad its own therapist: every trait drawn per dyad (before issue 21).
    PerDyad,
}

impl std::str::FromStr for TherapistMode {
    type Err = String;

    /// `shared`, or `per_dyad` (also `per-dyad`, as a command-line flag spells it).
    fn from_str(s: &str) -> Result<TherapistMode, String> {
        match s {
            "shared" => Ok(TherapistMode::Shared),
            "per_dyad" | "per-dyad" => Ok(TherapistMode::PerDyad),
            other => Err(format!("{other:?}: use shared or per-dyad")),
        }
    }
}

impl TherapistMode {
    pub fn name(self) -> &'static str {
        match self {
            TherapistMode::Shared => "shared",
            TherapistMode::PerDyad => "per_dyad",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateDataset {
    pub dyads: i64,
    pub sessions: i64,
    pub minutes: f64,
    #[serde(default = "crate::default_seed")]
    pub seed: u64,
    /// `shared` (default) or `per_dyad`.
    #[serde(default)]
    pub therapist: TherapistMode,
}

impl SimulateDataset {
    pub fn check(&self) -> Result<(), ParamError> {
        check_size(self.dyads, self.sessions, self.minutes)
    }
}

/// The simulator's ranges: dyads, sessions per dyad and minutes per session.
pub fn check_size(dyads: i64, sessions: i64, minutes: f64) -> Result<(), ParamError> {
    if !(1..=MAX_DYADS).contains(&dyads) {
        return Err(ParamError::new(
            "dyads",
            dyads,
            format!("use 1..={MAX_DYADS} (the paper has 8)"),
        ));
    }
    if !(1..=MAX_SESSIONS).contains(&sessions) {
        return Err(ParamError::new(
            "sessions",
            sessions,
            format!("use 1..={MAX_SESSIONS} (the paper has 3)"),
        ));
    }
    finite(
        "minutes",
        minutes,
        (MIN_MINUTES..=MAX_MINUTES).contains(&minutes),
        &format!("use {MIN_MINUTES}..={MAX_MINUTES} minutes per session (the paper has 10); a session needs at least one walking episode"),
    )
}
