//! Heel strikes on real human treadmill gait (../shared/data/real-gait/, Fukuchi et al. 2018):
//! the belt force as the foot sensor, compared with the force-plate events made by the people
//! who converted the data; and the kinematics-only fallback on the same trials.

use dyad_strides::{contact_from_force, heel_strikes, heel_strikes_from_kinematics};
use std::path::PathBuf;

const RATE_HZ: f64 = 150.0;
const TRIALS: [&str; 2] = ["fukuchi_WBDS19walkT01", "fukuchi_WBDS42walkT03"];

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real-gait")
}

struct Trial {
    time: Vec<f64>,
    /// left_hip, left_knee, right_hip, right_knee, left_force, right_force
    cols: Vec<Vec<f64>>,
    /// (side, heel strike time)
    events: Vec<(String, f64)>,
}

fn load(name: &str) -> Trial {
    let text = std::fs::read_to_string(data_dir().join(format!("{name}.csv"))).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "time,left_hip,left_knee,right_hip,right_knee,left_force,right_force"
    );
    let mut time = Vec::new();
    let mut cols = vec![Vec::new(); 6];
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        time.push(v[0]);
        for (c, x) in cols.iter_mut().zip(&v[1..]) {
            c.push(*x);
        }
    }
    let ev = std::fs::read_to_string(data_dir().join(format!("{name}.events.csv"))).unwrap();
    let events = ev
        .lines()
        .skip(1)
        .map(|l| {
            let (side, t) = l.split_once(',').unwrap();
            (side.to_string(), t.parse().unwrap())
        })
        .collect();
    Trial { time, cols, events }
}

/// (reference strikes, matched within tolerance, detections matching none)
fn score(reference: &[f64], detected: &[f64], tolerance_s: f64) -> (usize, usize, usize) {
    let matched = reference
        .iter()
        .filter(|r| detected.iter().any(|d| (d - *r).abs() <= tolerance_s))
        .count();
    let first = reference.iter().copied().fold(f64::INFINITY, f64::min) - 0.5;
    let last = reference.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.5;
    let false_strikes = detected
        .iter()
        .filter(|d| (first..=last).contains(*d) && !reference.iter().any(|r| (*d - r).abs() <= tolerance_s))
        .count();
    (reference.len(), matched, false_strikes)
}

#[test]
fn force_plate_heel_strikes_match_the_reference_within_20_ms() {
    let (mut total, mut matched, mut false_strikes) = (0, 0, 0);
    for name in TRIALS {
        let t = load(name);
        for (side, force) in [("left", &t.cols[4]), ("right", &t.cols[5])] {
            let contact = contact_from_force(force);
            let samples = (0.1 * RATE_HZ) as usize;
            let detected: Vec<f64> = heel_strikes(&contact, samples, samples)
                .iter()
                .map(|&i| t.time[i])
                .collect();
            let reference: Vec<f64> = t.events.iter().filter(|e| e.0 == side).map(|e| e.1).collect();
            let (n, m, f) = score(&reference, &detected, 0.020);
            eprintln!("{name} {side}: {m}/{n} within 20 ms, {f} false");
            total += n;
            matched += m;
            false_strikes += f;
        }
    }
    let rate = matched as f64 / total as f64;
    eprintln!(
        "force plate: {matched}/{total} = {:.1} % within 20 ms, {false_strikes} false",
        100.0 * rate
    );
    assert!(rate >= 0.95, "{matched}/{total}");
    assert!(
        false_strikes as f64 <= 0.01 * total as f64,
        "{false_strikes} false strikes"
    );
}

#[test]
fn the_kinematic_fallback_finds_strides_on_real_gait() {
    let (mut total, mut matched, mut false_strikes) = (0, 0, 0);
    for name in TRIALS {
        let t = load(name);
        for (side, hip, knee) in [
            ("left", &t.cols[0], &t.cols[1]),
            ("right", &t.cols[2], &t.cols[3]),
        ] {
            let detected: Vec<f64> = heel_strikes_from_kinematics(hip, knee, RATE_HZ, 0.5)
                .iter()
                .map(|&i| t.time[i])
                .collect();
            let reference: Vec<f64> = t.events.iter().filter(|e| e.0 == side).map(|e| e.1).collect();
            let (n, m, f) = score(&reference, &detected, 0.060);
            eprintln!("{name} {side}: {m}/{n} within 60 ms, {f} false");
            total += n;
            matched += m;
            false_strikes += f;
        }
    }
    let rate = matched as f64 / total as f64;
    eprintln!(
        "kinematics: {matched}/{total} = {:.1} % within 60 ms, {false_strikes} false",
        100.0 * rate
    );
    assert!(rate >= 0.9, "{matched}/{total}");
}
