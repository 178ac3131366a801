//! The node and a Rust publisher in one process, over DDS on loopback only: every sample
//! after the window fills gets the model's prediction for exactly that window (or, when a
//! newer sample was already waiting, is counted as skipped); malformed messages (a joint
//! missing, a payload that is not a JointState) are counted and skipped; a NaN sample
//! republishes the last output, marked held; the interaction torque follows each output;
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
    // A step per sample may not exceed the velocity clamp: 100 rad/s at 333 Hz.
    p.limits.max_step_rad = 0.3;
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

    // A prediction for each of samples 49..=69 whose window was not superseded before the
    // node answered it (the node answers the newest sample; on a loaded machine two may
    // arrive together, and the older one is counted as skipped), then one held output for
    // the NaN sample, the last one sent.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !outputs.last().is_some_and(|o| o.header.stamp == stamp(70)) && Instant::now() < deadline {
        take_all(&peer.output, &mut outputs);
        std::thread::sleep(Duration::from_millis(2));
    }
    if !outputs.last().is_some_and(|o| o.header.stamp == stamp(70)) {
        take_all(&peer.status, &mut statuses);
        stop.store(true, Ordering::Relaxed);
        let report = node.join().unwrap();
        panic!(
            "{} predictions received, none for the NaN sample; node: {report:?}; last status {:?}",
            outputs.len(),
            statuses.last()
        );
    }
    let (held, predictions) = outputs.split_last().unwrap();
    assert!(!predictions.is_empty(), "no sample 49..=69 answered");

    let model = Model::load(&authors().join("stacked_future_model.pt")).unwrap();
    let index = |out: &JointState| {
        (49..70)
            .find(|&i| stamp(i) == out.header.stamp)
            .unwrap_or_else(|| {
                panic!(
                    "a prediction stamped {:?} answers no sample 49..=69",
                    out.header.stamp
                )
            })
    };
    let mut answered = Vec::new();
    for out in predictions {
        let i = index(out);
        assert!(
            answered.last().is_none_or(|&last| i > last),
            "in order, one per sample"
        );
        answered.push(i);
        assert_eq!(out.name, dds::JOINTS);
        assert!(out.header.frame_id.is_empty(), "sample {i}: a fresh prediction");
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
    // The spring–damper torque on the patient for the first prediction: patient joint j
    // couples to therapist joint m(j) = [3, 4, 1, 2].
    let mut torques: Vec<JointState> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while torques.len() < predictions.len() && Instant::now() < deadline {
        take_all(&torque, &mut torques);
        std::thread::sleep(Duration::from_millis(2));
    }
    assert_eq!(
        torques.len(),
        predictions.len(),
        "one per prediction; none for the NaN sample (patient state unknown)"
    );
    let (p, t) = (gait(answered[0]), &predictions[0]);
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
    assert_eq!(torques[0].header.stamp, stamp(answered[0]));
    assert_eq!(held.header.stamp, stamp(70));
    assert_eq!(
        held.header.frame_id,
        dyad_node::msg::HELD_FRAME_ID,
        "a held output says so"
    );
    let last = predictions.last().unwrap();
    assert_eq!((&held.position, &held.velocity), (&last.position, &last.velocity));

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
    let count = |key: &str| last.get(key).unwrap().parse::<usize>().unwrap();
    assert_eq!(count("predictions"), predictions.len());
    assert_eq!(
        count("predictions") + count("skipped"),
        21,
        "every full window answered or counted as skipped"
    );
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
    assert_eq!(report.counters.predictions as usize, predictions.len());
    assert_eq!(report.counters.predictions + report.counters.skipped, 21);
    assert_eq!((report.counters.held, report.dropped), (1, 0));
}
