/// What the forcefield stage can fail on: its inputs (latents, VAE, mixtures), a regression
/// off the mixture's support, or writing a file.
#[derive(Debug, thiserror::Error)]
pub enum ForcefieldError {
    #[error(transparent)]
    Plot(#[from] crate::PlotError),
    #[error(transparent)]
    Strides(#[from] dyad_strides::StridesError),
    #[error(transparent)]
    Vae(#[from] dyad_vae::VaeError),
    #[error(transparent)]
    Gmm(#[from] dyad_gmm::GmmError),
    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),
    #[error("regressing the {joint} {owner} field: {message}")]
    Regress {
        joint: &'static str,
        owner: &'static str,
        message: String,
    },
    #[error("{path}: {message}")]
    Io {
        path: std::path::PathBuf,
        message: String,
    },
}
