//! The PTFF's stride VAE (one per joint): Conv1d encoder to a 2-D latent, Fourier decoder, trained
//! with early stopping; and the PCA-2 baseline it is compared with.

mod error;
mod job;
mod model;
mod params;
mod pca;
mod stage;
mod train;

pub use error::VaeError;
pub use job::vae_stage;
pub use model::{fourier_basis, LATENT_DIMS, STRIDE_SAMPLES};
pub use params::{VaeParams, ValidVaeParams};
pub use pca::Pca;
pub use stage::{run_vae_stage, validation_pairs, StageMetric, StrideInput, VaeStageOutput, JOINTS};
pub use train::{train, EpochReport, Normalisation, TrainedVae, VaeMeta};
