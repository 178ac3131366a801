//! `[forcefield]`: the force-field grid and the plots.

use crate::error::ParamError;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForcefieldParams {
    /// Grid points per axis for E[F|z].
    #[serde(default = "default_grid")]
    pub grid_points: usize,
    /// Decoded stride glyphs per axis.
    #[serde(default = "default_glyphs")]
    pub glyph_points: usize,
}

fn default_grid() -> usize {
    20
}
fn default_glyphs() -> usize {
    5
}

impl Default for ForcefieldParams {
    fn default() -> Self {
        ForcefieldParams {
            grid_points: default_grid(),
            glyph_points: default_glyphs(),
        }
    }
}

impl ForcefieldParams {
    pub fn check(&self) -> Result<(), ParamError> {
        if !(3..=200).contains(&self.grid_points) {
            return Err(ParamError::new(
                "grid_points",
                self.grid_points,
                "use 3..=200 (20 is readable)",
            ));
        }
        if !(2..=20).contains(&self.glyph_points) {
            return Err(ParamError::new(
                "glyph_points",
                self.glyph_points,
                "use 2..=20 (5 is readable)",
            ));
        }
        Ok(())
    }
}
