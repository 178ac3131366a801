//! One figure per patient (`closedloop_PTk.png` and `.svg`): hip and knee of both legs over
//! the gait cycle, each controller's mean with a band of ± one standard deviation over the
//! trial's strides.

use crate::stage::Trial;
use dyad_forcefield::{write_figure, PlotError};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const PANELS: [(usize, &str); 4] = [
    (0, "left hip"),
    (1, "left knee"),
    (2, "right hip"),
    (3, "right knee"),
];

fn colour(controller: &str) -> RGBColor {
    match controller {
        "human" => RGBColor(30, 30, 30),
        "oracle" => RGBColor(150, 150, 150),
        "st_known" => RGBColor(31, 119, 180),
        "st_novel" => RGBColor(214, 39, 40),
        "transparent" => RGBColor(44, 160, 44),
        _ => RGBColor(148, 103, 189),
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    trials: &[&Trial],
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
    for (i, t) in trials.iter().enumerate() {
        let x = 10 + 170 * i as i32;
        head.draw(&Rectangle::new(
            [(x, 36), (x + 20, 40)],
            colour(&t.controller).filled(),
        ))
        .map_err(e)?;
        head.draw(&Text::new(
            t.controller.clone(),
            (x + 26, 30),
            ("sans-serif", 15).into_font(),
        ))
        .map_err(e)?;
    }
    for (panel, (joint, name)) in body.split_evenly((2, 2)).iter().zip(PANELS) {
        let values = trials.iter().flat_map(|t| {
            t.metrics
                .cycle_mean_deg
                .iter()
                .zip(&t.metrics.cycle_sd_deg)
                .flat_map(move |(m, s)| [m[joint] - s[joint], m[joint] + s[joint]])
        });
        let (lo, hi) = values
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo < hi {
            (lo - 2.0, hi + 2.0)
        } else {
            (-1.0, 1.0)
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{name} (deg)"), ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..100.0, lo..hi)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("% of the gait cycle")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(e)?;
        for t in trials {
            let c = colour(&t.controller);
            let m = &t.metrics;
            let bins = m.cycle_mean_deg.len().max(1) as f64;
            let at = |i: usize| (i as f64 + 0.5) * 100.0 / bins;
            let upper = m
                .cycle_mean_deg
                .iter()
                .zip(&m.cycle_sd_deg)
                .enumerate()
                .map(|(i, (a, s))| (at(i), a[joint] + s[joint]));
            let lower = m
                .cycle_mean_deg
                .iter()
                .zip(&m.cycle_sd_deg)
                .enumerate()
                .map(|(i, (a, s))| (at(i), a[joint] - s[joint]));
            let band: Vec<(f64, f64)> = upper
                .chain(lower.collect::<Vec<_>>().into_iter().rev())
                .filter(|p| p.1.is_finite())
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, c.mix(0.12).filled())))
                .map_err(e)?;
            let line = m
                .cycle_mean_deg
                .iter()
                .enumerate()
                .map(|(i, a)| (at(i), a[joint]))
                .filter(|p| p.1.is_finite());
            chart
                .draw_series(LineSeries::new(line, c.stroke_width(2)))
                .map_err(e)?;
        }
    }
    root.present().map_err(e)
}

/// `dir/closedloop_<patient>.{png,svg}` of the trials without a fault, one figure per patient.
pub fn plot_patients(dir: &Path, trials: &[Trial]) -> Result<Vec<PathBuf>, PlotError> {
    let mut patients: Vec<&str> = trials.iter().map(|t| t.patient.as_str()).collect();
    patients.dedup();
    let mut files = Vec::new();
    for patient in patients {
        let mine: Vec<&Trial> = trials
            .iter()
            .filter(|t| t.patient == patient && !t.controller.contains('+'))
            .collect();
        let title = format!(
            "{patient}: hip and knee over the gait cycle, mean ± sd of the closed-loop trial's strides"
        );
        files.extend(write_figure(
            dir,
            &format!("closedloop_{patient}"),
            (1200, 860),
            &|a| draw(a, &title, &mine),
            &|a| draw(a, &title, &mine),
        )?);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dyad_sim::trial::{TrialMetrics, CYCLE_BINS};

    fn trial(patient: &str, controller: &str, shift: f64) -> Trial {
        let curve = |i: usize| [10.0 + shift, -20.0 - i as f64, 5.0, -30.0 + shift];
        Trial {
            patient: patient.into(),
            dyad: 1,
            controller: controller.into(),
            fold: None,
            calibration: None,
            metrics: TrialMetrics {
                cycle_mean_deg: (0..CYCLE_BINS).map(curve).collect(),
                cycle_sd_deg: vec![[1.0; 4]; CYCLE_BINS],
                ..Default::default()
            },
            events: Default::default(),
            within_limits: None,
            wall_s: 0.0,
        }
    }

    #[test]
    fn one_png_and_svg_per_patient_without_the_fault_trials() {
        let tmp = tempfile::tempdir().unwrap();
        let trials = [
            trial("PT1", "human", 0.0),
            trial("PT1", "st_known", 1.0),
            trial("PT1", "st_known+stall", 9.0),
            trial("PT2", "human", 0.0),
        ];
        let files = plot_patients(tmp.path(), &trials).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "closedloop_PT1.png",
                "closedloop_PT1.svg",
                "closedloop_PT2.png",
                "closedloop_PT2.svg"
            ]
        );
        let svg = std::fs::read_to_string(tmp.path().join("closedloop_PT1.svg")).unwrap();
        assert!(
            svg.contains("st_known") && !svg.contains("stall") && svg.contains("right knee"),
            "{}",
            &svg[..400]
        );
        assert!(std::fs::metadata(&files[0]).unwrap().len() > 10_000);
    }
}
