//! The paper's Fig. 2, drawn with plotters as PNG and SVG: the latent scatter of each dyad with
//! 2σ ellipses (blue: patient left, light blue: patient right, green: therapist right, light
//! green: therapist left — the coupling is mirrored), and quiver force fields with strides
//! decoded at a coarse sub-grid drawn as glyphs.

use crate::grid::{bounds, FieldGrid};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    pub path: PathBuf,
    pub message: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Group {
    PatientLeft,
    PatientRight,
    TherapistRight,
    TherapistLeft,
}

impl Group {
    pub const ALL: [Group; 4] = [
        Group::PatientLeft,
        Group::PatientRight,
        Group::TherapistRight,
        Group::TherapistLeft,
    ];

    fn colour(self) -> RGBColor {
        match self {
            Group::PatientLeft => RGBColor(31, 90, 200),
            Group::PatientRight => RGBColor(120, 180, 240),
            Group::TherapistRight => RGBColor(20, 140, 60),
            Group::TherapistLeft => RGBColor(140, 215, 130),
        }
    }

    fn label(self) -> &'static str {
        match self {
            Group::PatientLeft => "patient left",
            Group::PatientRight => "patient right",
            Group::TherapistRight => "therapist right",
            Group::TherapistLeft => "therapist left",
        }
    }
}

pub struct LatentPoint {
    pub dyad: u32,
    pub group: Group,
    pub z: [f64; 2],
}

/// A stride decoded at a latent point, drawn as a small curve centred there.
pub struct Glyph {
    pub z: [f64; 2],
    pub stride_rad: Vec<f64>,
}

pub struct FieldPanel<'a> {
    pub title: String,
    pub grid: &'a FieldGrid,
    /// The strides' latents, drawn faintly behind the arrows.
    pub points: &'a [[f64; 2]],
    pub glyphs: &'a [Glyph],
}

fn font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
                .map_err(|_| "the bundled DejaVuSans.ttf is not a valid font".to_string())
        })
        .clone()
}

fn padded(b: [f64; 4]) -> [f64; 4] {
    let (dx, dy) = ((b[1] - b[0]).max(1e-6) * 0.08, (b[3] - b[2]).max(1e-6) * 0.08);
    [b[0] - dx, b[1] + dx, b[2] - dy, b[3] + dy]
}

/// The 2σ ellipse of points, as a closed polygon (none for fewer than 3 points).
pub fn ellipse(points: &[[f64; 2]], sigmas: f64) -> Vec<(f64, f64)> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return vec![];
    }
    let (mx, my) = (
        points.iter().map(|p| p[0]).sum::<f64>() / n,
        points.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        sxx += (p[0] - mx).powi(2) / (n - 1.0);
        syy += (p[1] - my).powi(2) / (n - 1.0);
        sxy += (p[0] - mx) * (p[1] - my) / (n - 1.0);
    }
    // Eigen-decomposition of the 2x2 covariance.
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(0.0));
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let (c, s) = (angle.cos(), angle.sin());
    (0..=64)
        .map(|k| {
            let t = 2.0 * std::f64::consts::PI * k as f64 / 64.0;
            let (u, v) = (sigmas * l1.sqrt() * t.cos(), sigmas * l2.sqrt() * t.sin());
            (mx + c * u - s * v, my + s * u + c * v)
        })
        .collect()
}

fn draw_latents<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    points: &[LatentPoint],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    root.fill(&WHITE).map_err(e)?;
    let (head, body) = root.split_vertically(50);
    head.draw(&Text::new(
        title.to_string(),
        (10, 8),
        ("sans-serif", 22).into_font(),
    ))
    .map_err(e)?;
    for (i, g) in Group::ALL.iter().enumerate() {
        let x = 420 + 190 * i as i32;
        head.draw(&Circle::new((x, 20), 6, g.colour().filled()))
            .map_err(e)?;
        head.draw(&Text::new(
            g.label(),
            (x + 12, 12),
            ("sans-serif", 16).into_font(),
        ))
        .map_err(e)?;
    }
    let dyads: BTreeSet<u32> = points.iter().map(|p| p.dyad).collect();
    let cols = dyads.len().clamp(1, 4);
    let rows = dyads.len().div_ceil(cols).max(1);
    // Shared axes, so distances are comparable between dyads.
    let all: Vec<[f64; 2]> = points.iter().map(|p| p.z).collect();
    let b = padded(bounds(&all));
    for (panel, dyad) in body.split_evenly((rows, cols)).iter().zip(&dyads) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("dyad {dyad}"), ("sans-serif", 16))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(34)
            .build_cartesian_2d(b[0]..b[1], b[2]..b[3])
            .map_err(e)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(4)
            .y_labels(4)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(e)?;
        for g in Group::ALL {
            let zs: Vec<[f64; 2]> = points
                .iter()
                .filter(|p| p.dyad == *dyad && p.group == g)
                .map(|p| p.z)
                .collect();
            let c = g.colour();
            chart
                .draw_series(
                    zs.iter()
                        .map(|z| Circle::new((z[0], z[1]), 2, c.mix(0.55).filled())),
                )
                .map_err(e)?;
            chart
                .draw_series(LineSeries::new(ellipse(&zs, 2.0), c.stroke_width(2)))
                .map_err(e)?;
        }
    }
    root.present().map_err(e)
}

fn draw_fields<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[FieldPanel],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("{e:?}");
    root.fill(&WHITE).map_err(e)?;
    for (area, p) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels) {
        let g = p.grid;
        let b = padded([g.xs[0], g.xs[g.xs.len() - 1], g.ys[0], g.ys[g.ys.len() - 1]]);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(24)
            .y_label_area_size(36)
            .build_cartesian_2d(b[0]..b[1], b[2]..b[3])
            .map_err(e)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(5)
            .y_labels(5)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(
                p.points
                    .iter()
                    .map(|z| Circle::new((z[0], z[1]), 1, RGBColor(170, 170, 170).filled())),
            )
            .map_err(e)?;
        // Arrows: the longest spans 90 % of a grid cell.
        let cell = ((g.xs[1] - g.xs[0]).abs()).min((g.ys[1] - g.ys[0]).abs());
        let longest = g
            .force
            .iter()
            .map(|f| f[0].hypot(f[1]))
            .fold(0.0, f64::max)
            .max(1e-12);
        let scale = 0.9 * cell / longest;
        let arrow = RGBColor(200, 40, 40);
        for iy in 0..g.ys.len() {
            for ix in 0..g.xs.len() {
                let (z, f) = g.at(ix, iy);
                let (dx, dy) = (f[0] * scale, f[1] * scale);
                let tip = (z[0] + dx, z[1] + dy);
                let len = dx.hypot(dy);
                if len < 1e-12 {
                    continue;
                }
                let (ux, uy) = (dx / len, dy / len);
                let h = 0.3 * len;
                let head = |sign: f64| {
                    let (c, s) = (0.5f64.cos(), sign * 0.5f64.sin());
                    (tip.0 - h * (c * ux - s * uy), tip.1 - h * (s * ux + c * uy))
                };
                chart
                    .draw_series(LineSeries::new([(z[0], z[1]), tip], arrow.stroke_width(1)))
                    .map_err(e)?;
                chart
                    .draw_series(LineSeries::new(
                        [head(1.0), tip, head(-1.0)],
                        arrow.stroke_width(1),
                    ))
                    .map_err(e)?;
            }
        }
        // Stride glyphs: each decoded stride in a box of 60 % x 35 % of the glyph spacing.
        if p.glyphs.len() > 1 {
            let (lo, hi) = p
                .glyphs
                .iter()
                .flat_map(|gl| gl.stride_rad.iter())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(*v), b.max(*v))
                });
            let spacing = {
                let gz: Vec<[f64; 2]> = p.glyphs.iter().map(|gl| gl.z).collect();
                let gb = bounds(&gz);
                let n = (p.glyphs.len() as f64).sqrt().max(2.0) - 1.0;
                ((gb[1] - gb[0]) / n, (gb[3] - gb[2]) / n)
            };
            let (w, hgt) = (0.6 * spacing.0, 0.35 * spacing.1);
            for gl in p.glyphs {
                let n = gl.stride_rad.len().max(2) as f64;
                let pts: Vec<(f64, f64)> = gl
                    .stride_rad
                    .iter()
                    .enumerate()
                    .map(|(k, v)| {
                        let t = k as f64 / (n - 1.0) - 0.5;
                        let y = (v - lo) / (hi - lo).max(1e-12) - 0.5;
                        (gl.z[0] + w * t, gl.z[1] + hgt * y)
                    })
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, BLACK.stroke_width(2)))
                    .map_err(e)?;
            }
        }
    }
    root.present().map_err(e)
}

/// Draws a figure on one backend; errors as text.
pub type DrawPng<'f> = dyn for<'b> Fn(&DrawingArea<BitMapBackend<'b>, Shift>) -> Result<(), String> + 'f;
pub type DrawSvg<'f> = dyn for<'b> Fn(&DrawingArea<SVGBackend<'b>, Shift>) -> Result<(), String> + 'f;

/// Writes `dir/{stem}.png` and `dir/{stem}.svg`, each atomically, with the bundled font
/// registered as "sans-serif": every figure of the project goes through here.
pub fn both(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    draw_png: &DrawPng,
    draw_svg: &DrawSvg,
) -> Result<Vec<PathBuf>, PlotError> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let err = |path: &Path, message: String| PlotError {
        path: path.into(),
        message,
    };
    font().map_err(|m| err(&png, m))?;
    // Through the one crash-safe writer: a killed plot leaves no half PNG.
    let png_at =
        |tmp: &Path| draw_png(&BitMapBackend::new(tmp, size).into_drawing_area()).map_err(|m| err(&png, m));
    dyad_files::write_with(&png, png_at, |e| err(&png, e.to_string()))?;
    let svg_at =
        |tmp: &Path| draw_svg(&SVGBackend::new(tmp, size).into_drawing_area()).map_err(|m| err(&svg, m));
    dyad_files::write_with(&svg, svg_at, |e| err(&svg, e.to_string()))?;
    Ok(vec![png, svg])
}

/// The latent scatter of every dyad for one joint.
pub fn plot_latents(
    dir: &Path,
    stem: &str,
    title: &str,
    points: &[LatentPoint],
) -> Result<Vec<PathBuf>, PlotError> {
    let dyads = points.iter().map(|p| p.dyad).collect::<BTreeSet<_>>().len();
    let rows = dyads.div_ceil(4).max(1) as u32;
    both(
        dir,
        stem,
        (1600, 50 + 360 * rows),
        &|a| draw_latents(a, title, points),
        &|a| draw_latents(a, title, points),
    )
}

/// Force-field panels side by side (the paper: patient hip, therapist hip, patient knee,
/// therapist knee).
pub fn plot_fields(dir: &Path, stem: &str, panels: &[FieldPanel]) -> Result<Vec<PathBuf>, PlotError> {
    both(
        dir,
        stem,
        (460 * panels.len().max(1) as u32, 480),
        &|a| draw_fields(a, panels),
        &|a| draw_fields(a, panels),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ellipse_of_an_axis_aligned_cloud_has_its_2_sigma_radii() {
        // Points at (±3, 0) and (0, ±1), repeated: var_x = 4.5·(n-1)/n…, exact radii checked
        // against the covariance computed the same way.
        let pts: Vec<[f64; 2]> = [[3.0, 0.0], [-3.0, 0.0], [0.0, 1.0], [0.0, -1.0]].repeat(25);
        let n = pts.len() as f64;
        let vx = pts.iter().map(|p| p[0] * p[0]).sum::<f64>() / (n - 1.0);
        let vy = pts.iter().map(|p| p[1] * p[1]).sum::<f64>() / (n - 1.0);
        let e = ellipse(&pts, 2.0);
        let max_x = e.iter().map(|p| p.0.abs()).fold(0.0, f64::max);
        let max_y = e.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
        assert!((max_x - 2.0 * vx.sqrt()).abs() < 1e-9, "{max_x}");
        assert!((max_y - 2.0 * vy.sqrt()).abs() < 0.01, "{max_y}");
        assert!(ellipse(&pts[..2], 2.0).is_empty());
    }

    #[test]
    fn plots_are_written_as_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("dyad-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pts: Vec<LatentPoint> = (0..200)
            .map(|i| LatentPoint {
                dyad: 1 + (i % 2) as u32,
                group: Group::ALL[i % 4],
                z: [(i as f64 * 0.1).sin() + (i % 4) as f64, (i as f64 * 0.37).cos()],
            })
            .collect();
        let files = plot_latents(&dir, "latents", "hip latents", &pts).unwrap();
        let grid = FieldGrid::evaluate([-1.0, 1.0, -1.0, 1.0], 8, &mut |z| [-z[1], z[0]]);
        let z: Vec<[f64; 2]> = pts.iter().map(|p| p.z).collect();
        let glyphs = vec![
            Glyph {
                z: [-0.5, -0.5],
                stride_rad: (0..100).map(|k| (k as f64 * 0.0628).sin()).collect(),
            },
            Glyph {
                z: [0.5, 0.5],
                stride_rad: (0..100).map(|k| (k as f64 * 0.0628).cos()).collect(),
            },
        ];
        let panel = FieldPanel {
            title: "patient hip".into(),
            grid: &grid,
            points: &z,
            glyphs: &glyphs,
        };
        let more = plot_fields(&dir, "fields", &[panel]).unwrap();
        for f in files.iter().chain(&more) {
            let bytes = std::fs::read(f).unwrap();
            assert!(bytes.len() > 1000, "{}", f.display());
        }
        assert_eq!(&std::fs::read(&files[0]).unwrap()[..4], b"\x89PNG");
        assert!(String::from_utf8(std::fs::read(&files[1]).unwrap())
            .unwrap()
            .contains("<svg"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
