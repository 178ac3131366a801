use thiserror::Error;

/// Every failure of this crate. Messages name the offending value and say how to fix it.
#[derive(Debug, Error)]
pub enum GmmError {
    #[error("`{name}` = {value}: {fix}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        fix: String,
    },

    #[error(
        "{points} points are too few for {components} components: use at most {points} components \
         or more points"
    )]
    TooFewPoints { points: usize, components: usize },

    #[error("{what}: row {row}, column {column} is {value}: drop or impute non-finite values first")]
    NonFinite {
        what: &'static str,
        row: usize,
        column: usize,
        value: f64,
    },

    #[error("{what}: {problem}")]
    Shape { what: &'static str, problem: String },

    #[error("invalid mixture: {0}")]
    InvalidMixture(String),

    /// `message` says which step failed (linfa's k-means or our EM); `hint` names the parameter
    /// of ours to change.
    #[error("{path}: {message}")]
    Io {
        path: std::path::PathBuf,
        message: String,
    },

    #[error(transparent)]
    Strides(#[from] dyad_strides::StridesError),

    #[error(transparent)]
    MissingInput(#[from] dyad_stage::MissingInput),

    #[error("could not fit {components} components: {message}; {hint}")]
    Fit {
        components: usize,
        message: String,
        hint: &'static str,
    },
}

impl GmmError {
    pub(crate) fn io(path: &std::path::Path, e: impl std::fmt::Display) -> GmmError {
        GmmError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }
}

impl From<dyad_params::ParamError> for GmmError {
    fn from(e: dyad_params::ParamError) -> Self {
        GmmError::InvalidParameter {
            name: e.key,
            value: e.value,
            fix: e.fix,
        }
    }
}
