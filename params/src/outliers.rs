//! `[outliers]`: abnormal strides removed by percentile.

use crate::error::{finite, ParamError};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutlierParams {
    /// Pairs whose score is above this percentile of their dyad and leg are removed.
    #[serde(default = "default_percentile")]
    pub percentile: f64,
}

fn default_percentile() -> f64 {
    90.0
}

impl Default for OutlierParams {
    fn default() -> Self {
        OutlierParams {
            percentile: default_percentile(),
        }
    }
}

impl OutlierParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let p = self.percentile;
        finite(
            "percentile",
            p,
            (50.0..=100.0).contains(&p),
            "use 50 to 100 (the paper removes strides outside the 90th percentile: 90)",
        )
    }
}
