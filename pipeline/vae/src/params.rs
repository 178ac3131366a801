//! VAE hyper-parameters, validated before anything is trained: the `[vae]` table of
//! `dyad-params`, the one definition of its fields, defaults and ranges.

pub use dyad_params::vae::VaeParams;

/// VAE parameters that passed [`VaeParams::validate`].
pub type ValidVaeParams = dyad_params::Valid<VaeParams>;
