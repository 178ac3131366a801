//! The Synthetic Therapist's rMSE by output row. Row r of a window has seen its first r + 1
//! input samples (the recurrence is causal) and predicts the therapist `target_offset + r`
//! samples after the newest input, so the first rows say what a short history costs and the
//! rows from `-target_offset` on are the robot node's horizons.

use dyad_stage::Metric;
use std::fmt::Write;

/// Rows whose rMSE is reported together: `rows` inclusive, and the node's horizon for a
/// single row at or after the newest input.
#[derive(Clone, Debug, PartialEq)]
pub struct Band {
    pub first: usize,
    pub last: usize,
    pub horizon: Option<i64>,
}

impl Band {
    pub fn label(&self) -> String {
        if self.first == self.last {
            self.first.to_string()
        } else {
            format!("{}-{}", self.first, self.last)
        }
    }
}

/// Rows of the first output alone (one input seen), the warm-up rows up to 9, the rest, and
/// the first and last horizon rows on their own (`target_offset` is validated to
/// `-(window - 1)..`, so the last row is always a horizon).
pub fn bands(window: usize, target_offset: i64) -> Vec<Band> {
    let span = |first: usize, last: usize| Band {
        first,
        last,
        horizon: None,
    };
    let mut out = vec![span(0, 0)];
    let warm = 10.min(window);
    if warm > 1 {
        out.push(span(1, warm - 1));
    }
    if window > warm {
        out.push(span(warm, window - 1));
    }
    let first_horizon = (-target_offset).max(0) as usize;
    for row in [first_horizon, window - 1] {
        if row < window && !out.iter().any(|b| b.first == row && b.last == row) {
            out.push(span(row, row));
        }
    }
    for b in out.iter_mut().filter(|b| b.first == b.last) {
        let h = target_offset + b.first as i64;
        b.horizon = (h >= 0).then_some(h);
    }
    out
}

/// Per joint (4 positions then 4 velocities, raw units) the rMSE pooled over the band's rows.
fn pooled(by_row: &[[f64; 8]], band: &Band) -> [f64; 8] {
    let rows = &by_row[band.first..=band.last];
    std::array::from_fn(|f| (rows.iter().map(|r| r[f] * r[f]).sum::<f64>() / rows.len() as f64).sqrt())
}

/// `st_rmse_rows` metrics of one fold: per band and quantity the mean over the four joints,
/// in deg and deg/s, like the table's averages.
pub fn metrics(fold: &str, by_row: &[[f64; 8]], bands: &[Band]) -> Vec<Metric> {
    let mut out = Vec::new();
    for band in bands {
        let p = pooled(by_row, band);
        for (q, (quantity, unit)) in [("position", "deg"), ("velocity", "deg/s")]
            .into_iter()
            .enumerate()
        {
            let mean = p[4 * q..4 * q + 4].iter().map(|v| v.to_degrees()).sum::<f64>() / 4.0;
            let mut m = Metric::new("st_rmse_rows", mean)
                .label("fold", fold)
                .label("rows", band.label())
                .label("quantity", quantity)
                .label("unit", unit);
            if let Some(h) = band.horizon {
                m = m.label("horizon", h);
            }
            out.push(m);
        }
    }
    out
}

pub const CSV_FILE: &str = "rmse_by_row.csv";

/// Every fold's rMSE per output row and joint, deg and deg/s.
pub fn csv(folds: &[(String, Vec<[f64; 8]>)], target_offset: i64) -> String {
    let mut s = String::from(
        "fold,row,inputs_seen,target_offset_samples,position_j1_deg,position_j2_deg,position_j3_deg,position_j4_deg,\
         velocity_j1_deg_s,velocity_j2_deg_s,velocity_j3_deg_s,velocity_j4_deg_s\n",
    );
    for (fold, rows) in folds {
        for (r, v) in rows.iter().enumerate() {
            let _ = write!(s, "{fold},{r},{},{}", r + 1, target_offset + r as i64);
            for x in v {
                let _ = write!(s, ",{:.6}", x.to_degrees());
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_window_has_five_bands_with_its_first_and_last_horizon() {
        let b = bands(50, -24);
        let labels: Vec<String> = b.iter().map(Band::label).collect();
        assert_eq!(labels, ["0", "1-9", "10-49", "24", "49"]);
        assert_eq!(b[3].horizon, Some(0));
        assert_eq!(b[4].horizon, Some(25));
        assert!(b[..3].iter().all(|b| b.horizon.is_none()));
    }

    #[test]
    fn short_windows_and_other_offsets_drop_the_bands_they_lack() {
        let labels = |w, o| bands(w, o).iter().map(Band::label).collect::<Vec<_>>();
        assert_eq!(labels(5, -2), ["0", "1-4", "2", "4"]);
        // Targets from t - 49: only the last row is a horizon; from t + 5: row 0 already is.
        assert_eq!(labels(50, -49), ["0", "1-9", "10-49", "49"]);
        let late = bands(50, 5);
        assert_eq!(
            late.iter().map(Band::label).collect::<Vec<_>>(),
            ["0", "1-9", "10-49", "49"]
        );
        assert_eq!((late[0].horizon, late[3].horizon), (Some(5), Some(54)));
        assert_eq!(labels(1, 0), ["0"]);
    }

    #[test]
    fn a_band_pools_squared_errors_and_metrics_average_the_joints() {
        let mut rows = vec![[0.0; 8]; 3];
        rows[1] = [3f64.to_radians(); 8];
        rows[2] = [4f64.to_radians(); 8];
        let band = Band {
            first: 1,
            last: 2,
            horizon: None,
        };
        let p = pooled(&rows, &band);
        assert!((p[0].to_degrees() - 12.5f64.sqrt()).abs() < 1e-12);
        let m = metrics("all", &rows, &[band]);
        assert_eq!(m.len(), 2);
        assert!((m[0].value - 12.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(m[0].labels["rows"], "1-2");
        assert!(!m[0].labels.contains_key("horizon"));
        let text = csv(&[("all".into(), rows)], -24);
        assert_eq!(text.lines().count(), 4);
        assert!(
            text.lines().nth(3).unwrap().starts_with("all,2,3,-22,4.000000,"),
            "{text}"
        );
    }
}
