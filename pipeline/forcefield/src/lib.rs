//! The Patient–Therapist Force Field's stage and picture: E[F|z] on a uniform grid over the
//! latents, and the paper's plots as PNG and SVG (no system fonts needed).

mod error;
mod grid;
mod plot;
mod stage;

pub use error::ForcefieldError;
pub use grid::{bounds, FieldGrid};
pub use plot::{
    both as write_figure, ellipse, plot_fields, plot_latents, DrawPng, DrawSvg, FieldPanel, Glyph, Group,
    LatentPoint, PlotError,
};
pub use stage::{forcefield_stage, FIELDS_FILE};
