//! Interoperability with an independent DDS implementation: the Python `cyclonedds` peer
//! (Eclipse Cyclone DDS, from PyPI) publishes the patient's JointState on
//! rt/X2_SRA_A/joint_states and subscribes the node's output, all on loopback. The
//! predictions it receives must equal the model's output for the window each answers — as
//! computed here by tch and there by torch.jit — and every full window is answered or
//! counted as skipped. The same peer takes the node's JointTrajectory (each point the model's
//! row from the horizon on, at its horizon's time), its status (DiagnosticStatus) and its
//! DiagnosticArray on /diagnostics, whose level goes to STALE while the peer pauses and back to
//! OK after. The node runs under `use_sim_time` on the peer's /clock (rosgraph_msgs/Clock), so
//! every type the node takes or sends crosses to an implementation that is not ours.

mod common;
#[path = "common/dds.rs"]
mod dds;

use common::{authors, venv_python, CYCLONE_LOOPBACK};
use dyad_node::{Bundle, Params, Source};
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{Model, Window};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Samples per burst; the peer sends two, with a pause between.
const COUNT: usize = 100;
const HORIZON: usize = 3;
/// Longer than the test's stale timeout (500 ms), so the input goes stale.
const PAUSE_S: &str = "1.5";

#[test]
fn python_cyclonedds_peer_receives_the_models_predictions() {
    let domain = dds::domain(70);
    let mut params = Params {
        future_distance: HORIZON,
        domain_id: domain,
        interfaces: vec!["127.0.0.1".into()],
        stale_timeout_ms: common::TEST_STALE_TIMEOUT_MS,
        use_sim_time: true,
        ..Params::default()
    };
    params.limits.position_min_rad = [-10.0; 4];
    params.limits.position_max_rad = [10.0; 4];
    params.limits.velocity_max_rad_s = [100.0; 4];
    // A step per sample may not exceed the velocity clamp: 100 rad/s at 333 Hz.
    params.limits.max_step_rad = 0.3;
    params.limits.max_step_rad_s = 1000.0;
    let model_path = authors().join("stacked_future_model.pt");
    let stop = Arc::new(AtomicBool::new(false));
    let node = {
        let (stop, model_path) = (stop.clone(), model_path.clone());
        std::thread::spawn(move || {
            let bundle = Bundle::open(&Source::Model {
                path: model_path,
                golden: None,
                target_offset: -24,
            })
            .unwrap();
            let valid = params.validate(&bundle.layout).unwrap();
            dyad_node::node::run(bundle, &valid, &stop).unwrap()
        })
    };

    let tmp = tempfile::tempdir().unwrap();
    let out_path = tmp.path().join("peer.json");
    let err_path = tmp.path().join("peer.err");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/dds_peer.py");
    let row = 24 + HORIZON;
    let mut child = Command::new(venv_python())
        .arg(&script)
        .args([
            domain.to_string(),
            model_path.display().to_string(),
            row.to_string(),
            COUNT.to_string(),
            PAUSE_S.to_string(),
        ])
        .env("CYCLONEDDS_URI", CYCLONE_LOOPBACK)
        .stdout(Stdio::from(std::fs::File::create(&out_path).unwrap()))
        .stderr(Stdio::from(std::fs::File::create(&err_path).unwrap()))
        .spawn()
        .expect("the venv's python starts");
    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!(
                "dds_peer.py did not finish in 120 s: {}",
                std::fs::read_to_string(&err_path).unwrap()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    stop.store(true, Ordering::Relaxed);
    let report = node.join().unwrap();
    let stderr = std::fs::read_to_string(&err_path).unwrap();
    assert!(status.success(), "dds_peer.py failed: {stderr}");

    let peer: serde_json::Value = serde_json::from_slice(&std::fs::read(&out_path).unwrap()).unwrap();
    let sent: Vec<Vec<f32>> = peer["sent"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            s.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap() as f32)
                .collect()
        })
        .collect();
    let received = peer["received"].as_array().unwrap();
    assert_eq!(sent.len(), 2 * COUNT);
    // One prediction per sample once 50 are in (in each burst), except where a newer sample
    // was already waiting when the node answered (counted as skipped; the node answers the
    // newest).
    assert_eq!(
        received.len() as u64 + report.counters.skipped,
        2 * (COUNT - 49) as u64,
        "every full window answered or skipped; node: {report:?}"
    );
    assert!(!received.is_empty(), "node: {report:?}");
    let model = Model::load(&model_path).unwrap();
    let mut previous = None;
    for r in received {
        let i = r["index"].as_u64().unwrap() as usize;
        assert!(
            i >= 49 && previous.is_none_or(|p| i > p),
            "in order, one per sample: {i} after {previous:?}"
        );
        previous = Some(i);
        assert_eq!(r["name"], serde_json::json!(dds::JOINTS));
        let window: Vec<f32> = sent[i - 49..=i].concat();
        let out = model.forward(&Window::new(window).unwrap()).unwrap();
        for f in 0..8 {
            let got = r["values"][f].as_f64().unwrap();
            let want = out.values[row * 8 + f] as f64;
            assert!(
                (got - want).abs() < f64::from(LSTM_OUTPUT),
                "sample {i} feature {f}: {got} vs tch {want}"
            );
        }
    }
    let torch = peer["torch_max_abs_diff"].as_f64().unwrap();
    assert!(
        torch <= f64::from(LSTM_OUTPUT),
        "received predictions differ from torch.jit by {torch}"
    );
    assert_eq!(report.counters.predictions, received.len() as u64);
    check_trajectories(&peer, &sent, &model_path, received.len());
    check_diagnostics(&peer);
}

/// Every trajectory holds the model's rows from the horizon to the last (row 49), at each
/// horizon's time: exactly the node's own kernel's f32 rows on that window, and tch's and
/// torch.jit's to the two implementations' bound; one trajectory per prediction.
fn check_trajectories(peer: &serde_json::Value, sent: &[Vec<f32>], model_path: &Path, predictions: usize) {
    let windows = peer["trajectories"].as_array().unwrap();
    assert_eq!(windows.len(), predictions, "one trajectory per prediction");
    let mut bundle = Bundle::open(&Source::Model {
        path: model_path.to_path_buf(),
        golden: None,
        target_offset: -24,
    })
    .unwrap();
    let kernel = &mut bundle
        .native
        .as_mut()
        .expect("the authors' layout has a native kernel")
        .kernel;
    let model = Model::load(model_path).unwrap();
    let first = 24 + HORIZON;
    let period_ns = 1e9 / 333.0;
    let (mut differ, mut values, mut tch) = (0usize, 0usize, 0.0f64);
    for w in windows {
        let i = w["index"].as_u64().unwrap() as usize;
        assert_eq!(w["joint_names"], serde_json::json!(dds::JOINTS));
        let window: Vec<f32> = sent[i - 49..=i].concat();
        let ours = kernel.forward(&window).unwrap();
        let theirs = model.forward(&Window::new(window).unwrap()).unwrap().values;
        let points = w["points"].as_array().unwrap();
        assert_eq!(points.len(), 50 - first, "rows {first}..=49 at sample {i}");
        for (k, p) in points.iter().enumerate() {
            let t = p["time_from_start_ns"].as_i64().unwrap();
            let want_t = ((HORIZON + k) as f64 * period_ns).round() as i64;
            assert_eq!(t, want_t, "sample {i} point {k}: time_from_start");
            for f in 0..8 {
                let got = p["values"][f].as_f64().unwrap();
                let at = (first + k) * 8 + f;
                // The f32 the kernel computed, sent as f64 (JSON may round the f64's last bit).
                differ += (got as f32 != ours[at]) as usize;
                values += 1;
                tch = tch.max((got - theirs[at] as f64).abs());
            }
        }
    }
    assert_eq!(
        differ, 0,
        "trajectory values that are not the node's kernel's, of {values}"
    );
    assert!(tch <= f64::from(LSTM_OUTPUT), "trajectory vs tch: {tch}");
    let torch = peer["trajectory_torch_max_abs_diff"].as_f64().unwrap();
    assert!(
        torch <= f64::from(LSTM_OUTPUT),
        "trajectory vs torch.jit: {torch}"
    );
    eprintln!(
        "trajectory: {values} values equal to the node's kernel's, vs tch {tch:.1e}, vs torch.jit {torch:.1e}"
    );
}

/// `/diagnostics` carries one status named after the node, with every key, the model's hash,
/// and levels OK → STALE (the pause) → OK, stamped with the peer's /clock; the status topic
/// carries every key too.
fn check_diagnostics(peer: &serde_json::Value) {
    let statuses = peer["statuses"].as_array().unwrap();
    assert!(!statuses.is_empty(), "no DiagnosticStatus on the status topic");
    for s in statuses {
        let keys: Vec<&str> = s["keys"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        assert_eq!(keys, dyad_node::status::KEYS, "{s}");
    }
    let arrays = peer["diagnostics"].as_array().unwrap();
    assert!(!arrays.is_empty(), "no DiagnosticArray on /diagnostics");
    let (first, last) = (
        peer["base_ns"].as_i64().unwrap(),
        peer["last_ns"].as_i64().unwrap(),
    );
    let mut levels: Vec<u64> = Vec::new();
    for a in arrays {
        // Simulated time: 0 before the first /clock, else within the peer's clock.
        let stamp = a["header_ns"].as_i64().unwrap();
        assert!(
            stamp == 0 || (first..=last).contains(&stamp),
            "header stamp {stamp} not on /clock [{first}, {last}]"
        );
        let status = a["status"].as_array().unwrap();
        assert_eq!(status.len(), 1, "{a}");
        let s = &status[0];
        assert_eq!(s["name"], "synthetic_therapist: synthetic_therapist", "{s}");
        for key in dyad_node::status::KEYS {
            assert!(s["values"].get(key).is_some(), "{key} missing from {s}");
        }
        let hash = s["values"]["model_sha256"].as_str().unwrap();
        assert!(
            hash.len() == 64 && hash.chars().all(|c| c.is_ascii_hexdigit()),
            "{hash:?}"
        );
        let level = s["level"].as_u64().unwrap();
        if levels.last() != Some(&level) {
            levels.push(level);
        }
    }
    let ok = dyad_node::status::OK as u64;
    let stale = dyad_node::status::STALE as u64;
    let first_ok = levels.iter().position(|l| *l == ok).expect("OK");
    let stale_at = levels[first_ok..]
        .iter()
        .position(|l| *l == stale)
        .expect("STALE after OK")
        + first_ok;
    assert!(
        levels[stale_at..].contains(&ok),
        "back to OK after STALE: {levels:?}"
    );
    eprintln!("diagnostics levels {levels:?} over {} arrays", arrays.len());
}
