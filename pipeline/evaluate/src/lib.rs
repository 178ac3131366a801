//! The evaluate stage: the Synthetic Therapist's Table I. Every fold's test rMSE, the two
//! baselines on the same test windows, the rMSE by output row and the simulator's noise
//! floor, gathered into the table (`table.{md,csv,json}`) and `rmse_by_row.csv`.

mod baselines;
mod by_row;
mod error;
mod stage;

pub use by_row::{bands, Band, CSV_FILE as BY_ROW_FILE};
pub use error::EvaluateError;
pub use stage::{evaluate_stage, EvaluateParams, TABLE_FILES};
