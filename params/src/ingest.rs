//! `[ingest]`.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IngestParams {
    /// Go on past a file that cannot be read (it is reported), instead of failing the job.
    #[serde(default)]
    pub keep_going: bool,
}
