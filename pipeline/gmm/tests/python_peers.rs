//! dyad-gmm against independent implementations on the same data: scikit-learn's
//! GaussianMixture for the fit and the density, the `gmr` package for the regression.

mod common;

use std::path::Path;

use common::{python, scratch, synthetic, write_csv, write_mixture};
use dyad_gmm::{fit, GmmParams, Mixture};
use dyad_tolerance::{GMM_FIT_RELATIVE, GMM_SCORE, GMR_PREDICT};

const POINTS: usize = 3000;

fn data() -> Vec<Vec<f64>> {
    synthetic::truth().sample(POINTS, 1)
}

fn fitted(data: &[Vec<f64>], components: usize) -> Mixture {
    fit(
        data,
        &GmmParams {
            components,
            ..GmmParams::default()
        }
        .validate()
        .unwrap(),
    )
    .unwrap()
}

fn fit_is_as_likely_as_sklearns(components: usize) {
    let dir = scratch(&format!("fit-k{components}"));
    let data = data();
    let csv = dir.join("data.csv");
    write_csv(&csv, &data);
    let ours = fitted(&data, components).mean_log_likelihood(&data);
    let sk = python("sklearn_fit.py", &[&csv, Path::new(&components.to_string())]);
    let sk_score = sk["score"].as_f64().unwrap();
    let rel = (ours - sk_score).abs() / sk_score.abs();
    eprintln!(
        "K = {components}: ours {ours:.6}, sklearn {sk_score:.6} ({sk}), relative difference {rel:.2e}"
    );
    assert!(
        rel <= GMM_FIT_RELATIVE,
        "K = {components}: ours {ours}, sklearn {sk_score}, relative difference {rel}"
    );
}

#[test]
fn fit_mean_log_likelihood_is_within_2_percent_of_sklearn_k4() {
    fit_is_as_likely_as_sklearns(4);
}

#[test]
fn fit_mean_log_likelihood_is_within_2_percent_of_sklearn_k10() {
    fit_is_as_likely_as_sklearns(10);
}

#[test]
fn mean_log_likelihood_equals_sklearn_score_for_the_same_parameters() {
    let dir = scratch("score");
    let data = data();
    let csv = dir.join("data.csv");
    write_csv(&csv, &data);
    // A 10-component fit has small, overlapping components; the truth has 4 broad ones.
    let mixtures = [("fitted", fitted(&data, 10)), ("truth", common::truth_mixture())];
    let files: Vec<_> = mixtures
        .iter()
        .map(|(name, m)| {
            let json = dir.join(format!("{name}.json"));
            write_mixture(&json, m);
            json
        })
        .collect();
    let mut args = vec![csv.as_path()];
    args.extend(files.iter().map(|f| f.as_path()));
    let theirs = python("sklearn_score.py", &args);
    let theirs = theirs["scores"].as_array().unwrap();
    assert_eq!(theirs.len(), mixtures.len());
    for ((name, mixture), sk) in mixtures.iter().zip(theirs) {
        let (ours, sk) = (mixture.mean_log_likelihood(&data), sk.as_f64().unwrap());
        eprintln!(
            "{name}: ours {ours:.15}, sklearn {sk:.15}, |diff| {:.1e}",
            (ours - sk).abs()
        );
        assert!(
            (ours - sk).abs() <= GMM_SCORE,
            "{name}: ours {ours}, sklearn {sk}"
        );
    }
}

#[test]
fn regress_equals_gmr_predict_on_a_grid_reaching_far_from_the_data() {
    let dir = scratch("gmr");
    let data = data();
    let mixture = fitted(&data, 10);
    // The data's z lies within about [-5, 6]²; the grid goes past it, then far out.
    let mut grid: Vec<Vec<f64>> = (0..14)
        .flat_map(|i| {
            (0..14).map(move |j| vec![-9.0 + 18.0 * i as f64 / 13.0, -9.0 + 18.0 * j as f64 / 13.0])
        })
        .collect();
    grid.extend([[30.0, 0.0], [0.0, -30.0], [-40.0, 40.0], [60.0, 55.0]].map(|p| p.to_vec()));
    let (json, csv) = (dir.join("mixture.json"), dir.join("grid.csv"));
    write_mixture(&json, &mixture);
    write_csv(&csv, &grid);
    let theirs = python("gmr_predict.py", &[&json, &csv, Path::new("0,1")]);
    let theirs = theirs["predictions"].as_array().unwrap();
    let ours = mixture.regress_many(&grid, &[0, 1], &[2, 3]).unwrap();
    assert_eq!(theirs.len(), grid.len());
    let mut worst = 0.0f64;
    for ((x, ours), theirs) in grid.iter().zip(&ours).zip(theirs) {
        for (o, t) in ours.iter().zip(theirs.as_array().unwrap()) {
            let t = t.as_f64().unwrap_or(f64::NAN);
            let diff = (o - t).abs();
            assert!(diff <= GMR_PREDICT, "at z = {x:?}: ours {ours:?}, gmr {theirs:?}");
            worst = worst.max(diff);
        }
    }
    eprintln!("GMR on {} points: max |ours - gmr| = {worst:.1e}", grid.len());
}
