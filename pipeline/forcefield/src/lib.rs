//! The Patient–Therapist Force Field's picture: E[F|z] on a uniform grid over the latents, and
//! the paper's plots as PNG and SVG (no system fonts needed).

mod grid;
mod plot;

pub use grid::{bounds, FieldGrid};
pub use plot::{ellipse, plot_fields, plot_latents, FieldPanel, Glyph, Group, LatentPoint, PlotError};
