use thiserror::Error;

/// Every failure of this crate. Messages name the offending value and say how to fix it.
#[derive(Debug, Clone, Error)]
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
    #[error("could not fit {components} components: {message}; {hint}")]
    Fit {
        components: usize,
        message: String,
        hint: &'static str,
    },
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
