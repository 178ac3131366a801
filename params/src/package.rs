//! `[package]`: the model shipped to the robot.

use crate::error::ParamError;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackageParams {
    /// "all" (the all-dyads model) or "PT1".."PT8".
    #[serde(default = "default_fold")]
    pub fold: String,
}

fn default_fold() -> String {
    "all".into()
}

impl Default for PackageParams {
    fn default() -> Self {
        PackageParams { fold: default_fold() }
    }
}

impl PackageParams {
    pub fn check(&self) -> Result<(), ParamError> {
        let ok = self.fold == "all"
            || self
                .fold
                .strip_prefix("PT")
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n >= 1);
        if ok {
            Ok(())
        } else {
            Err(ParamError::new(
                "fold",
                format!("{:?}", self.fold),
                "use \"all\" or \"PT1\"..\"PT8\"",
            ))
        }
    }
}
