//! Helpers for the integration tests: synthetic data, scratch files and the Python peers.

pub mod synthetic;

use std::path::{Path, PathBuf};
use std::process::Command;

use dyad_gmm::Mixture;

/// A fresh folder per test under cargo's scratch dir, so parallel tests do not share files.
pub fn scratch(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dyad-gmm").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the scratch folder");
    dir
}

/// `{:?}` prints the shortest text that parses back to the same f64, so Python reads our exact data.
pub fn write_csv(path: &Path, rows: &[Vec<f64>]) {
    let text: String = rows
        .iter()
        .map(|r| r.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    std::fs::write(path, text).expect("write the CSV");
}

pub fn write_mixture(path: &Path, mixture: &Mixture) {
    std::fs::write(path, serde_json::to_string(mixture).unwrap()).expect("write the mixture");
}

pub fn truth_mixture() -> Mixture {
    let t = synthetic::truth();
    Mixture {
        weights: t.weights.clone(),
        means: t.means.clone(),
        covariances: t.covariances(),
    }
}

/// Runs tests/python/SCRIPT with the project venv and parses the JSON it prints.
pub fn python(script: &str, args: &[&Path]) -> serde_json::Value {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let interpreter = manifest.join("../../.venv/bin/python");
    assert!(
        interpreter.exists(),
        "{} is missing: run scripts/setup to create the venv with scikit-learn and gmr",
        interpreter.display()
    );
    let out = Command::new(&interpreter)
        .arg(manifest.join("tests/python").join(script))
        .args(args)
        // BLAS/OpenMP threads oversubscribe the 2 cores and make sklearn ~10x slower here.
        .env("OMP_NUM_THREADS", "1")
        .output()
        .expect("start the venv's python");
    assert!(
        out.status.success(),
        "{script} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{script} printed no JSON ({e})"))
}
