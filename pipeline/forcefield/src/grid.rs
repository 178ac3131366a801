//! A uniform grid over the latents and the field evaluated on it.

use serde::{Deserialize, Serialize};

/// `nx × ny` points spanning min..max of the latents, and the force at each (row-major, y
/// outer).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldGrid {
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    pub force: Vec<[f64; 2]>,
}

/// Bounding box `[x_min, x_max, y_min, y_max]` of points.
pub fn bounds(points: &[[f64; 2]]) -> [f64; 4] {
    let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
    for p in points {
        b[0] = b[0].min(p[0]);
        b[1] = b[1].max(p[0]);
        b[2] = b[2].min(p[1]);
        b[3] = b[3].max(p[1]);
    }
    b
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| a + (b - a) * i as f64 / (n.max(2) - 1) as f64)
        .collect()
}

impl FieldGrid {
    /// Evaluates `field` on an `n × n` grid over `bounds`.
    pub fn evaluate(bounds: [f64; 4], n: usize, field: &mut dyn FnMut([f64; 2]) -> [f64; 2]) -> FieldGrid {
        let (xs, ys) = (
            linspace(bounds[0], bounds[1], n),
            linspace(bounds[2], bounds[3], n),
        );
        let force = ys
            .iter()
            .flat_map(|&y| xs.iter().map(move |&x| [x, y]))
            .map(field)
            .collect();
        FieldGrid { xs, ys, force }
    }

    pub fn at(&self, ix: usize, iy: usize) -> ([f64; 2], [f64; 2]) {
        ([self.xs[ix], self.ys[iy]], self.force[iy * self.xs.len() + ix])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_spans_the_bounds_and_evaluates_row_major() {
        let g = FieldGrid::evaluate([0.0, 1.0, -1.0, 1.0], 3, &mut |z| [z[0], 2.0 * z[1]]);
        assert_eq!(g.xs, vec![0.0, 0.5, 1.0]);
        assert_eq!(g.ys, vec![-1.0, 0.0, 1.0]);
        assert_eq!(g.at(2, 0), ([1.0, -1.0], [1.0, -2.0]));
        assert_eq!(bounds(&[[1.0, 5.0], [-2.0, 3.0]]), [-2.0, 1.0, 3.0, 5.0]);
    }
}
