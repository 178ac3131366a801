//! Full-covariance Gaussian mixtures and Gaussian Mixture Regression (GMR).
//!
//! The mixture is fitted by linfa-clustering's EM; densities and the regression E[y | x] are
//! computed here in closed form, in log space, so they stay finite far from the data.

mod data;
mod error;
mod fit;
mod linalg;
mod marginal;
mod mixture;
mod params;
mod regress;
mod select;

pub use error::GmmError;
pub use fit::fit;
pub use mixture::Mixture;
pub use params::{GmmParams, ValidGmmParams};
pub use select::select_components;

#[cfg(test)]
#[path = "../tests/common/synthetic.rs"]
mod synthetic;
