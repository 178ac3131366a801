//! The segment and outliers stages on simulated data, through `dyad run`, against truth.json.

mod common;

use common::*;
use std::path::Path;

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn heel_strikes_strides_and_outliers_match_the_simulators_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(
        tmp.path(),
        "strides",
        "name = \"strides\"\n[dataset.simulate]\ndyads = 4\nsessions = 1\nminutes = 3.0\nseed = 11\n[ingest]\n[sync]\n[segment]\n[outliers]\n",
    );
    let art = exp.artifacts.clone();
    let out = exp.run_ok();
    let truth = json(&artifact_of(&art, &out, "simulate").join("truth.json"));
    let sync = json(&artifact_of(&art, &out, "sync").join("sync_report.json"));
    let seg_dir = artifact_of(&art, &out, "segment");
    let seg = json(&seg_dir.join("segment_report.json"));
    let dt = 1.0 / 333.0;

    // Heel strikes: every true patient strike inside an episode (after its first 0.5 s, so a
    // swing precedes it) found within ±2 samples; detections matching no true strike ≤ 1 %.
    let (mut total, mut found, mut detections, mut false_strikes) = (0usize, 0usize, 0usize, 0usize);
    for leg in seg["legs"].as_array().unwrap() {
        let (d, s, side) = (&leg["dyad"], &leg["session"], leg["leg"].as_str().unwrap());
        assert_eq!(leg["source"], "foot_sensor");
        let session = truth["dyads"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| &x["dyad"] == d)
            .unwrap()["sessions"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| &x["session"] == s)
            .unwrap();
        let spans: Vec<(f64, f64)> = sync["sessions"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| &x["dyad"] == d && &x["session"] == s)
            .unwrap()["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["start_s"].as_f64().unwrap(), e["end_s"].as_f64().unwrap()))
            .collect();
        let reference: Vec<f64> = session["heel_strikes"][format!("patient_{side}_s")]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let detected: Vec<f64> = leg["heel_strikes_s"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for r in reference
            .iter()
            .filter(|r| spans.iter().any(|(a, b)| a + 0.5 < **r && **r < b - 0.01))
        {
            total += 1;
            found += detected.iter().any(|d| (d - r).abs() <= 2.0 * dt + 1e-9) as usize;
        }
        detections += detected.len();
        false_strikes += detected
            .iter()
            .filter(|d| !reference.iter().any(|r| (*d - r).abs() <= 2.0 * dt + 1e-9))
            .count();
    }
    let recall = found as f64 / total as f64;
    eprintln!("heel strikes: {found}/{total} within 2 samples, {false_strikes}/{detections} false");
    assert!(total > 500, "{total}");
    assert!(recall >= 0.99, "{found}/{total}");
    assert!(
        false_strikes as f64 <= 0.01 * detections as f64,
        "{false_strikes}/{detections}"
    );

    // The stride table: pairs of a patient stride and the therapist's mirrored leg.
    let strides = dyad_strides::read_strides(&seg_dir.join(dyad_strides::STRIDES_FILE)).unwrap();
    assert_eq!(strides.len(), 2 * seg["pairs"].as_u64().unwrap() as usize);
    for pair in strides.chunks(2) {
        let (p, t) = (&pair[0], &pair[1]);
        assert_eq!(
            (p.owner, t.owner),
            (dyad_strides::Owner::Patient, dyad_strides::Owner::Therapist)
        );
        assert_eq!(p.pair, t.pair);
        assert_eq!(p.leg, t.leg.mirrored());
        assert_eq!((p.start_s, p.duration_s), (t.start_s, t.duration_s));
        assert!((0.5..4.0).contains(&p.duration_s));
        assert_eq!(p.hip_rad.len(), 100);
        assert!(p.k_p_hip_nm_per_rad.is_finite() && p.k_t_knee_nm_per_rad.is_finite());
        // A stride starts at heel strike: hip flexed, knee nearly straight (X2 convention).
        assert!(
            p.hip_rad[0] > 0.0 && p.knee_rad[0] > -0.8,
            "{:?}",
            (p.hip_rad[0], p.knee_rad[0])
        );
    }

    // Outliers: 10 % of each dyad's and leg's pairs removed, together; most abnormal strides
    // among them.
    let out_dir = artifact_of(&art, &out, "outliers");
    let report = json(&out_dir.join("outlier_report.json"));
    for g in report["groups"].as_array().unwrap() {
        let (k, r) = (g["kept"].as_f64().unwrap(), g["removed"].as_f64().unwrap());
        assert!((r / (k + r) - 0.1).abs() < 0.02, "{g}");
    }
    let kept = dyad_strides::read_strides(&out_dir.join(dyad_strides::KEPT_FILE)).unwrap();
    assert_eq!(kept.len(), 2 * report["kept_pairs"].as_u64().unwrap() as usize);
    let mut known = Vec::new();
    for d in truth["dyads"].as_array().unwrap() {
        for s in d["sessions"].as_array().unwrap() {
            for a in s["abnormal_strides"].as_array().unwrap() {
                known.push((
                    d["dyad"].as_u64().unwrap() as u32,
                    a["leg"].as_str().unwrap().to_string(),
                    a["start_s"].as_f64().unwrap(),
                ));
            }
        }
    }
    let segmented: Vec<&dyad_strides::Stride> = strides
        .iter()
        .filter(|s| s.owner == dyad_strides::Owner::Patient)
        .collect();
    let (mut present, mut removed) = (0, 0);
    for (dyad, leg, start) in &known {
        if let Some(s) = segmented
            .iter()
            .find(|s| s.dyad == *dyad && s.leg.name() == leg && (s.start_s - start).abs() <= 0.02)
        {
            present += 1;
            removed += !kept.iter().any(|k| k.pair == s.pair) as usize;
        }
    }
    eprintln!(
        "abnormal strides: {removed}/{present} removed ({} injected)",
        known.len()
    );
    assert!(
        present >= 10,
        "{present} of {} abnormal strides segmented",
        known.len()
    );
    assert!(removed as f64 >= 0.8 * present as f64, "{removed}/{present}");
}
