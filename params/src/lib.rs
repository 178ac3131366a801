//! Every stage's parameters, defined once. Each module holds one experiment-file table (the
//! struct the runner parses, with its defaults) and the ranges the stage accepts, as `check`
//! functions that name the key, the value and the fix. The runner calls them before anything
//! runs; the stage crates call the same functions when they validate their own parameters, so
//! `dyad queue` refuses exactly what a stage would refuse minutes into a run.
//!
//! Light on purpose (serde, thiserror and the serde-only `dyad-calibration`): the runner, the store and the API depend on it
//! without linking libtorch or polars.

pub mod calibrate;
pub mod closedloop;
mod error;
pub mod forcefield;
pub mod gmm;
pub mod ingest;
pub mod lstm;
pub mod outliers;
pub mod package;
pub mod segment;
pub mod simulate;
pub mod sync;
pub mod vae;
pub mod windows;

pub use error::ParamError;

/// The seed every stage uses unless the experiment names another.
pub const DEFAULT_SEED: u64 = 7;

pub(crate) fn default_seed() -> u64 {
    DEFAULT_SEED
}

/// Parameters that passed their stage's checks: the only form a stage's function accepts.
#[derive(Clone, Debug, PartialEq)]
pub struct Valid<T>(T);

impl<T> Valid<T> {
    pub fn get(&self) -> &T {
        &self.0
    }

    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<T> std::ops::Deref for Valid<T> {
    type Target = T;

    fn deref(&self) -> &T {
        &self.0
    }
}

/// `validate(self) -> Result<Valid<Self>, ParamError>` for a table with a `check`.
macro_rules! validate_by_check {
    ($($t:ty),*) => {$(
        impl $t {
            /// [`Self::check`], then the parameters in the form the stage accepts.
            pub fn validate(self) -> Result<$crate::Valid<$t>, $crate::ParamError> {
                self.check()?;
                Ok($crate::Valid(self))
            }
        }
    )*};
}

validate_by_check!(
    segment::SegmentParams,
    outliers::OutlierParams,
    vae::VaeParams,
    windows::WindowParams,
    forcefield::ForcefieldParams,
    sync::SyncParams,
    package::PackageParams,
    gmm::GmmStage,
    lstm::LstmStage,
    simulate::SimulateDataset,
    calibrate::CalibrateParams,
    closedloop::ClosedLoopParams
);
