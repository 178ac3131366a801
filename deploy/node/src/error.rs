use std::path::PathBuf;

/// Everything that can stop the node, a replay or packaging. Messages name the file or field
/// and the fix.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("bundle {path}: {message}")]
    Bundle { path: PathBuf, message: String },

    /// A manifest that is not one of the bundle format (its message names the file and field).
    #[error("bundle {0}")]
    Manifest(dyad_bundle::BundleError),

    #[error(
        "refusing to start: {model} does not reproduce its golden vectors in {golden} (max |diff| {max_abs_diff:e}, \
         tolerance {tolerance:e}{sha}); the file is corrupt or was built for another libtorch — rebuild the bundle",
        sha = sha_note(.sha256, .expected_sha256)
    )]
    Golden {
        model: PathBuf,
        golden: PathBuf,
        max_abs_diff: f32,
        tolerance: f32,
        sha256: String,
        expected_sha256: Option<String>,
    },

    #[error("refusing to start: {0}")]
    Model(#[from] dyad_torchscript::ModelError),

    #[error("parameter `{key}` = {value}: {fix}")]
    Param { key: String, value: String, fix: String },

    #[error("parameter file {path}: {message}")]
    ParamFile { path: PathBuf, message: String },

    #[error("ROS 2 / DDS: {0}")]
    Dds(String),

    #[error("replay input {path}: {message}")]
    Replay { path: PathBuf, message: String },

    #[error("MCAP output {path}: {message}")]
    Record { path: PathBuf, message: String },

    #[error("package {path}: {message}")]
    Package { path: PathBuf, message: String },

    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn sha_note(got: &str, expected: &Option<String>) -> String {
    match expected {
        Some(e) if e != got => format!("; sha256 {got} but the golden file expects {e}"),
        _ => String::new(),
    }
}

impl NodeError {
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> NodeError {
        let path = path.into();
        move |source| NodeError::Io { path, source }
    }

    pub fn param(key: &str, value: impl std::fmt::Display, fix: impl Into<String>) -> NodeError {
        NodeError::Param {
            key: key.into(),
            value: value.to_string(),
            fix: fix.into(),
        }
    }
}
