//! Shared by the node's integration tests: the authors' published models (made by nobody
//! here) and bundle folders built from them.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The stale timeout of the DDS tests' nodes. The samples go out every 3 ms, but on a loaded
/// 2-core test machine the publisher or the node can be off the CPU for tens of ms; with the
/// default 20 ms such a stall restarts the window, and no 50 consecutive samples arrive (seen
/// in the suite's second pass, with every test of four crates running at once). These tests
/// compare predictions, not timing; the guard's tests cover the timeout itself.
pub const TEST_STALE_TIMEOUT_MS: f64 = 500.0;

pub fn authors() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/models/authors");
    assert!(
        dir.join("golden.json").exists(),
        "{} is missing (shared/ must sit beside the repository)",
        dir.display()
    );
    dir
}

/// The manifest `dyad` writes for a bundle, with the future model's horizon (rows t-24..t+25).
pub fn manifest() -> dyad_bundle::Manifest {
    dyad_bundle::testing::manifest()
}

/// A bundle folder in `dir` holding the authors' future model as `model.pt`, its golden
/// vectors re-keyed for that name, and `manifest` as the package stage writes it (unchecked,
/// so a test can write one the node must refuse).
pub fn bundle_from_authors(dir: &Path, manifest: &dyad_bundle::Manifest) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::copy(authors().join("stacked_future_model.pt"), dir.join("model.pt")).unwrap();
    let mut golden = dyad_bundle::Golden::read(&authors().join("golden.json")).unwrap();
    let entry = golden.models.remove("stacked_future_model.pt").unwrap();
    golden.models = [("model.pt".to_string(), entry)].into();
    golden.write(&dir.join("golden.json")).unwrap();
    std::fs::write(dir.join("manifest.json"), manifest.to_json().unwrap()).unwrap();
    dir.to_path_buf()
}

/// The golden input window as 50 rows of 8 features (f64).
pub fn golden_rows() -> Vec<[f64; 8]> {
    let golden = dyad_torchscript::GoldenFile::read(&authors().join("golden.json")).unwrap();
    golden
        .input
        .values
        .chunks(8)
        .map(|r| std::array::from_fn(|i| r[i] as f64))
        .collect()
}

/// The node on the authors' future model (rows t-24..t+25) in a thread, until `stop` is set.
pub fn spawn_authors_node(
    params: dyad_node::Params,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<dyad_node::node::Report> {
    std::thread::spawn(move || {
        let bundle = dyad_node::Bundle::open(&dyad_node::Source::Model {
            path: authors().join("stacked_future_model.pt"),
            golden: None,
            target_offset: -24,
        })
        .unwrap();
        let valid = params.validate(&bundle.layout).unwrap();
        dyad_node::node::run(bundle, &valid, &stop).unwrap()
    })
}

/// Parameters under which the guard never alters an output (to compare raw numbers).
pub fn wide_open(bundle: &dyad_node::Bundle, future_distance: usize) -> dyad_node::Valid {
    let mut p = dyad_node::Params {
        future_distance,
        ..dyad_node::Params::default()
    };
    p.limits.position_min_rad = [-10.0; 4];
    p.limits.position_max_rad = [10.0; 4];
    p.limits.velocity_max_rad_s = [100.0; 4];
    // A step per sample may not exceed the velocity clamp: 100 rad/s at 333 Hz.
    p.limits.max_step_rad = 0.3;
    p.limits.max_step_rad_s = 1000.0;
    p.validate(&bundle.layout).unwrap()
}

/// Cyclone DDS on loopback only, unicast discovery: the Python peers' `CYCLONEDDS_URI`.
pub const CYCLONE_LOOPBACK: &str = "<CycloneDDS><Domain id=\"any\"><General><Interfaces>\
<NetworkInterface address=\"127.0.0.1\"/></Interfaces><AllowMulticast>false</AllowMulticast></General>\
<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers>\
</Discovery></Domain></CycloneDDS>";

/// The project's Python (`scripts/setup`), which has the `cyclonedds` peer.
pub fn venv_python() -> std::path::PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup first",
        python.display()
    );
    python
}

/// `bundle_from_authors` plus `lstm.safetensors` (the authors' weights, identity
/// normalisation) listed under `native.weights`.
pub fn native_bundle(dir: &std::path::Path) -> std::path::PathBuf {
    let mut m = manifest();
    m.native = Some(dyad_bundle::Native {
        weights: "lstm.safetensors".into(),
        weights_sha256: String::new(),
        layout: dyad_bundle::text::NATIVE_LAYOUT.into(),
        r#use: dyad_bundle::text::native_use(dyad_tolerance::LSTM_OUTPUT),
    });
    let dir = bundle_from_authors(dir, &m);
    let model = dyad_torchscript::Model::load(&dir.join("model.pt")).unwrap();
    let weights = dyad_torchscript::authors_weights(&model).unwrap();
    dyad_torchscript::write_weights(&weights, &dir.join("lstm.safetensors")).unwrap();
    dir
}
