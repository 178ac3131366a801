//! Line charts as inline SVG, drawn by the server (no script, no library): a fold's training
//! and validation loss per epoch. Each chart carries its numbers as a text alternative.

use maud::{html, Markup};
use std::collections::BTreeMap;

/// A line's points: epoch → value.
pub(crate) type Series = BTreeMap<i64, f64>;

const WIDTH: f64 = 320.0;
const HEIGHT: f64 = 180.0;
/// Room for the axis labels: left, right, top, bottom.
const PAD: (f64, f64, f64, f64) = (48.0, 12.0, 12.0, 34.0);

/// The range `lo..hi` of the finite values of `lines`, widened when flat; `None` without any.
fn range<'a>(lines: impl Iterator<Item = &'a f64>) -> Option<(f64, f64)> {
    let (lo, hi) = lines
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo { 0.0 } else { lo.abs().max(1.0) * 0.05 };
    Some((lo - pad, hi + pad))
}

/// `points` as an SVG polyline's `points` attribute, epochs on x over `epochs`, values on y
/// over `values`.
fn polyline(points: &Series, epochs: (f64, f64), values: (f64, f64)) -> String {
    let (left, right, top, bottom) = PAD;
    let x = |e: f64| left + (e - epochs.0) / (epochs.1 - epochs.0).max(1e-12) * (WIDTH - left - right);
    let y = |v: f64| HEIGHT - bottom - (v - values.0) / (values.1 - values.0) * (HEIGHT - top - bottom);
    points
        .iter()
        .filter(|(_, v)| v.is_finite())
        .map(|(&e, &v)| format!("{:.1},{:.1}", x(e as f64), y(v)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Three significant figures, as an axis says a loss.
fn short(v: f64) -> String {
    if v == 0.0 || (1e-3..1e4).contains(&v.abs()) {
        let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.2e}")
    }
}

/// The training (solid) and validation (dashed) loss of `fold` per epoch, with a table of the
/// same numbers for screen readers and for reading off; `None` without any point.
pub(crate) fn loss_chart(fold: &str, train: &Series, validation: &Series) -> Option<Markup> {
    let (first, last) = train
        .keys()
        .chain(validation.keys())
        .fold((i64::MAX, i64::MIN), |(lo, hi), &e| (lo.min(e), hi.max(e)));
    if first > last {
        return None;
    }
    let epochs = (first as f64, last as f64);
    let values = range(train.values().chain(validation.values()))?;
    let (left, right, top, bottom) = PAD;
    let title = format!("{fold}: training and validation loss per epoch");
    let svg = html! {
        svg.chart viewBox=(format!("0 0 {WIDTH} {HEIGHT}")) role="img" aria-label=(title) data-fold=(fold) {
            title { (title) }
            line.axis x1=(left) y1=(HEIGHT - bottom) x2=(WIDTH - right) y2=(HEIGHT - bottom) {}
            line.axis x1=(left) y1=(top) x2=(left) y2=(HEIGHT - bottom) {}
            text.tick x=(left - 4.0) y=(top + 4.0) text-anchor="end" { (short(values.1)) }
            text.tick x=(left - 4.0) y=(HEIGHT - bottom) text-anchor="end" { (short(values.0)) }
            text.tick x=(left) y=(HEIGHT - bottom + 14.0) text-anchor="middle" { (first) }
            text.tick x=(WIDTH - right) y=(HEIGHT - bottom + 14.0) text-anchor="middle" { (last) }
            text.label x=((left + WIDTH - right) / 2.0) y=(HEIGHT - 4.0) text-anchor="middle" { "epoch" }
            polyline.train points=(polyline(train, epochs, values)) data-points=(train.len()) {}
            polyline.validation points=(polyline(validation, epochs, values)) data-points=(validation.len()) {}
        }
    };
    let rows: std::collections::BTreeSet<i64> = train.keys().chain(validation.keys()).copied().collect();
    let cell = |s: &Series, e: &i64| s.get(e).map_or("–".to_string(), |v| format!("{v:.5}"));
    Some(html! {
        figure.loss {
            (svg)
            figcaption {
                (fold) ": " span.key-train { "training" } " and " span.key-validation { "validation" } " loss (MSE)"
            }
            details {
                summary { "The numbers" }
                table {
                    thead { tr { th scope="col" { "Epoch" } th scope="col" { "Training" } th scope="col" { "Validation" } } }
                    tbody {
                        @for e in &rows {
                            tr { th scope="row" { (e) } td { (cell(train, e)) } td { (cell(validation, e)) } }
                        }
                    }
                }
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_draws_every_point_inside_its_frame() {
        let train: Series = (1..=8).map(|e| (e, 1.0 / e as f64)).collect();
        let validation: Series = (1..=8).map(|e| (e, 1.2 / e as f64)).collect();
        let html = loss_chart("PT3", &train, &validation).unwrap().into_string();
        assert!(html.contains("data-points=\"8\""), "{html}");
        let points = polyline(&train, (1.0, 8.0), (1.0 / 8.0, 1.2));
        for p in points.split(' ') {
            let (x, y) = p.split_once(',').unwrap();
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            assert!(
                (PAD.0..=WIDTH - PAD.1).contains(&x) && (PAD.2..=HEIGHT - PAD.3).contains(&y),
                "{p}"
            );
        }
        assert!(html.contains("<td>0.12500</td>"), "{html}");
    }

    #[test]
    fn no_points_no_chart_and_a_flat_line_still_draws() {
        assert!(loss_chart("all", &Series::new(), &Series::new()).is_none());
        let flat: Series = [(1, 0.5), (2, 0.5)].into();
        assert!(loss_chart("all", &flat, &Series::new()).is_some());
        assert_eq!(short(0.0339), "0.0339");
        assert_eq!(short(12.5), "12.5");
    }
}
