//! The node and a Rust publisher in one process, over DDS on loopback only: every sample
//! after the window fills gets the model's prediction for exactly that window; malformed
//! messages (a joint missing, a payload that is not a JointState) are counted and skipped; a
//! NaN sample republishes the last output; the interaction torque follows each output;
//! silence turns the status stale.

mod common;
#[path = "common/dds.rs"]
mod dds;

use common::{authors, spawn_authors_node};
use dds::{gait, joint_state, stamp, Peer};
use dyad_node::msg::{DiagnosticStatus, JointState};
use dyad_node::Params;
use dyad_tolerance::LSTM_OUTPUT;
use dyad_torchscript::{Model, Window};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const HORIZON: usize = 5;

#[derive(Debug, serde::Serialize)]
struct Truncated {
    header: dyad_node::msg::Header,
}

fn params(domain: u16) -> Params {
    let mut p = Params {
        future_distance: HORIZON,
        domain_id: domain,
        interfaces: vec!["127.0.0.1".into()],
        status_period_ms: 50.0,
        // The silence at the end still turns the status stale, that much later.
        stale_timeout_ms: common::TEST_STALE_TIMEOUT_MS,
        ..Params::default()
    };
    p.interaction.publish_torque = true;
    p.interaction.stiffness_nm_per_rad = Some([10.0, 7.0, 10.0, 7.0]);
    p.interaction.damping_nm_s_per_rad = Some([0.5, 0.4, 0.5, 0.4]);
    // Wide limits: this test compares raw model numbers (the guard has its own tests).
    p.limits.position_min_rad = [-10.0; 4];
    p.limits.position_max_rad = [10.0; 4];
    p.limits.velocity_max_rad_s = [100.0; 4];
    p.limits.max_step_rad = 100.0;
    p.limits.max_step_rad_s = 1000.0;
    p
}

/// Model output row `24 + HORIZON` for the window of samples `end-49..=end`.
fn expected(model: &Model, end: usize) -> Vec<f64> {
    let values: Vec<f32> = (end - 49..=end).flat_map(|i| gait(i).map(|v| v as f32)).collect();
    let out = model.forward(&Window::new(values).unwrap()).unwrap();
    let row = 24 + HORIZON;
    out.values[row * 8..row * 8 + 8]
        .iter()
        .map(|&v| v as f64)
        .collect()
}

fn take_all<T: serde::de::DeserializeOwned + 'static>(sub: &ros2_client::Subscription<T>, into: &mut Vec<T>) {
    while let Ok(Some((m, _))) = sub.take() {
        into.push(m);
    }
}

#[test]
fn rust_publisher_and_node_over_loopback_dds() {
    let domain = dds::domain(20);
    let valid_params = params(domain);
    let stop = Arc::new(AtomicBool::new(false));
    let node = spawn_authors_node(valid_params, stop.clone());
    let mut peer = Peer::new(domain);
    // A second writer of the same type name whose payload is only a header: bad CDR for a
    // JointState reader, the way a broken publisher would send it.
    let topic = peer
        .node
        .create_topic(
            &ros2_client::Name::new("/X2_SRA_A", "joint_states").unwrap(),
            ros2_client::MessageTypeName::new("sensor_msgs", "JointState"),
            &dyad_node::node::reliable_qos(),
        )
        .unwrap();
    let broken = peer.node.create_publisher::<Truncated>(&topic, None).unwrap();
    let topic = peer
        .node
        .create_topic(
            &ros2_client::Name::new("/synthetic_therapist", "interaction_torque").unwrap(),
            ros2_client::MessageTypeName::new("sensor_msgs", "JointState"),
            &dyad_node::node::reliable_qos(),
        )
        .unwrap();
    let torque = peer.node.create_subscription::<JointState>(&topic, None).unwrap();
    peer.wait_matched(Duration::from_secs(30));
    let deadline = Instant::now() + Duration::from_secs(30);
    while broken.get_subscription_count(&peer.node) == 0 || torque.get_publisher_count(&peer.node) == 0 {
        assert!(
            Instant::now() < deadline,
            "the node did not match the second writer or the torque reader"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    let mut outputs: Vec<JointState> = Vec::new();
    let mut statuses: Vec<DiagnosticStatus> = Vec::new();
    let send = |i: usize, msg: JointState| {
        peer.input
            .publish(msg)
            .unwrap_or_else(|e| panic!("publishing sample {i}: {e:?}"));
        std::thread::sleep(Duration::from_millis(3));
    };
    for i in 0..60 {
        send(i, joint_state(i, &gait(i)));
    }
    let mut malformed = joint_state(999, &gait(0));
    malformed.name.pop();
    send(999, malformed);
    broken
        .publish(Truncated {
            header: joint_state(998, &gait(0)).header,
        })
        .unwrap();
    std::thread::sleep(Duration::from_millis(3));
    for i in 60..70 {
        send(i, joint_state(i, &gait(i)));
    }
    let mut nan = gait(70);
    nan[2] = f64::NAN;
    send(70, joint_state(70, &nan));

    // 21 predictions (samples 49..=69) and one held output for the NaN sample.
    let deadline = Instant::now() + Duration::from_secs(10);
    while outputs.len() < 22 && Instant::now() < deadline {
        take_all(&peer.output, &mut outputs);
        std::thread::sleep(Duration::from_millis(2));
    }
    if outputs.len() != 22 {
        take_all(&peer.status, &mut statuses);
        stop.store(true, Ordering::Relaxed);
        let report = node.join().unwrap();
        panic!(
            "{} predictions received; node: {report:?}; last status {:?}",
            outputs.len(),
            statuses.last()
        );
    }

    let model = Model::load(&authors().join("stacked_future_model.pt")).unwrap();
    for (n, out) in outputs[..21].iter().enumerate() {
        let i = 49 + n;
        assert_eq!(out.header.stamp, stamp(i), "prediction {n} answers sample {i}");
        assert_eq!(out.name, dds::JOINTS);
        let want = expected(&model, i);
        let got: Vec<f64> = out.position.iter().chain(&out.velocity).copied().collect();
        for f in 0..8 {
            assert!(
                (got[f] - want[f]).abs() < f64::from(LSTM_OUTPUT),
                "sample {i} feature {f}: {} vs {}",
                got[f],
                want[f]
            );
        }
    }
    // The spring–damper torque on the patient for the first prediction (sample 49): patient
    // joint j couples to therapist joint m(j) = [3, 4, 1, 2].
    let mut torques: Vec<JointState> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while torques.len() < 21 && Instant::now() < deadline {
        take_all(&torque, &mut torques);
        std::thread::sleep(Duration::from_millis(2));
    }
    assert_eq!(
        torques.len(),
        21,
        "one per prediction; none for the NaN sample (patient state unknown)"
    );
    let (p, t) = (gait(49), &outputs[0]);
    let (k, b) = ([10.0, 7.0, 10.0, 7.0], [0.5, 0.4, 0.5, 0.4]);
    for (j, m) in [2, 3, 0, 1].into_iter().enumerate() {
        let want = k[j] * (t.position[m] - p[j]) + b[j] * (t.velocity[m] - p[4 + j]);
        // Not two implementations: the spring–damper law in f64, written out by hand.
        assert!(
            (torques[0].effort[j] - want).abs() < 1e-9,
            "joint {j}: {} vs {want}",
            torques[0].effort[j]
        );
    }
    assert_eq!(torques[0].header.stamp, stamp(49));
    let held = &outputs[21];
    assert_eq!(held.header.stamp, stamp(70));
    assert_eq!(
        (&held.position, &held.velocity),
        (&outputs[20].position, &outputs[20].velocity)
    );

    // Silence: within the status period after the stale timeout the status says stale.
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        take_all(&peer.status, &mut statuses);
        if statuses.last().is_some_and(|s| s.get("state") == Some("stale")) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no stale status; last: {:?}",
            statuses.last()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let last = statuses.last().unwrap();
    assert_eq!(last.get("active"), Some("false"));
    assert_eq!(last.level, 3, "DiagnosticStatus STALE");
    assert_eq!(
        last.get("malformed"),
        Some("2"),
        "a missing joint and an undecodable payload"
    );
    assert_eq!(last.get("nonfinite_input"), Some("1"));
    assert_eq!(last.get("predictions"), Some("21"));
    assert_eq!(last.get("future_distance"), Some("5"));
    assert!(
        statuses.iter().any(|s| s.get("state") == Some("active")),
        "an active status was published while predicting"
    );
    let p99: f64 = last.get("latency_p99_us").unwrap().parse().unwrap();
    assert!(p99 > 0.0 && p99 < 50_000.0, "latency p99 {p99} us");

    stop.store(true, Ordering::Relaxed);
    let report = node.join().unwrap();
    assert_eq!(report.counters.samples, 71);
    assert_eq!(report.counters.malformed, 2);
    assert_eq!(report.counters.predictions, 21);
    assert_eq!(report.counters.held, 1);
}
