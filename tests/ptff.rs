//! The PTFF stages after segmentation (vae so far) through `dyad run`, on simulated data.

mod common;

use common::*;
use std::collections::BTreeMap;

fn metric(rows: &[dyad_store::MetricRow], key: &str, labels: &[(&str, &str)]) -> f64 {
    let want: BTreeMap<String, String> = labels
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    rows.iter()
        .find(|m| {
            m.key == key && serde_json::from_str::<BTreeMap<String, String>>(&m.labels).unwrap() == want
        })
        .unwrap_or_else(|| panic!("no metric {key} {labels:?}"))
        .value
}

#[test]
fn vae_beats_pca2_and_the_force_field_is_fitted_and_plotted() {
    let tmp = tempfile::tempdir().unwrap();
    let exp = Experiment::write(
        tmp.path(),
        "ptff",
        "name = \"ptff\"\n[dataset.simulate]\ndyads = 4\nsessions = 1\nminutes = 2.0\n[ingest]\n[sync]\n[segment]\n[outliers]\n\
         [vae]\nmax_epochs = 150\npatience = 20\nbatch_size = 64\nlearning_rate = 0.003\n\
         [gmm]\ncomponents = 6\n[forcefield]\n",
    );
    let (art, db) = (exp.artifacts.clone(), exp.db.clone());
    let out = exp.run_ok();
    let store = dyad_store::Store::open(&db).unwrap();
    let m = store.metrics(1).unwrap();
    for labels in [
        vec![("split", "validation"), ("unit", "deg")],
        vec![("joint", "hip"), ("split", "validation"), ("unit", "deg")],
        vec![("joint", "knee"), ("split", "validation"), ("unit", "deg")],
    ] {
        let (vae, pca) = (metric(&m, "vae_rmse", &labels), metric(&m, "pca2_rmse", &labels));
        eprintln!("{labels:?}: VAE {vae:.2} deg, PCA-2 {pca:.2} deg");
        assert!(vae < pca, "{labels:?}: VAE {vae} vs PCA-2 {pca}");
        assert!((0.5..8.0).contains(&vae), "{vae}");
    }
    // Per-epoch losses are recorded with their step; early stopping bounds the epochs.
    let epochs = metric(&m, "vae_epochs", &[("joint", "hip")]) as i64;
    let steps = m
        .iter()
        .filter(|r| r.key == "vae_validation_loss" && r.labels.contains("hip"))
        .count() as i64;
    assert_eq!(steps, epochs);
    assert!(epochs <= 150);

    // Latents for every kept stride, split by pair; the saved models reload.
    let vae_dir = artifact_of(&art, &out, "vae");
    let latents = dyad_strides::read_latents(&vae_dir.join(dyad_strides::LATENTS_FILE)).unwrap();
    let kept = dyad_strides::read_strides(&artifact_of(&art, &out, "outliers").join(dyad_strides::KEPT_FILE))
        .unwrap();
    assert_eq!(latents.len(), kept.len());
    let validation = latents.iter().filter(|l| l.validation).count() as f64 / latents.len() as f64;
    assert!((validation - 0.3).abs() < 0.03, "{validation}");
    for pair in latents.chunks(2) {
        assert_eq!(pair[0].pair, pair[1].pair);
        assert_eq!(pair[0].validation, pair[1].validation);
        assert!(pair[0].z_hip.iter().chain(&pair[0].z_knee).all(|v| v.is_finite()));
    }
    let hip = dyad_vae::TrainedVae::load(&vae_dir, "vae_hip").unwrap();
    let again = hip.encode(&[kept[0].hip_rad.clone()]).unwrap()[0];
    // Not two implementations: the job's own encoder on one stride; oneDNN may block a batch of
    // one differently from the job's batch, so the two agree to rounding, not bit for bit.
    assert!((again[0] - latents[0].z_hip[0]).abs() < 1e-5 && (again[1] - latents[0].z_hip[1]).abs() < 1e-5);
    let decoded = hip.decode(&[again]);
    let err = decoded[0]
        .iter()
        .zip(&kept[0].hip_rad)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        / 100.0;
    assert!(err.sqrt().to_degrees() < 10.0, "{}", err.sqrt().to_degrees());

    // Mixtures per joint and owner: finite validation likelihood, and the field explains part
    // of the validation forces.
    for joint in ["hip", "knee"] {
        for owner in ["patient", "therapist"] {
            let l = [("joint", joint), ("owner", owner)];
            let ll = metric(&m, "gmm_validation_mean_log_likelihood", &l);
            let r2 = metric(&m, "gmr_validation_r2", &l);
            eprintln!("{joint} {owner}: validation mean log-likelihood {ll:.2}, GMR R² {r2:.2}");
            assert!(ll.is_finite() && ll < 0.0 && ll > -50.0, "{ll}");
            assert!(r2 > 0.1, "{joint} {owner}: R² {r2}");
            assert_eq!(metric(&m, "gmm_components", &l), 6.0);
        }
    }
    let ff = artifact_of(&art, &out, "forcefield");
    let grids: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ff.join("forcefield.json")).unwrap()).unwrap();
    for name in ["hip_patient", "hip_therapist", "knee_patient", "knee_therapist"] {
        let g = &grids[name];
        assert_eq!(g["xs"].as_array().unwrap().len(), 20);
        assert_eq!(g["force"].as_array().unwrap().len(), 400, "{name}");
    }
    for stem in ["latents_hip", "latents_knee", "force_fields"] {
        let png = std::fs::read(ff.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..4], b"\x89PNG", "{stem}");
        let svg = std::fs::read_to_string(ff.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains("<svg") && svg.contains("</svg>"), "{stem}");
    }
}
