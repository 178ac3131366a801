//! Full-covariance Gaussian mixtures and Gaussian Mixture Regression (GMR).
//!
//! The mixture is fitted by EM written here, started from linfa-clustering's k-means; densities
//! and the regression E[y | x] are computed in closed form, in log space, so they stay finite far
//! from the data.

mod columns;
mod data;
mod em;
mod error;
mod fit;
mod init;
mod linalg;
mod marginal;
mod mixture;
mod mstep;
mod params;
mod regress;
mod select;
mod stage;

pub use error::GmmError;
pub use fit::fit;
pub use mixture::Mixture;
pub use params::{GmmParams, ValidGmmParams};
pub use select::select_components;
pub use stage::{gmm_stage, mixture_file, read_mixture, JOINTS, OWNERS};

#[cfg(test)]
#[path = "../tests/common/synthetic.rs"]
mod synthetic;
